"""docs/flags.md is `biped_opt.flagdoc`'s reading of every command's parser: it fails when a
parser's flags, defaults or help change and the page was not regenerated."""
import argparse
import ast
import pathlib

import pytest

from biped_opt import flagdoc

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "flags.md"
REGENERATE = "regenerate with: python -m biped_opt.flagdoc > docs/flags.md"


@pytest.fixture(scope="module")
def parsers():
    return flagdoc.parsers()


def test_every_command_with_a_parser_is_in_the_reference():
    """A new `python -m biped_opt.<command>` (a top-level module defining `parser`) is listed
    in flagdoc.COMMANDS, so its flags reach the page."""
    with_parser = set()
    for path in (ROOT / "biped_opt").glob("*.py"):
        tree = ast.parse(path.read_text())
        if any(isinstance(n, ast.FunctionDef) and n.name == "parser" for n in tree.body):
            with_parser.add(path.stem)
    assert with_parser == set(flagdoc.COMMANDS)


def test_docs_page_is_the_parsers(parsers):
    assert PAGE.read_text() == flagdoc.HEADER + flagdoc.markdown(parsers), REGENERATE


def test_every_flag_and_default_is_on_the_page(parsers):
    """Each command's every option string appears in its own section or in the shared table
    with the command named, with its default."""
    page = PAGE.read_text()
    shared = page.split("\n## Shared flags\n")[1].split("\n## ")[0]
    for command, p in parsers.items():
        section = page.split(f"\n## {command}\n")[1].split("\n## ")[0]
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            flag = flagdoc._cell(flagdoc._flag(a))
            row = f"| `{flag}` | {flagdoc._default(a)} |"
            own = row in section
            listed = any(line.startswith(row) and command in line.rsplit("|", 2)[1].strip().split(", ")
                         for line in shared.splitlines())
            assert own or listed, (command, flag, REGENERATE)


def test_a_changed_default_or_new_flag_changes_the_page(parsers):
    """The page would go stale on a parser edit: one default, one help text or one new flag
    gives another page."""
    page = flagdoc.markdown(parsers)
    p = flagdoc.parsers()["simulate"]
    p.set_defaults(duration=7.5)
    changed = dict(parsers, simulate=p)
    assert "| `--duration` | 7.5 |" in flagdoc.markdown(changed)
    assert flagdoc.markdown(changed) != page
    p = flagdoc.parsers()["report"]
    p.add_argument("--new-flag", type=int, default=3, help="a flag, m/s")
    assert "| `--new-flag` | 3 | a flag, m/s |" in flagdoc.markdown(dict(parsers, report=p))


def test_rows_read_switches_choices_and_percent_signs(parsers):
    rows = {c: {r[0]: r for r in flagdoc.rows(p)} for c, p in parsers.items()}
    assert rows["onebody"]["--no-periodic"][1] == "off"  # store_false: off unless given
    assert rows["calibrate"]["--modes MODE"][1] == "walk run both"
    assert rows["pareto"]["--speed-range LO HI"][1] == ""
    assert "--engine planar|mjx|planar-kernel" in rows["search"]
    assert "within 25 %)" in rows["robustness"]["--speed-tolerance FRACTION"][2]  # not %%
    assert rows["study"]["study"][2].startswith("study file (TOML)")
