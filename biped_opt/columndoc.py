"""docs/columns.md: the column glossary (`biped_opt.glossary`) as one Markdown table per
section, one row per column or per family of columns, each meaning as its gist (the full text,
which the Parquet metadata stores, is `glossary.describe`'s). `python -m biped_opt.glossary`
prints the page."""
from __future__ import annotations

import collections
import itertools
import re

from biped_opt import glossary, params
from biped_opt.analysis import criteria
from biped_opt.vocabulary import MUSCLE_NAMES, SPRINGS

# The page's sections after the shared columns: the gait-shape metrics, then a column whose
# meaning opens with a command's name (as written in the glossary) under that command, the
# name left out. A section's sentence says once what its rows share.
SECTIONS = {"search": "search", "compare_methods": "compare_methods", "pareto": "pareto",
            "one_body": "onebody", "onebody": "onebody", "robustness": "robustness",
            "calibrate": "calibrate", "adoption": "adoption"}
INTRO = {"gait shape": "Gait-shape metrics: in the scan with `MetricConfig.shape`, and trace "
                       "features of the same names (`analysis.features`; [model.md](model.md)).",
         "calibrate": "`<preset>.<name>` is a criterion's column of the summary; its source "
                      "and statement are in `results/calibration/criteria.csv` "
                      "([identification.md](identification.md))."}
SPRING = "S<ij>"  # in a family's row: the spring the column's name ends with
VARIES = "<x>"  # in a family's row: the part of the name that varies from column to column
_LEG = {"_r": "the right leg", "_l": "the left leg"}
_CRITERIA = {c.key for c in criteria.CRITERIA}
_CRITERION_ROW = "(summary): share of the preset's friction samples meeting the criterion"


def _gist(text: str | tuple[str, ...]) -> str:
    """An entry's text as the page prints it: its first part, "..." where the full text (the
    parts joined, `glossary.describe`) goes on."""
    return text if isinstance(text, str) else text[0] + (" ..." if len(text) > 1 else "")


def _page(name: str) -> tuple[str, str, str]:
    """(section, unit, meaning) as the page prints a column: its entry's gist, then its
    meaning in other tables' gist, the section's shared words left out."""
    if name in params.SPECS:
        return "", *glossary.describe(name)
    unit, *parts = next(d[name] for d in (glossary.METRICS, glossary.OTHER, glossary.TABLES)
                        if name in d)
    text = _gist(parts)
    if name in glossary.ELSEWHERE:
        text += "; " + _gist(glossary.ELSEWHERE[name]).replace(glossary.SHAPE, "gait shape: ")
    if text.startswith(glossary.SHAPE):
        return "gait shape", unit, text[len(glossary.SHAPE):]
    word = re.match(r"[a-z_]+", text)
    if word and word[0] in SECTIONS and text[word.end():word.end() + 1] in (":", " "):
        rest = text[word.end():].lstrip(" ")
        return SECTIONS[word[0]], unit, rest[1:].lstrip(" ") if rest.startswith(":") else rest
    return "", unit, text


def _families(name: str, text: str) -> list[str]:
    """The texts of the rows a column could share, its own first: the spring its name ends
    with (S.K11) as SPRING, a leg's _r/_l as both legs, the criteria as one row, or one run of
    the name's words (split at _ and .), the shortest first, that the text repeats (the first
    or every time) as VARIES."""
    out = [text]
    if name in _CRITERIA:
        out.append(_CRITERION_ROW)
    if name[-2:] in _LEG and _LEG[name[-2:]] in text:
        out.append(text.replace(_LEG[name[-2:]], "the right (_r) or left (_l) leg"))
    s = name[-2:]
    if s in SPRINGS and not name[-3:-2].isdigit():
        out.append(text.replace(f"S{s} ({MUSCLE_NAMES[s]})", SPRING).replace(f"S{s}", SPRING))
    parts = re.split(r"([_.])", name)  # words at the even places, separators between
    runs = itertools.combinations(range(0, len(parts) + 2, 2), 2)
    for i, j in sorted(runs, key=lambda r: r[1] - r[0]):
        run = re.escape("".join(parts[i:j - 1]))
        for count in (1, 0):
            out.append(re.sub(rf"(?<![A-Za-z0-9]){run}(?![A-Za-z0-9])", VARIES, text, count))
    return out


def sections() -> dict[str, list[tuple[list[str], str, str]]]:
    """{section: [(names, unit, meaning)]}: every glossary column once, in the glossary's
    order; columns whose meanings differ only where their names do (`_families`) share a row,
    in the family most columns share."""
    cols = [(n, *_page(n))
            for n in (*params.SPECS, *glossary.METRICS, *glossary.OTHER, *glossary.TABLES)]
    options = {n: [(s, u, f) for f in dict.fromkeys(_families(n, t))] for n, s, u, t in cols}
    count = collections.Counter(k for keys in options.values() for k in keys)
    groups: dict[tuple, list[tuple[str, str]]] = {}
    for n, _, _, text in cols:
        groups.setdefault(max(options[n], key=count.__getitem__), []).append((n, text))
    out: dict[str, list[tuple[list[str], str, str]]] = {"": [], "gait shape": []}
    out.update({s: [] for s in SECTIONS.values()})
    for (section, unit, text), members in groups.items():
        names = [n for n, _ in members]
        out[section].append((names, unit, text if len(names) > 1 else members[0][1]))
    return out


def markdown() -> str:
    """The glossary as Markdown tables (docs/columns.md), one per section."""
    lines = []
    for section, rows in sections().items():
        lines += [f"## {section or 'Shared columns'}", ""]
        lines += [INTRO[section], ""] if section in INTRO else []
        lines += ["| column | unit | meaning |", "|---|---|---|"]
        lines += [f"| {', '.join(f'`{n}`' for n in names)} | {u} | {d} |"
                  for names, u, d in rows]
        lines.append("")
    return "\n".join(lines)


HEADER = """# Result table columns

Every column of a table under `results/` (Parquet and CSV), with its unit. "Shared columns"
belong to no one command; a command's section lists its own, the command's name left out
("summary:" is its summary table). A row of several names is one quantity per name: `S<ij>` is
the spring the name ends with (%s), `<x>` the part of the names that varies. A meaning ending in
"..." is its gist: the Parquet files carry each column's full text as field metadata
(`glossary.describe(name)`). `python -m biped_opt.glossary > docs/columns.md` writes this page;
`make columns` also rewrites the committed Parquet files' metadata (data untouched).

""" % ", ".join(f"S{s} {m}" for s, m in MUSCLE_NAMES.items())
