"""Calibration evidence for docs/calibration.md and docs/model.md ("Time step").

    .venv/bin/python benchmarks/calibrate.py table      # spring lengths vs N, ground sink (no rollouts)
    .venv/bin/python benchmarks/calibrate.py presets    # R6: 10 friction samples x walk/run, 10 s
    .venv/bin/python benchmarks/calibrate.py presets_r3 # the same under R3 (R6 without tie points)
    .venv/bin/python benchmarks/calibrate.py readings   # readings R0-R5 (5 s, 3 frictions)
    .venv/bin/python benchmarks/calibrate.py pass3      # unknowns varied one at a time on R3 (5 s, 3 frictions)
    .venv/bin/python benchmarks/calibrate.py pass3b     # around the strings cut at knee 30 deg
    .venv/bin/python benchmarks/calibrate.py dt         # R6: dt 0.5, 0.25, 0.125 ms, mean speeds (dt2, dt4, dt5: other dt sets)
    .venv/bin/python benchmarks/calibrate.py chaos      # R6: mu_stick + 1e-4 at the default dt
    .venv/bin/python benchmarks/calibrate.py integrators  # R6: Euler vs implicit damping over dt, 40 frictions
"""
from __future__ import annotations

import dataclasses
import sys
import time

import jax
import numpy as np

from biped_opt.problems import batches
from biped_opt.sim import model, simulator as sim
from biped_opt import params

G0 = model.Geometry()  # R6, the model's default geometry
# The readings before R6 had no tie-point offsets: R3 is R6 without them, R5 R3 with Table I's
# 0.02 m hip attachments (docs/calibration.md).
R3 = dataclasses.replace(G0, string_offset=(0.0, 0.0, 0.0, 0.0))
R5 = dataclasses.replace(R3, hip_front=0.02, hip_back=0.02)
FR10 = batches.sample_friction(jax.random.PRNGKey(0), 10)

# Readings R0-R5 (geometry overrides relative to R5).
OLD = dict(hip_front=0.04, hip_back=0.04, string_reference="walk", string_ref_hip=0.0,
           string_ref_knee=0.0, string_ref_ankle=0.0, init_knee=0.0,
           servo_kp=10.0, servo_kv=0.3, servo_torque=1.3)
READINGS = {
    "R0 previous default": OLD,
    "R1 R0 + stiff servo": dict(OLD, servo_kp=100.0, servo_kv=0.5, servo_torque=10.0),
    "R2 R1 + crouched string pose": dict(hip_front=0.04, hip_back=0.04, string_reference="walk"),
    "R3 R2 + strings cut for run": dict(hip_front=0.04, hip_back=0.04),
    "R4 R2 + l10=l11=0.02": dict(string_reference="walk"),
    "R5 R3 + l10=l11=0.02": {},
}


def table():
    """Spring length minus N and tension with legs straight, l10 = l11 = 0.04 m, no tie-point
    offsets, per way of cutting the strings (docs/calibration.md, "String lengths"); R6 adds -d
    of its offsets to x - N."""
    print("| strings | preset | x - N (mm), S11, S12, S21, S22 | tension (N) |")
    print("|---|---|---|---|")
    for rname, over in [("none (N is the whole path)", dict(OLD, string_reference=None)),
                        ("cut straight for S_walk (R0)", OLD),
                        ("cut at the crouch for S_walk (R2)", READINGS["R2 R1 + crouched string pose"]),
                        ("cut at the crouch for S_run (R3)", READINGS["R3 R2 + strings cut for run"]),
                        ("R6 (R3 with its tie points)", dict(READINGS["R3 R2 + strings cut for run"],
                                                             string_offset=G0.string_offset))]:
        g = dataclasses.replace(R5, **over)
        st = model.string_lengths(g)
        L = model.path_lengths(g, 0, 0, 0)  # legs straight
        for pname in ("walk", "run"):
            p = params.preset(pname)
            x = {s: L[s] - st[s] - p[f"S.N{s}"] for s in model.SPRINGS}
            ten = [max(0.0, p[f"S.K{s}"] * x[s]) for s in model.SPRINGS]
            print(f"| {rname} | {pname} | " + ", ".join(f"{1e3 * x[s]:+.1f}" for s in model.SPRINGS)
                  + " | " + ", ".join(f"{t:.0f}" for t in ten) + " |")
    print()
    W = G0.total_mass * sim.GRAVITY
    print("| y unit of Eq. 5 | sink, 4 points (m) | sink, 2 points (m) |")
    print("|---|---|---|")
    for unit, name in ((1.0, "m"), (0.04, "foot length l1 = 0.04 m (final)"), (0.01, "cm")):
        s4 = unit * (W / 4 / G0.ground_k) ** (1 / 3)
        s2 = unit * (W / 2 / G0.ground_k) ** (1 / 3)
        print(f"| {name} | {s4:.2e} | {s2:.2e} |")


