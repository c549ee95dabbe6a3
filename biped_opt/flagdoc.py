"""The flag reference of every `python -m biped_opt.<command>`, read from the commands' parsers.

`docs/flags.md` is this module's output (`python -m biped_opt.flagdoc > docs/flags.md`), so the
page lists exactly the flags, defaults and help texts that `--help` shows;
tests/docs/test_flags.py fails when a parser changes and the page was not regenerated. A flag
that several commands define with the same help and default is listed once, under "Shared
flags", with the commands that take it.
"""
from __future__ import annotations

import argparse
import importlib
import re

from biped_opt import cli, params

# Every command module with a `parser()`, in the order docs/commands.md describes them.
COMMANDS = ("simulate", "study", "search", "pareto", "stability", "onebody", "calibrate",
            "adoption", "robustness", "report", "compare_methods")

HEADER = """# Command flags

Every flag of every `python -m biped_opt.<command>`, with its default and the help text that
`--help` prints (units in the text). An empty default means the help says what is used
(often the model's or a device-dependent value); `off` is a switch. What each command is for,
examples and outputs: [commands.md](commands.md). A help text's "(default X)" is left out where
X is the default column; READING stands for a reading of the paper: %s
([identification.md](identification.md#the-space)). Regenerate this page with
`python -m biped_opt.flagdoc > docs/flags.md`.
""" % params.READING_FORMAT


def parsers() -> dict[str, argparse.ArgumentParser]:
    """{command: its parser}, each built by the command module's `parser()`."""
    return {c: importlib.import_module(f"biped_opt.{c}").parser() for c in COMMANDS}


def _flag(a: argparse.Action) -> str:
    """The flag as written on a command line: `--engine planar|mjx|...`, `--set NAME=VALUE`,
    `--speed-range LO HI`, a positional's name; a flag without a metavar shows none."""
    if not a.option_strings:
        return a.metavar or a.dest
    name = ", ".join(a.option_strings)
    if a.choices is not None:
        return f"{name} {'|'.join(map(str, a.choices))}"
    if isinstance(a.metavar, tuple):
        return f"{name} {' '.join(a.metavar)}"
    return f"{name} {a.metavar}" if a.metavar else name


def _default(a: argparse.Action) -> str:
    if a.nargs == 0:  # store_true / store_false: a switch, off unless given
        return "off"
    return "" if a.default is None else cli.flag_value(a.default)


def rows(p: argparse.ArgumentParser) -> list[tuple[str, str, str]]:
    """(flag, default, help) of every argument of `p` but --help, in the parser's order; the
    help as `--help` prints it (`%%` as `%`)."""
    fmt = p._get_formatter()
    return [(_flag(a), _default(a), " ".join(fmt._expand_help(a).split()) if a.help else "")
            for a in p._actions if not isinstance(a, argparse._HelpAction)]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _short(flag: str, default: str, help: str) -> tuple[str, str, str]:
    """A row as the page prints it: the help's "(default X)" left out where X is the default
    column, and the reading format written once in HEADER as READING."""
    if default:
        help = re.sub(r" ?\(default " + re.escape(default) + r"\)", "", help)
    return flag, default, help.replace(params.READING_FORMAT, "READING")


def _table(head: tuple[str, ...], lines: list[tuple[str, ...]]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for flag, *rest in lines:
        out.append(f"| `{_cell(flag)}` | " + " | ".join(_cell(r) for r in rest) + " |")
    return out


def markdown(ps: dict[str, argparse.ArgumentParser] | None = None) -> str:
    """The reference of the parsers `ps` ({command: parser}; default every command's): the
    shared flags, then one table per command of its own flags."""
    ps = parsers() if ps is None else ps
    table = {c: [_short(*r) for r in rows(p)] for c, p in ps.items()}
    users: dict[tuple[str, str, str], list[str]] = {}
    for c, rs in table.items():
        for r in rs:
            users.setdefault(r, []).append(c)
    shared = [r for r, cs in users.items() if len(cs) > 1]
    lines = ["", "## Shared flags", ""]
    lines += _table(("flag", "default", "meaning", "commands"),
                    [(*r, ", ".join(users[r])) for r in shared])
    for c, rs in table.items():
        lines += ["", f"## {c}", ""]
        common = [r[0].split()[0] for r in rs if r in shared]
        if common:
            lines += ["Shared: " + ", ".join(f"`{f}`" for f in common) + ".", ""]
        lines += _table(("flag", "default", "meaning"), [r for r in rs if r not in shared])
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(HEADER + markdown(), end="")
