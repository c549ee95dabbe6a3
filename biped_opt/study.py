"""`python -m biped_opt.study STUDY.toml`: parameter sweeps over friction samples (Fig. 7 and beyond).

A study file names a base preset, the parameters to sweep (one: a 1-D sweep; two: a grid), the
friction sampling, the duration and the seed:

    name = "run_speed"
    preset = "run"
    duration = 10.0          # s
    seed = 0
    [friction]
    samples = 10             # paper: 0.65 < mu_stick < 0.85, 0.45 < mu_slide < 0.65
    [sweep]
    "C.B" = { start = -25.0, stop = 5.0, step = 0.5 }   # or a list: "C.B" = [-10, -5, 0]
    [set]                    # optional fixed overrides
    "C.A" = 20.0

Every (swept value, friction sample) world runs in fixed-size chunks on the device, with a
checkpoint after each chunk; `--resume` skips finished chunks. Outputs go to
results/studies/<name>/: table.parquet/.csv (one row per world), summary.csv (one row per swept
value), config.json, figure.png, and summary.txt.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import pathlib
import sys
import time
import tomllib

import numpy as np
import pandas as pd

from biped_opt import cli, io, params
from biped_opt.params import ParamError

RESULTS = pathlib.Path("results/studies")
_KEYS = {"name", "preset", "description", "duration", "seed", "friction", "sweep", "set",
         "settle", "dt"}


def load_study(path) -> dict:
    """Parse and validate a study file into a resolved configuration dict."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ParamError(f"study file {str(path)!r} does not exist")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ParamError(f"study file {str(path)!r} is not valid TOML ({e})") from None
    unknown = set(raw) - _KEYS
    if unknown:
        raise ParamError(f"study field {sorted(unknown)[0]!r} is unknown; allowed: {', '.join(sorted(_KEYS))}")
    name = str(raw.get("name", path.stem))
    base = params.preset(str(raw.get("preset", "walk")))
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise ParamError("study field 'set' must be a table of dotted names")
    base.update(params.check_params(fixed))
    duration = _number(raw.get("duration", 10.0), "duration")
    if duration <= 0:
        raise ParamError(f"study field 'duration'={duration:g} must be positive (seconds)")
    settle = _number(raw.get("settle", 1.0), "settle")
    if not 0 <= settle < duration:
        raise ParamError(f"study field 'settle'={settle:g} must be in [0, duration)")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or seed < 0:
        raise ParamError(f"study field 'seed'={seed!r} must be a non-negative integer")
    fric = raw.get("friction", {})
    n_fric = fric.get("samples", 10) if isinstance(fric, dict) else fric
    if not isinstance(n_fric, int) or n_fric < 1:
        raise ParamError(f"study field 'friction.samples'={n_fric!r} must be a positive integer")
    ranges = dict(params.FRICTION_RANGE)
    for k in ("mu_stick", "mu_slide"):
        if isinstance(fric, dict) and k in fric:
            lo, hi = fric[k]
            params.check_value(k, lo), params.check_value(k, hi)
            if not lo <= hi:
                raise ParamError(f"study field 'friction.{k}'={fric[k]!r} must be [lo, hi] with lo <= hi")
            ranges[k] = (float(lo), float(hi))
    sweep = raw.get("sweep")
    if not isinstance(sweep, dict) or not sweep:
        raise ParamError("study field 'sweep' must name one or two parameters to sweep")
    if len(sweep) > 2:
        raise ParamError(f"study field 'sweep' names {len(sweep)} parameters; at most 2 (a grid)")
    axes = {}
    for k, spec in sweep.items():
        if k not in params.DESIGN_NAMES:
            raise ParamError(f"sweep parameter {k!r} is unknown; allowed: {', '.join(params.DESIGN_NAMES)}")
        vals = _values(k, spec)
        for v in vals:
            params.check_value(k, v)
        axes[k] = vals
    dt = raw.get("dt")
    if dt is not None:
        dt = cli.check_dt(_number(dt, "dt"), "study field 'dt'")
    return {"name": name, "preset": raw.get("preset", "walk"), "description": raw.get("description", ""),
            "base": base, "duration": duration, "settle": settle, "seed": seed,
            "friction_samples": n_fric, "friction_ranges": ranges, "sweep": axes,
            "dt": dt, "source": str(path)}