def _run(cfg, designs, fr):
    b = {k: np.concatenate([batches.broadcast(d, fr)[k] for d in designs])
         for k in batches.broadcast(designs[0], fr)}
    return sim.evaluate_np(cfg, b)


KEYS = ("speed", "duty", "double_support", "flight", "grf_peaks", "multi_peak_frac", "step_freq",
        "fall_time")


def presets(duration=10.0, base=G0, fr=FR10, label="defaults (R6)"):
    cfg = sim.SimConfig(duration=duration, geometry=base)
    t = time.time()
    o = _run(cfg, [params.preset("walk"), params.preset("run")], fr)
    print(f"# SimConfig(duration={duration}) {label}, {time.time() - t:.0f} s")
    print("| preset | mu_stick | mu_slide | " + " | ".join(KEYS) + " | gait |")
    print("|---|---|---|" + "---|" * (len(KEYS) + 1))
    n = len(fr["mu_stick"])
    for j, name in enumerate(("walk", "run")):
        for i in range(n):
            k = j * n + i
            print(f"| {name} | {fr['mu_stick'][i]:.4f} | {fr['mu_slide'][i]:.3f} | "
                  + " | ".join(f"{float(o[m][k]):.3f}" for m in KEYS) + f" | {o['gait'][k]} |")
    for j, name in enumerate(("walk", "run")):
        s = slice(j * n, (j + 1) * n)
        print(f"{name}: mean speed {o['speed'][s].mean():.4f} m/s, gaits "
              f"{dict(zip(*np.unique(o['gait'][s], return_counts=True)))}")


def dt_check(duration=10.0, dts=(0.0005, 0.00025, 0.000125)):
    res = {}
    for dt in dts:
        cfg = sim.SimConfig(duration=duration, dt=dt)
        o = _run(cfg, [params.preset("walk"), params.preset("run")], FR10)
        n = len(FR10["mu_stick"])
        res[dt] = [o["speed"][:n], o["speed"][n:]]
        print(f"dt={dt}: walk speeds {np.round(o['speed'][:n], 3).tolist()}, run "
              f"{np.round(o['speed'][n:], 3).tolist()}")
        print(f"dt={dt}: walk mean speed {o['speed'][:n].mean():.4f}, run {o['speed'][n:].mean():.4f}"
              f"; gaits walk {list(o['gait'][:n])}, run {list(o['gait'][n:])}")
    for j, name in enumerate(("walk", "run")):
        for d1, d2 in zip(dts[:-1], dts[1:]):
            a, b = res[d1][j].mean(), res[d2][j].mean()
            print(f"{name}: mean speed {a:.4f} ({d1 * 1e3:g} ms) vs {b:.4f} ({d2 * 1e3:g} ms): "
                  f"change {100 * (b - a) / abs(a):+.2f} %")


