"""The stability command: bad input is one line and exit 2; a plain run writes under runs/."""
import subprocess
import sys

import pytest

from biped_opt import stability as st
from biped_opt.analysis import period_map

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



def test_headline_and_figure_show_jacfwd_and_the_best_fd_step(tmp_path, monkeypatch, capsys):
    """The figure's dots are the multipliers the headline certifies (jacfwd), its circles and
    the headline's FD number those of the FD check's step (by default the scan's best)."""
    import numpy as np

    from tests.figure_checks import capture

    eig = np.array([0.4 + 0.35j, 0.4 - 0.35j, 0.1 + 0j])  # |mu| 0.5315, 0.5315, 0.1
    fd_eig = eig * (1 + 1e-7)

    def analysed(cfg, p, *args, **kw):
        row = {"max_abs_err": 3e-8, "max_rel_err": 1e-8, "eig_err": 2e-7,
               "max_multiplier": float(abs(fd_eig[0])), "finite": True}
        mult = [{"re": e.real, "im": e.imag, "abs": abs(e)} for e in eig]
        return {"period_s": 0.5, "dt": cfg.dt, "steps_per_period": 2000.0, "settle_periods": 8,
                "fell": False, "diverged": False, "settle_history": [1e-9], "advance_last": 0.2,
                "speed_settled": 0.4, "speed_fixed_point": 0.4, "residual": 1e-13,
                "converged": True, "newton_iters_used": 1, "w_hz": 2.0, "stable": True,
                "multipliers": mult, "max_multiplier": float(abs(eig[0])),
                "dominant_mode": [{"state": "v_knee_l", "weight": 0.7}],
                "fd": dict(row, eps=6e-8, step="best of scan", multipliers=mult),
                "fd_scan": [dict(row, eps=6e-6, max_rel_err=1e-2, max_multiplier=0.607),
                            dict(row, eps=6e-8)],
                "fd_best": dict(row, eps=6e-8), "fd_agrees": True,
                "_eigvals": eig, "_fd_eigvals": fd_eig}

    monkeypatch.setattr(period_map, "analyse", analysed)  # what the command calls
    figs = capture(monkeypatch)
    png = tmp_path / "walk.png"
    assert st.run(["--preset", "walk", "--out", "none", "--figure", str(png)]) == 0
    head = capsys.readouterr().out
    assert "max |mu|    0.5315 (jacfwd), 0.5315 (finite differences, step 6e-08) -> stable" in head
    assert "FD check    step 6.0e-08 (best of scan)" in head
    ax = figs[-1].axes[0]
    dots, circles = ax.lines[-2:]
    np.testing.assert_allclose(dots.get_xdata() + 1j * dots.get_ydata(), eig)
    np.testing.assert_allclose(circles.get_xdata() + 1j * circles.get_ydata(), fd_eig)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[-2:] == ["autodiff (jacfwd)", "finite differences, step 6e-08"]
    title = figs[-1].get_suptitle().replace("\n", " ")
    assert "FD step 6e-08, best of scan" in title and title.endswith("max |mu| = 0.5315")
