# biped_opt: every target creates .venv on first use, installs the package, then runs.
PY := .venv/bin/python
STAMP := .venv/.installed
export BIPED_OPT_CACHE ?= $(CURDIR)/.cache/jax

STUDY_TARGETS := $(addprefix study-,walk-speed run-speed walk-speed-40 run-speed-40 \
                 walk-amplitude run-amplitude walk-frequency run-frequency walk-map run-map)

.PHONY: test install report studies $(STUDY_TARGETS) \
        simulate-walk simulate-run pareto pareto-recheck study-one-body stability searches compare-methods compare-methods-gpu calibrate calibrate-gpu adoption adoption-i1 stability-i2 robustness robustness-r6 benchmark batched-search search-defaults columns clean-cache

# The exact versions behind the committed results (requirements.lock, from `pip freeze
# --exclude-editable`: the whole closure, so pip resolves nothing and `pip check` confirms it),
# then the package itself. No bytecode compiled at install (Python writes it on first import, for
# the modules imported: half the install's time, 27 s on a 2-core x86 CPU, saved).
JAX_VERSION := $(shell sed -n 's/^jax==//p' requirements.lock)

$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q --no-deps --no-compile -r requirements.lock
	$(PY) -m pip check
	$(PY) -m pip install -q --no-deps -e .
	# On a machine with an NVIDIA GPU, JAX's CUDA build of the locked jax (CPU-only machines keep
	# plain jax).
	if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then \
	  $(PY) -m pip install -q "jax[cuda12]==$(JAX_VERSION)"; fi
	touch $(STAMP)

install: $(STAMP)

# One host device and no exported rollouts: each test module compiles once
# (tests/sim/test_exported.py switches the export back on and checks it against the direct
# rollout, bit for bit). One pytest worker per core (pytest-xdist), a whole module per worker,
# so no module compiles twice.
# The tests compile with most of XLA's optimisations off (tests/conftest.py: faster compiles,
# slower programs), except those marked `optimised` (the bit-for-bit device-count checks, the
# float64 Floquet agreement, the presets' acceptance check); results/ come from the commands'
# optimised programs. JAX_DISABLE_MOST_OPTIMIZATIONS=0 make test compiles every test optimised.
TEST_WORKERS ?= $(shell nproc 2>/dev/null || echo 2)
test: $(STAMP)
	JAX_PLATFORMS=cpu BIPED_OPT_NO_PROGRESS=1 BIPED_OPT_HOST_DEVICES=1 BIPED_OPT_EXPORT=0 $(PY) -m pytest tests -n $(TEST_WORKERS) --dist loadfile --durations=15

simulate-walk: $(STAMP)
	$(PY) -m biped_opt.simulate --preset walk --figures results/simulate/walk --animate results/simulate/walk/walk.gif
simulate-run: $(STAMP)
	$(PY) -m biped_opt.simulate --preset run --figures results/simulate/run --animate results/simulate/run/run.gif

# The committed results/one_body: CMA-ES on [S, C1, C2] started from the best pairing of the
# Pareto map's Floquet-stable walk and run members (about 11 min on 2 CPU cores). Override, e.g.
# ONEBODY_FLAGS="--budget 3000" for the unseeded full-size search on a GPU.
ONEBODY_FLAGS ?= --seed-front results/pareto --budget 192 --popsize 16 --sigma0 0.05 --frictions 4 --duration 6
study-one-body: $(STAMP)
	$(PY) -m biped_opt.onebody $(ONEBODY_FLAGS) --out results/one_body
	$(PY) -m biped_opt.simulate --params results/one_body/walk.json --figures results/one_body/figures_walk
	$(PY) -m biped_opt.simulate --params results/one_body/run.json --figures results/one_body/figures_run
	$(PY) -m biped_opt.stability --params results/one_body/walk.json --x64 --out results/one_body/stability --figure results/one_body/stability/walk.png
	$(PY) -m biped_opt.stability --params results/one_body/run.json --x64 --out results/one_body/stability --figure results/one_body/stability/run.png