def integrators(duration=10.0, samples=40,
                runs=(("euler", 0.000125), ("euler", 0.00025), ("euler", 0.0005),
                      ("implicit", 0.00025), ("implicit", 0.0005), ("implicit", 0.001))):
    """Mean speed and friction spread of both presets per (integrator, dt), against Euler at the
    smallest dt (docs/model.md, "Time step"): 40 seed-0 friction samples, so the irregular run's
    sample noise on its mean (about 0.003 m/s) stays well under the 2 % tolerance."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), samples)
    res = {}
    for integ, dt in runs:
        t = time.time()
        o = _run(sim.SimConfig(duration=duration, dt=dt, integrator=integ),
                 [params.preset("walk"), params.preset("run")], fr)
        res[(integ, dt)] = (o, time.time() - t)
    ref = res[runs[0]][0]
    print(f"# {samples} friction samples (seed 0), {duration:g} s; change against {runs[0][0]} at "
          f"{runs[0][1] * 1e3:g} ms")
    print("| integrator | dt (ms) | walk mean (m/s) | change | walk s.d. | walk classes | "
          "run mean (m/s) | change | run s.d. | run classes | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (integ, dt), (o, wall) in res.items():
        cells = []
        for j in range(2):
            s_ = slice(j * samples, (j + 1) * samples)
            r = ref["speed"][s_].mean()
            m = o["speed"][s_].mean()
            cls = dict(zip(*np.unique(o["gait"][s_], return_counts=True)))
            cells += [f"{m:.4f}", f"{100 * (m / r - 1):+.2f} %", f"{o['speed'][s_].std():.4f}",
                      ", ".join(f"{k} {v}" for k, v in cls.items())]
        print(f"| {integ} | {dt * 1e3:g} | " + " | ".join(cells) + f" | {wall:.0f} |")


PROBE_KEYS = ("speed", "duty", "double_support", "flight", "grf_peaks", "step_freq")


def _probe(table: dict, keys=PROBE_KEYS, duration=5.0, base=R5):
    """One markdown row per (reading, preset): means over the first 3 friction samples, 5 s,
    each reading's overrides applied to `base`."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 3)
    for rname, over in table.items():
        cfg = sim.SimConfig(duration=duration, geometry=dataclasses.replace(base, **over))
        o = _run(cfg, [params.preset("walk"), params.preset("run")], fr)
        for j, name in enumerate(("walk", "run")):
            s = slice(3 * j, 3 * j + 3)
            print(f"| {rname} | {name} | " + " | ".join(f"{o[m][s].mean():.2f}" for m in keys)
                  + f" | {', '.join(o['gait'][s])} |", flush=True)


def readings(duration=5.0):
    _probe(READINGS, duration=duration)


# Unknowns the paper leaves open, each varied alone on R3.
PASS3 = {
    "default (R3)": {},
    "knee may hyperextend 5 deg": dict(knee_range=(-5.0, 150.0)),
    "knee may hyperextend 10 deg": dict(knee_range=(-10.0, 150.0)),
    "soft knee stop (10 N m/rad)": dict(knee_stop_stiffness=10.0),
    "stiff knee stop (200 N m/rad)": dict(knee_stop_stiffness=200.0),
    "servo damping kv 2": dict(servo_kv=2.0),
    "servo damping kv 5": dict(servo_kv=5.0),
    "ground damping b 10": dict(ground_b=10.0),
    "ground damping b 30": dict(ground_b=30.0),
    "stiction spring 2000 N/m": dict(stiction_stiffness=2000.0),
    "stiction spring 20000 N/m": dict(stiction_stiffness=20000.0),
    "ankle range +-30 deg": dict(ankle_range=(-30.0, 30.0)),
    "strings cut at knee 30 deg": dict(string_ref_knee=30.0),
}
# Around the one of them that gave a double-humped walk (strings cut at knee 30 deg).
PASS3B = {
    "strings cut at knee 22.5 deg": dict(string_ref_knee=22.5),
    "strings cut at knee 25 deg": dict(string_ref_knee=25.0),
    "strings cut at knee 27.5 deg": dict(string_ref_knee=27.5),
    "knee 25 deg + stiff knee stop": dict(string_ref_knee=25.0, knee_stop_stiffness=200.0),
    "knee 30 deg + stiff knee stop": dict(string_ref_knee=30.0, knee_stop_stiffness=200.0),
}


def pass3(duration=5.0, table=None):
    print("| reading | preset | speed | duty | double | flight | GRF peaks | multi-peak frac | "
          "step freq | gaits |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    _probe(table or PASS3, ("speed", "duty", "double_support", "flight", "grf_peaks",
                            "multi_peak_frac", "step_freq"), duration, base=R3)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "table"
    {"table": table, "presets": presets,
     "presets_r3": lambda: presets(base=R3, label="R3 (R6 without its tie points)"),
     "chaos": lambda: presets(fr=dict(FR10, mu_stick=FR10["mu_stick"] + 1e-4),
                              label="defaults, mu_stick + 1e-4"), "dt": dt_check, "dt2": lambda: dt_check(dts=(0.00025, 0.000125)),
     "dt4": lambda: dt_check(dts=(0.00025, 0.000125, 0.0000625, 0.00003125)),
     "dt5": lambda: dt_check(dts=(0.0005, 0.00025, 0.000125, 0.0000625, 0.00003125)), "readings": readings, "pass3": pass3,
     "pass3b": lambda: pass3(table=PASS3B), "integrators": integrators}[what]()
