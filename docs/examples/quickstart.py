# %% [markdown]
# # biped_opt from Python: a study, a search and a figure
#
# Run it as a script (`python docs/examples/quickstart.py`) or cell by cell in a notebook
# (the `# %%` markers are Jupyter/VS Code cells). `QUICK=1` in the environment shrinks every
# size so the whole example takes about a minute on a 2-core CPU (the test suite runs it so).

# %%
import os
import pathlib
import tempfile

import matplotlib

matplotlib.use("Agg")
from matplotlib import pyplot as plt  # noqa: E402

from biped_opt import api  # noqa: E402
from biped_opt.sim.simulator import SimConfig  # noqa: E402

QUICK = os.environ.get("QUICK") == "1"
OUT = pathlib.Path(os.environ.get("OUT", tempfile.mkdtemp(prefix="biped_opt_")))
DURATION = 0.3 if QUICK else 10.0  # QUICK: the test suite's short rollout (tests/rollouts.py)

# %% [markdown]
# ## One design on ten floors
# `simulate_design` is `python -m biped_opt.simulate`: one row per friction sample.

# %%
run = api.preset("run")
# (QUICK: 6 samples, the size of the study's batch below, so both share one compilation.)
table = api.simulate_design(run, frictions=6 if QUICK else 10,
                            config=SimConfig.for_duration(DURATION))
print(table[["mu_stick", "mu_slide", "speed", "gait", "duty", "flight"]])

# %% [markdown]
# ## A small Fig. 7 study: speed against the hip offset B
# A study file is TOML; the same file runs with `python -m biped_opt.study`.

# %%
study_file = OUT / "mini_run_speed.toml"
study_file.write_text(f"""
name = "mini_run_speed"
preset = "run"
duration = {DURATION}
seed = 0
[friction]
samples = {2 if QUICK else 10}
[sweep]
"C.B" = [-8.0, -5.0, -2.0]
""")
study = api.run_study(study_file, out_dir=OUT / "mini_run_speed")
summary = study.table.groupby("C.B")["speed"].agg(["mean", "std"])
print(summary)

# %% [markdown]
# ## Plot it
# Every table is tidy (one row per world), so any figure can be drawn from it.

# %%
fig, ax = plt.subplots(figsize=(4, 3))
ax.errorbar(summary.index, summary["mean"], yerr=summary["std"], marker="o", capsize=3)
ax.set_xlabel("hip offset B (deg)")
ax.set_ylabel("speed (m/s)")
fig.tight_layout()
fig.savefig(OUT / "speed.png", dpi=100)
print(f"figure: {OUT / 'speed.png'}")

# %% [markdown]
# ## A small search: the most friction-robust run near the preset
# `SearchConfig` holds every flag of `python -m biped_opt.search`; the gait defaults to the
# start's class, and a candidate that falls is labelled, never scored as a number. Each
# generation also re-scores the incumbent (the preset at first) on 2 fresh friction draws.

# %%
from biped_opt.experiments.search import SearchConfig, verdict  # noqa: E402

cfg = SearchConfig(objective="stability", from_="run", budget=16 if QUICK else 96,
                   popsize=4 if QUICK else 8, frictions=2 if QUICK else 10,
                   duration=DURATION)
found = api.search(cfg, OUT / "search")
print(found.table[["candidate", "speed_mean", "speed_std", "falls", "gaits"]])
print(verdict(found.table, cfg))

# %% [markdown]
# ## Load any committed result
# `api.load` reads a study, map or search folder (or a JSON file).

# %%
committed = api.load("results/studies/run_speed")
print(committed.groupby("gait").size())