def _number(v, field) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParamError(f"study field {field!r}={v!r} must be a finite number")
    return float(v)


def _values(name, spec) -> list[float]:
    if isinstance(spec, list):
        if not spec:
            raise ParamError(f"sweep {name!r} is an empty list")
        return [_number(v, f"sweep.{name}") for v in spec]
    if isinstance(spec, dict):
        extra = set(spec) - {"start", "stop", "step"}
        if extra or not {"start", "stop", "step"} <= set(spec):
            raise ParamError(f"sweep {name!r} must be a list or {{start, stop, step}}")
        a, b, s = (_number(spec[k], f"sweep.{name}.{k}") for k in ("start", "stop", "step"))
        if s == 0:
            raise ParamError(f"sweep {name!r} has step 0")
        n = math.floor((b - a) / s + 1e-9) + 1
        if n < 1:
            raise ParamError(f"sweep {name!r} from {a:g} to {b:g} by {s:g} is an empty range")
        return [round(a + i * s, 10) for i in range(n)]
    raise ParamError(f"sweep {name!r} must be a list or {{start, stop, step}}")


def designs(study: dict) -> dict[str, np.ndarray]:
    """The grid of designs (d,) of every swept combination, base values elsewhere."""
    names = list(study["sweep"])
    combos = list(itertools.product(*study["sweep"].values()))
    out = {k: np.full(len(combos), float(v)) for k, v in study["base"].items()}
    for i, k in enumerate(names):
        out[k] = np.array([c[i] for c in combos], dtype=float)
    return out


def sim_config(study: dict):
    """The study's `simulator.SimConfig` (duration, settling time, its dt if it names one)."""
    from biped_opt.sim import simulator as sim

    kw = {"duration": study["duration"], "settle": study["settle"]}
    if study["dt"]:
        kw["dt"] = study["dt"]
    return sim.SimConfig(**kw)


def worlds(study: dict) -> dict:
    """Every (design, friction sample) world of the study, as flat arrays (designs x samples)."""
    import jax

    fr = params.sample_friction(jax.random.PRNGKey(study["seed"]), study["friction_samples"],
                                study["friction_ranges"])
    return params.cross(designs(study), fr)


def chunk_size(n_worlds: int) -> int:
    """Fixed chunk size per device class: big batches on accelerators, small on the CPU."""
    import jax

    cap = 16384 if jax.default_backend() != "cpu" else 128
    return max(1, min(cap, n_worlds))


