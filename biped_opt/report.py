"""`python -m biped_opt.report`: a README of the studies from their summary tables.

Compares the reproduced Fig. 7 with the paper's two claims: (1) there is a preferred offset B
with maximum speed inside the swept range, (2) running is less sensitive to friction than
walking, in particular at its preferred speed. Every number is read from
STUDIES/<name>/summary.csv and config.json; every study found there is reported, and every
study file in --definitions that has not been run is listed as such. The Fig. 7 studies are
those that sweep the hip offset C.B alone; each is read for the gait of its preset.

A plain run writes runs/studies/README.md; the committed results/studies/README.md is made by
`make report` (`--out results/studies`).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import TYPE_CHECKING

from biped_opt import cli, params
from biped_opt.params import ParamError

if TYPE_CHECKING:  # imported in the functions that read tables (pandas: about 1 s)
    import pandas as pd

STUDIES = pathlib.Path("results/studies")
DEFINITIONS = pathlib.Path("studies")
OUT = pathlib.Path("runs/studies")  # a plain run's folder; `make report` passes results/studies


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m biped_opt.report", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--studies", metavar="DIR", default=str(STUDIES),
                   help=f"folder of study outputs, one subfolder per study (default {STUDIES})")
    p.add_argument("--definitions", metavar="DIR", default=str(DEFINITIONS),
                   help=f"folder of study files (*.toml), to list those not run (default "
                        f"{DEFINITIONS})")
    p.add_argument("--out", metavar="DIR", default=str(OUT),
                   help=f"write DIR/README.md (default {OUT}; 'none': print only; the committed "
                        "report: --out results/studies, as `make report` does)")
    return p


def find_studies(root: pathlib.Path) -> dict[str, tuple[pd.DataFrame, dict]]:
    """{name: (summary, config)} of every study folder under `root` that holds both."""
    import pandas as pd

    out = {}
    for d in sorted(p for p in root.glob("*") if p.is_dir()):
        if (d / "summary.csv").is_file() and (d / "config.json").is_file():
            try:
                out[d.name] = pd.read_csv(d / "summary.csv"), json.loads((d / "config.json").read_text())
            except (OSError, ValueError) as e:
                raise ParamError(f"study {str(d)!r} cannot be read ({type(e).__name__})") from None
    return out


def defined_studies(folder: pathlib.Path) -> dict[str, dict]:
    """{name: {"sweep": [...], "preset": ..., "source": ...}} of the valid study files."""
    from biped_opt.experiments.study import load_study

    out = {}
    for f in sorted(folder.glob("*.toml")):
        try:
            c = load_study(f)
        except ParamError:
            continue
        out[c.name] = {"sweep": c.swept, "preset": c.preset, "source": str(f)}
    return out


def _order(conf: dict, name: str):
    """1-D before 2-D, by swept parameter, walk before run: the paper's order."""
    sweep = list(conf["sweep"])
    return (len(sweep), [params.DESIGN_NAMES.index(k) for k in sweep if k in params.DESIGN_NAMES],
            conf.get("preset") != "walk", name)


def _is_fig7(conf: dict) -> bool:
    return list(conf["sweep"]) == ["C.B"]


def _not_run(name: str, d: dict, root: pathlib.Path) -> str:
    return (f"- `{name}`: not run yet (`python -m biped_opt.study {d['source']} --out "
            f"{root / name}`).")


def _lead(root: pathlib.Path, name: str, s, gait: str, best) -> tuple[str, bool]:
    """The report's cell on the preferred B's lead over the next B of its class on the same
    samples (`experiments.study.paired_lead`, from the study's table.csv), and whether that
    lead is short of the margin (the preferred B not resolved)."""
    import pandas as pd

    from biped_opt.analysis.statistics import runner_up
    from biped_opt.experiments import study

    nxt, path = runner_up(s, gait), root / name / "table.csv"
    if nxt is None:
        return "no runner-up", False
    if not path.is_file():
        return "no table.csv", False
    t = pd.read_csv(path, usecols=["C.B", "mu_stick", "mu_slide", "speed", "fell", "diverged"])
    d = study.paired_lead(t, ["C.B"], best, nxt)
    if d is None:
        return "not on the same samples", False
    verdict = study.resolved(d)
    return (f"{d.diff:+.4f} over {nxt['C.B']:g} deg, 2 s.e. {d.margin:.4f}: {verdict}",
            verdict != "resolved")


