"""The stability command: bad input is one line and exit 2; a plain run writes under runs/."""
import subprocess
import sys

import pytest

from biped_opt import stability as st

# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("argv", [
    ["--preset", "nope"],
    ["--set", "C.w=abc"],
    ["--set", "S.K11=-5"],
    ["--mu-stick", "3"],
    ["--newton-iters", "-1"],
    ["--newton-iters", "many"],
    ["--params", "/nonexistent/p.json"],
    ["--figure", "out.txt"],
])
def test_cli_bad_input_is_one_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        st.run(argv + ["--out", "none"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")


def test_cli_module_entry_point_bad_input():
    r = subprocess.run([sys.executable, "-m", "biped_opt.stability", "--set", "C.B=200"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "C.B=200" in r.stderr and r.stdout == ""


def test_plain_run_does_not_write_over_committed_results():
    """The committed float64 results/stability/*.json are made by `make stability` only."""
    a = st.parser().parse_args(["--preset", "walk"])
    assert a.out == "runs/stability" and a.figure is None