# One target per shipped study: study-walk-speed runs studies/walk_speed.toml, and so on (a static
# pattern rule: make applies no implicit pattern rule to a .PHONY target, but this one is explicit).
# A plain `python -m biped_opt.study` writes under runs/; the committed results are these targets'.
$(STUDY_TARGETS): study-%: $(STAMP)
	$(PY) -m biped_opt.study studies/$(subst -,_,$*).toml --out results/studies/$(subst -,_,$*) $(STUDY_FLAGS)
# The two B-w maps (1,666 and 2,300 worlds of 10 s) on the whole-rollout CPU kernel: about 3 min
# each on 2 CPU cores instead of 11 (docs/performance.md); MAP_FLAGS= runs them on the JAX step.
MAP_FLAGS ?= --engine planar-kernel
study-walk-map study-run-map: STUDY_FLAGS += $(MAP_FLAGS)

# The committed results/search: the README's two searches as a user types them (defaults, seed 0;
# 235 s and 225 s on the idle 2-core CPU, benchmarks/search_defaults.csv), the stability search
# with five seeds in one batch, and the method comparison.
SEARCH := $(PY) -m biped_opt.search --out results/search --fresh
searches: $(STAMP)
	$(SEARCH) --objective stability --gait run --name stability-run-cpu
	$(SEARCH) --objective speed --gait walk --name speed-walk-cpu
	$(SEARCH) --objective stability --gait run --seeds 5 --name stability-run-seeds5-cpu

# The committed results/search/comparison*: a benchmark, like `make benchmark`. It reruns to
# the same tables on the same device; its wall seconds, which differ from run to run, go to the
# git-ignored results/search/comparison.run_log.json (15 seeds, the population methods batched:
# about 10-14 min on 2 CPU cores).
compare-methods: $(STAMP)
	$(PY) benchmarks/compare_methods.py
# The GPU size on the numba-cuda kernel (results/search_gpu; about 5 min on one NVIDIA H200).
compare-methods-gpu: $(STAMP)
	$(PY) -m biped_opt.compare_methods --gpu --engine planar-kernel --out results/search_gpu

report: $(STAMP)
	$(PY) -m biped_opt.report --studies results/studies --out results/studies

studies: $(STUDY_TARGETS)
	$(PY) -m biped_opt.report --studies results/studies --out results/studies

# The committed results/pareto: 32,768 Sobol designs plus 6 MAP-Elites generations of 1,024
# mutants, 389,120 rollouts of 4 s on the paper's ten frictions, in calls of 1,024 designs on the
# whole-rollout CPU kernel (about 10 min on 2 CPU cores; on a GPU without --engine).
PARETO_FLAGS ?= --points 32768 --archive-generations 6 --frictions 10 --duration 4 \
                --chunk 1024 --engine planar-kernel
pareto: $(STAMP)
	$(PY) -m biped_opt.pareto --out results/pareto --fresh $(PARETO_FLAGS)

# The committed results/pareto/recheck.csv: the map's front re-run with the current code on its
# own friction samples, with every member's Floquet multipliers (2-3 min on 2 CPU cores).
pareto-recheck: $(STAMP)
	$(PY) benchmarks/recheck_front.py results/pareto --floquet

# The committed results/calibration: the identification of the paper's unknowns over every
# discrete reading (python -m biped_opt.calibrate --list) in the three modes (walk, run, both),
# three seeds each, on the whole-rollout CPU kernel (--engine planar-kernel; docs/calibration.md):
# stage 1 screens all 48 readings x 3 modes x 3 seeds (432 searches in one batch) for 12
# generations of 24 on 2 frictions x 4 s; per mode the 4 best readings (best stage-1 score over
# seeds) continue for 84 generations on 3 frictions x 6 s (2,016 candidates per reading, mode and
# seed at full fidelity); the survivors and the 2 best dropped readings per mode are checked on the
# paper's 10 frictions x 10 s.
CALIBRATE_FLAGS ?= --screen-generations 12 --screen-frictions 2 --screen-duration 4 --keep 4 \
                   --screen-check 2 --generations 84 --popsize 24 --seeds 3 --frictions 3 \
                   --duration 6 --check-frictions 10 --check-duration 10 --engine planar-kernel