def fig7_section(run: dict, defined: dict, root: pathlib.Path) -> list[str]:
    from biped_opt.analysis.statistics import preferred

    out = ["## Fig. 7: speed against the hip offset B", ""]
    rows = []
    for name, (s, conf) in sorted(((n, v) for n, v in run.items() if _is_fig7(v[1])),
                                  key=lambda kv: _order(kv[1][1], kv[0])):
        gait = conf.get("preset", "walk")
        best = preferred(s, gait)
        classes = s["gait_majority"].value_counts().to_dict()
        if best is None:
            rows.append((name, gait, None, None, None, None, classes, conf, ("", False)))
            continue
        inside = s["C.B"].min() < best["C.B"] < s["C.B"].max()
        rows.append((name, gait, best["C.B"], best["speed_mean"], best["speed_std"],
                     inside, classes, conf, _lead(root, name, s, gait, best)))
    out += [_not_run(n, d, root) for n, d in defined.items() if n not in run and d["sweep"] == ["C.B"]]
    if rows:
        out += ["| study | gait | preferred B (deg) | max mean speed (m/s) | friction s.d. at the "
                "preferred B (m/s) | preferred B inside the range | its lead over the next B "
                "on the same samples (m/s) | majority classes over the sweep | device |",
                "|---|---|---|---|---|---|---|---|---|"]
    for name, gait, b, v, sd, inside, classes, conf, (ahead, _) in rows:
        dev = conf.get("device", "?")
        if b is None:
            out.append(f"| {name} | {gait} | none: no swept value is mostly {gait} | | | | | "
                       f"{classes} | {dev} |")
        else:
            out.append(f"| {name} | {gait} | {b:g} | {v:.3f} | {sd:.4f} | {'yes' if inside else 'no'} | "
                       f"{ahead} | {classes} | {dev} |")
    out.append("")
    ran = {r[1] for r in rows}
    # One claim per number of friction samples a value (the shipped pairs: 10 and 40).
    samples = sorted({r[7].get("friction_samples") for r in rows}, key=lambda n: (n is None, n))
    for n in samples:
        have = {r[1]: r for r in rows if r[2] is not None and r[7].get("friction_samples") == n}
        at = f" at {n} friction samples a value" if len(samples) > 1 else ""
        if "walk" in have and "run" in have:
            w, r = have["walk"], have["run"]
            agrees = r[4] < w[4]
            out.append(f"Paper's claim, running less sensitive to friction than walking at the "
                       f"preferred speed{at}: **{'reproduced' if agrees else 'not reproduced'}** "
                       f"(s.d. across friction samples {r[4]:.4f} m/s running at {r[2]:g} deg vs "
                       f"{w[4]:.4f} m/s walking at {w[2]:g} deg)"
                       + ("; the run's fastest B is itself not resolved against the next, so the "
                          "comparison is at a B the run study does not single out."
                          if r[8][1] else "."))
            out.append("")
        elif len(samples) == 1:
            why = [f"no {g} study of C.B has been run" if g not in ran else
                   f"the {g} study gives no swept value whose majority class is {g} (the "
                   f"reconstruction's preset does not give that gait over the sweep: see "
                   f"docs/calibration.md)" for g in ("walk", "run") if g not in have]
            out.append(f"Paper's claim on friction sensitivity cannot be checked: "
                       f"{'; '.join(why)}.")
            out.append("")
    return out


def other_section(run: dict, defined: dict, root: pathlib.Path) -> list[str]:
    out = ["## Amplitude, frequency and two-dimensional maps", ""]
    for name, (s, conf) in sorted(((n, v) for n, v in run.items() if not _is_fig7(v[1])),
                                  key=lambda kv: _order(kv[1][1], kv[0])):
        swept = list(conf["sweep"])
        ok = s[~s["gait_majority"].isin(["fall", "diverged"])].dropna(subset=["speed_mean"])
        if ok.empty:
            out.append(f"- `{name}`: every value fell or diverged.")
            continue
        best = ok.loc[ok["speed_mean"].idxmax()]
        where = ", ".join(f"{k} = {best[k]:g}" for k in swept)
        out.append(f"- `{name}` ({conf.get('device', '?')}): "
                   f"mean speed ranges {ok['speed_mean'].min():.3f} to {best['speed_mean']:.3f} m/s over "
                   f"the sweep (values whose majority class is not fall), fastest "
                   f"({best['gait_majority']}) at {where}; "
                   f"classes {s['gait_majority'].value_counts().to_dict()}; "
                   f"figure `{name}/figure.png`.")
    out += [_not_run(n, d, root) for n, d in defined.items()
            if n not in run and d["sweep"] != ["C.B"]]
    out.append("")
    return out


def report(root: pathlib.Path, definitions: pathlib.Path) -> str:
    """The report's Markdown for the study outputs under `root`."""
    run, defined = find_studies(root), defined_studies(definitions)
    lines = ["# Study results", "",
             "Generated by `python -m biped_opt.report` from each study's `summary.csv`; every "
             "study is regenerated by `make study-<name>` (tables: `table.parquet`/`.csv`, one row "
             "per world; `summary.csv`, one row per swept value; `config.json` with the device; "
             "`figure.png`; the wall time of the last run in `run_log.json`, not committed).", ""]
    lines += fig7_section(run, defined, root) + other_section(run, defined, root)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        root = pathlib.Path(a.studies)
        if not root.is_dir():
            raise ParamError(f"--studies {str(root)!r} is not a folder")
        text = report(root, pathlib.Path(a.definitions))
        if a.out != "none":
            from biped_opt import io

            out = pathlib.Path(a.out) / "README.md"
            io.atomic_write_text(out, text)
            print(f"wrote {out}", file=sys.stderr)
        print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
