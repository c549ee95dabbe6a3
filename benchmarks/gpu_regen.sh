#!/usr/bin/env bash
# Regenerate the committed results that are made on a GPU (docs/results.md names the device of
# each), with the same commands and flags as their make targets, and time the run_speed study as
# a user runs it (cold: empty compilation cache; warm: the second run).
#
#   bash benchmarks/gpu_regen.sh OUT      # writes results/... in place, timings and log in OUT
#
# PY selects the interpreter (default .venv/bin/python when it exists, else python3).
set -u
out=${1:?usage: bash benchmarks/gpu_regen.sh OUT}
mkdir -p "$out"; out=$(cd "$out" && pwd)
if [ -z "${PY:-}" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
export PYTHONUNBUFFERED=1 BIPED_OPT_NO_PROGRESS=1 BIPED_OPT_CACHE=$out/cache
log=$out/log.txt
echo "step,rc,wall_s" >"$out/timings.csv"
timed() {
  local label=$1; shift
  local t0 rc; t0=$(date +%s.%N)
  "$@" >>"$log" 2>&1; rc=$?
  echo "$label,$rc,$(awk "BEGIN{printf \"%.1f\", $(date +%s.%N) - $t0}")" | tee -a "$out/timings.csv"
}
$PY -c "import jax, sys; sys.exit(jax.default_backend() != 'gpu')" || { echo "JAX sees no GPU" >&2; exit 2; }
# The whole command as a user runs it, cold then warm (written to a scratch folder).
timed run_speed_cold $PY -m biped_opt.study studies/run_speed.toml --out "$out/run_speed_cold"
timed run_speed_warm $PY -m biped_opt.study studies/run_speed.toml --out "$out/run_speed_warm"
for s in walk_amplitude run_amplitude walk_frequency run_frequency walk_map run_map; do
  timed "$s" $PY -m biped_opt.study "studies/$s.toml" --out "results/studies/$s" --fresh
done
timed pareto $PY -m biped_opt.pareto --out results/pareto --fresh --points 32768 \
  --archive-generations 6 --frictions 10 --duration 4
timed one_body $PY -m biped_opt.onebody --seed-front results/pareto --budget 192 --popsize 16 \
  --sigma0 0.05 --frictions 4 --duration 6 --out results/one_body --fresh
for g in walk run; do
  timed "one_body_$g" $PY -m biped_opt.simulate --params "results/one_body/$g.json" \
    --figures "results/one_body/figures_$g"
  timed "one_body_stability_$g" $PY -m biped_opt.stability --params "results/one_body/$g.json" \
    --x64 --out results/one_body/stability --figure "results/one_body/stability/$g.png"
done