# The converged budget on one GPU, every reading at full fidelity in one batch (no screening):
# 84 generations of 24 = 2,016 candidates per reading, mode and seed, 3 seeds, 3 frictions x
# 6 s, the best checked on the paper's 10 frictions x 10 s: 432 searches, about 8.4e10 physics
# steps, on the GPU kernel. Written beside the CPU identification (results/calibration_gpu), which
# it checks: do the readings the screening dropped hold a better one?
CALIBRATE_GPU_FLAGS ?= --generations 84 --popsize 24 --seeds 3 --frictions 3 --duration 6 \
                       --check-frictions 10 --check-duration 10 --engine planar-kernel
# The committed results/robustness: both presets of the default reading (I1) over +/-2 mm of
# each string, +/-50 % ground k and b and servo gain on the paper's ten frictions, and the Fig. 7
# studies' fall bands (a few minutes on 2 CPU cores).
robustness: $(STAMP)
	$(PY) -m biped_opt.robustness --studies results/studies --out results/robustness

# The model before the identification (R6) under the same perturbations and each spring
# attachment +/-2 mm (attachments: R6 only, whose strings are tied by Geometry.string_offset;
# of the order of 10 min on 2 CPU cores, most of it the 12 attachment geometries' compiles).
robustness-r6: $(STAMP)
	$(PY) -m biped_opt.robustness --reading R6 --out results/robustness/r6

calibrate: $(STAMP)
	$(PY) -m biped_opt.calibrate $(CALIBRATE_FLAGS) --out results/calibration --fresh

calibrate-gpu: $(STAMP)
	$(PY) -m biped_opt.calibrate $(CALIBRATE_GPU_FLAGS) --out results/calibration_gpu --fresh

# The committed results/calibration/adoption: R6 against the identification's chosen reading
# (results/calibration/best/chosen.{walk,run}.json, so after `make calibrate`) on the paper's
# ten frictions x 10 s: every trace criterion, the Fig. 7 sweeps of both studies' full B grids
# (1,020 worlds per reading) and the four float64 period-one orbits (about 4 min on the 2-core
# AMD EPYC). ADOPTION_FLAGS="--fig7-every 4 --no-stability" is a coarser look.
# adoption-i1: the same check of I1, the default reading (results/readings/I1.{walk,run}.json).
ADOPTION_FLAGS ?=
adoption: $(STAMP)
	$(PY) -m biped_opt.adoption $(ADOPTION_FLAGS) --out results/calibration/adoption
adoption-i1: $(STAMP)
	$(PY) -m biped_opt.adoption $(ADOPTION_FLAGS) --walk-params results/readings/I1.walk.json \
	  --run-params results/readings/I1.run.json --out results/calibration/adoption_i1

# The committed results/stability (README): float64, 40 settling periods, up to 12 Newton steps.
STABILITY_FLAGS ?= --x64 --settle-periods 40 --newton-iters 12
stability: $(STAMP)
	$(PY) -m biped_opt.stability --preset walk $(STABILITY_FLAGS) --out results/stability --figure results/stability/walk.png
	$(PY) -m biped_opt.stability --preset run $(STABILITY_FLAGS) --out results/stability --figure results/stability/run.png
# The identified run (I2: docs/calibration.md) in float64: its period-one orbit and multipliers.
stability-i2: $(STAMP)
	$(PY) -m biped_opt.stability --preset run --reading I2 $(STABILITY_FLAGS) --out results/stability/i2 --figure results/stability/i2/run.png

benchmark: $(STAMP)
	$(PY) benchmarks/throughput.py

# benchmarks/batched_search.csv (docs/performance.md, "Many searches in one batch"): 15 seeds of
# the speed search batched against one after another, 3 s rollouts (about 5 min on 2 CPU cores).
batched-search: $(STAMP)
	$(PY) benchmarks/batched_search.py --duration 3

# Appends to benchmarks/search_defaults.csv, the measurements behind the search's CPU defaults:
# the README's two searches with the defaults, seeds 0-2 (about 25 min on 2 CPU cores).
search-defaults: $(STAMP)
	$(PY) benchmarks/search_defaults.py

# docs/columns.md and the committed Parquet tables' column metadata, from biped_opt/glossary.py
# (the data untouched: the bytes a rerun of each table's command writes).
columns: $(STAMP)
	$(PY) -m biped_opt.glossary > docs/columns.md
	$(PY) -m biped_opt.glossary --annotate results

clean-cache:
	rm -rf .cache
