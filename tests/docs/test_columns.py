"""docs/columns.md documents every column of every committed table (results/**/*.csv and
*.parquet), and the Parquet metadata written from the same glossary describes them all."""
import pathlib
import re
import subprocess

import pandas as pd
import pyarrow.parquet as pq

from biped_opt import glossary

ROOT = pathlib.Path(__file__).resolve().parents[2]


def committed_tables() -> list[pathlib.Path]:
    """The CSV and Parquet files git tracks under results/, so a table a command writes that the
    repository ignores (results/pareto/worlds.parquet) is not read; every one under results/
    outside a git checkout."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "results"],
                             capture_output=True, check=True).stdout.decode()
        paths = [ROOT / p for p in out.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        paths = list((ROOT / "results").rglob("*"))
    return sorted(p for p in paths if p.suffix in (".csv", ".parquet") and p.is_file())


def committed_columns() -> dict[str, list[str]]:
    """{column: [tables that hold it]} over every committed CSV and Parquet table."""
    cols: dict[str, list[str]] = {}
    for path in committed_tables():
        if path.suffix == ".parquet":
            names = pq.read_schema(path).names
        else:
            names = list(pd.read_csv(path, nrows=0).columns)
        for n in names:
            cols.setdefault(n, []).append(str(path.relative_to(ROOT)))
    return cols


def documented() -> set[str]:
    page = (ROOT / "docs" / "columns.md").read_text()
    first = re.findall(r"^\| (`[^|]+`) \|", page, flags=re.M)  # a row's names: `a`, `b`
    return {n for cell in first for n in re.findall(r"`([^`]+)`", cell)}


def test_committed_tables_are_found():
    cols = committed_columns()
    # The study tables, the Pareto map, the searches and the calibration are all read.
    assert {"speed", "gait_majority", "member", "best_fitness", "paper_met"} <= set(cols)
    assert len(cols) > 200


def test_every_committed_column_is_in_docs_columns_md():
    cols, docs = committed_columns(), documented()
    missing = {n: tables[0] for n, tables in cols.items() if n not in docs}
    assert not missing, ("columns of committed tables missing from docs/columns.md (add them "
                         "to biped_opt/glossary.py, then python -m biped_opt.glossary > "
                         f"docs/columns.md): {missing}")


def test_every_committed_column_has_a_unit_and_meaning_in_the_glossary():
    for n in committed_columns():
        unit, meaning = glossary.describe(n)
        assert unit and len(meaning) > 10, n


def test_every_committed_parquet_carries_the_glossarys_text_now():
    """A rerun of a table's command rewrites the same bytes: the column units and descriptions
    in each committed Parquet file are the glossary's current ones (after a glossary edit,
    `python -m biped_opt.glossary --annotate results` rewrites them, data untouched)."""
    from biped_opt import io

    stale = [str(p.relative_to(ROOT)) for p in committed_tables() if p.suffix == ".parquet"
             and io._parquet_bytes(pq.read_table(p)) != p.read_bytes()]
    assert not stale, ("Parquet tables whose column metadata is not the glossary's (run "
                       f"python -m biped_opt.glossary --annotate results): {stale}")