def config_hash(study: dict, extra: dict) -> str:
    blob = json.dumps({**study, **extra}, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def chunk_hash(study: dict, cfg, size: int) -> str:
    """What a checkpointed chunk's numbers depend on: the study, the chunk size and the
    simulator's numerics (time step, model reading, mass-matrix factorisation). A resume after
    any of them changed recomputes the chunk instead of mixing old and new numbers."""
    return config_hash(study, {"chunk": size, "dt": cfg.dt, "geometry": repr(cfg.geometry),
                               "jacobian": cfg.jacobian})


def run_study(study: dict, out_dir: pathlib.Path, resume: bool = False, chunk: int | None = None,
              max_chunks: int | None = None, quiet: bool = False) -> pd.DataFrame | None:
    """Evaluate a study chunk by chunk with checkpoints; return the full table.

    `max_chunks` stops after that many newly computed chunks (returns None), which is how the
    tests interrupt a study.
    """
    from biped_opt.sim import simulator as sim

    cfg = sim_config(study)
    batch = worlds(study)
    n = len(batch["mu_stick"])
    size = chunk or chunk_size(n)
    n_chunks = math.ceil(n / size)
    h = chunk_hash(study, cfg, size)
    ckpt = out_dir / "checkpoint"
    if ckpt.exists() and not resume:
        for f in ckpt.glob("chunk_*.npz"):
            f.unlink()
    ckpt.mkdir(parents=True, exist_ok=True)
    done = {}
    if resume:
        for f in sorted(ckpt.glob("chunk_*.npz")):
            try:
                z = io.load_npz(f)
            except Exception:
                continue  # a corrupt checkpoint chunk is recomputed
            if str(z.get("hash")) == h:
                done[int(f.stem.split("_")[1])] = z
    todo = [i for i in range(n_chunks) if i not in done]
    computed = 0
    if todo:  # the figure's and table's libraries load while the device computes
        cli.preload("biped_opt.viz", "pyarrow.parquet")
    bar = cli.progress(n, f"study {study['name']}", "rollouts", initial=sum(
        min(size, n - i * size) for i in done))
    t0 = time.perf_counter()
    for i in todo:
        if max_chunks is not None and computed >= max_chunks:
            bar.close()
            return None
        lo, hi = i * size, min(n, (i + 1) * size)
        part = {k: v[lo:hi] for k, v in batch.items()}
        if hi - lo < size:  # pad to the fixed chunk size: one compile for the whole study
            part = {k: np.concatenate([v, np.repeat(v[-1:], size - (hi - lo))]) for k, v in part.items()}
        out = sim.evaluate_np(cfg, part)
        arrays = {k: np.asarray(v[: hi - lo]) for k, v in out.items() if k != "gait"}
        arrays["gait"] = np.asarray(out["gait"][: hi - lo]).astype(str)
        arrays["hash"] = np.array(h)
        io.save_npz(ckpt / f"chunk_{i:05d}.npz", arrays)
        done[i] = arrays
        computed += 1
        bar.update(hi - lo)
    bar.close()
    wall = time.perf_counter() - t0
    metrics_all = {k: np.concatenate([done[i][k] for i in range(n_chunks)])
                   for k in done[0] if k != "hash"}
    swept = list(study["sweep"])
    cols = {k: batch[k] for k in swept}
    cols.update({"mu_stick": batch["mu_stick"], "mu_slide": batch["mu_slide"],
                 "seed": np.full(n, study["seed"]), "speed": metrics_all["speed"],
                 "gait": metrics_all["gait"]})
    cols.update({k: v for k, v in metrics_all.items() if k not in cols})
    for k in params.DESIGN_NAMES:
        if k not in cols:
            cols[k] = batch[k]
    df = pd.DataFrame(cols)
    df.attrs["wall_s"] = wall
    return df


def summarise(df: pd.DataFrame, swept: list[str]) -> pd.DataFrame:
    """One row per swept value: speed across non-failed friction samples, fall rate, gait."""
    rows = []
    for key, g in df.groupby(swept, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        ok = ~(g["fell"].astype(bool) | g["diverged"].astype(bool))
        sp = g.loc[ok, "speed"]
        gaits = g["gait"].value_counts()
        rows.append({**dict(zip(swept, key)), "n": len(g), "n_ok": int(ok.sum()),
                     "speed_mean": sp.mean() if len(sp) else np.nan,
                     "speed_std": sp.std(ddof=0) if len(sp) else np.nan,
                     "speed_min": sp.min() if len(sp) else np.nan,
                     "speed_max": sp.max() if len(sp) else np.nan,
                     "fall_rate": float(g["fell"].astype(bool).mean()),
                     "diverged": int(g["diverged"].astype(bool).sum()),
                     "gait_majority": gaits.index[0],
                     "gait_share": float(gaits.iloc[0] / len(g))})
    return pd.DataFrame(rows)


def preferred(summary: pd.DataFrame, gait: str):
    """Row of maximum mean speed among swept values whose majority class is `gait` (or None)."""
    g = summary[summary["gait_majority"] == gait].dropna(subset=["speed_mean"])
    return None if g.empty else g.loc[g["speed_mean"].idxmax()]


def text_summary(summary: pd.DataFrame, swept: list[str], name: str) -> str:
    """The preferred value and maximum speed of each gait, and its friction sensitivity."""
    lines = [f"study {name}: {len(summary)} swept values"]
    for gait, g in summary.groupby("gait_majority"):
        g = g.dropna(subset=["speed_mean"])
        best = preferred(summary, gait)
        if best is None:
            lines.append(f"  {gait:8s}: no value without falls")
            continue
        where = ", ".join(f"{k}={best[k]:g}" for k in swept)
        lines.append(f"  {gait:8s}: max mean speed {best['speed_mean']:.3f} m/s at {where} "
                     f"(friction spread std {best['speed_std']:.4f} m/s, "
                     f"cv {best['speed_std'] / max(abs(best['speed_mean']), 1e-9):.2f}); "
                     f"median spread over its {len(g)} values {g['speed_std'].median():.4f} m/s")
    return "\n".join(lines)


def write_outputs(study: dict, df: pd.DataFrame, out_dir: pathlib.Path, device: str) -> str:
    from biped_opt.sim import model
    from biped_opt import viz

    swept = list(study["sweep"])
    io.write_table(df, out_dir / "table")
    summ = summarise(df, swept)
    io.write_table(summ, out_dir / "summary")
    text = text_summary(summ, swept, study["name"])
    wall = df.attrs.get("wall_s", float("nan"))
    text += f"\n  {len(df)} rollouts of {study['duration']:g} s in {wall:.1f} s on {device}"
    io.atomic_write_text(out_dir / "summary.txt", text + "\n")
    cfg = sim_config(study)
    io.write_json(out_dir / "config.json", {
        **study, "device": device, "wall_s": wall, "dt": cfg.dt, "jacobian": cfg.jacobian,
        "geometry": dataclasses.asdict(model.Geometry())})
    title = f"{study['name']} ({study['preset']} preset, {study['friction_samples']} friction samples)"
    if len(swept) == 1:
        unit = params.SPECS[swept[0]].unit
        viz.sweep_figure(summ, swept[0], out_dir / "figure.png", title, unit=unit)
    else:
        viz.map_figure(summ, swept[0], swept[1], out_dir / "figure.png", title)
    return text


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", help="study file (TOML), e.g. studies/run_speed.toml")
    p.add_argument("--resume", action="store_true", help="skip chunks finished by an earlier run")
    p.add_argument("--out", default=None, help="output directory (default results/studies/<name>)")
    p.add_argument("--chunk", type=int, default=None,
                   help="worlds per device batch (default: 16384 on a GPU, 128 on the CPU)")
    p.add_argument("--duration", type=float, default=None, help="override the study's duration (s)")
    p.add_argument("--dt", type=float, default=None,
                   help="override the time step (s; default the study's, else 0.00025; 0.000125 "
                        "converges walking speeds to 1 %%, docs/model.md)")
    return p


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        study = load_study(a.study)
        if a.duration is not None:
            if not (math.isfinite(a.duration) and a.duration > 0):
                raise ParamError(f"--duration={a.duration} must be a positive number of seconds")
            study["duration"] = a.duration
        if a.dt is not None:
            study["dt"] = cli.check_dt(a.dt)
        if a.chunk is not None and a.chunk < 1:
            raise ParamError(f"--chunk={a.chunk} must be a positive integer")
        cli.setup_jax()
        out_dir = pathlib.Path(a.out) if a.out else RESULTS / study["name"]
        t0 = time.perf_counter()
        df = run_study(study, out_dir, resume=a.resume, chunk=a.chunk)
        text = write_outputs(study, df, out_dir, cli.device_name())
        print(text)
        print(f"wrote {out_dir}/ (table, summary, config, figure) in "
              f"{time.perf_counter() - t0:.1f} s total on {cli.device_name()}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
