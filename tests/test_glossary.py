"""The column glossary (biped_opt.glossary) covers every column the simulator reports."""
import jax
import numpy as np

from biped_opt import glossary, params
from biped_opt.sim import metrics


def test_every_metric_the_simulator_reports_has_a_unit():
    acc = metrics.init(jax.numpy.zeros(()), jax.numpy.zeros(()), shape=True)
    names = set(metrics.finalize(acc, 0.001, 9.3)) | {"gait"}
    assert set(metrics.SHAPE_KEYS) <= names
    missing = [n for n in names if glossary.describe(n) is None]
    assert not missing, missing


def test_parameters_take_their_units_from_params():
    for n in params.NAMES:
        assert glossary.describe(n) == (params.SPECS[n].unit, params.SPECS[n].description)
    assert glossary.describe("no_such_column") is None


def test_markdown_lists_each_column_once():
    rows = [r for r in glossary.markdown().splitlines() if r.startswith("| `")]
    names = [n for r in rows for n in r.split(" | ")[0].split("`")[1::2]]
    known = [*params.SPECS, *glossary.METRICS, *glossary.OTHER, *glossary.TABLES]
    assert sorted(names) == sorted(set(known))
    assert "| `speed` | m/s |" in glossary.markdown()
    assert np.all([r.count("|") == 4 for r in rows])


def test_a_family_shares_a_row_and_a_command_its_section():
    """The four springs' constants are one row; a column a command's name opens is listed in
    that command's section with the name left out."""
    page = glossary.markdown()
    assert "| `S.K11`, `S.K12`, `S.K21`, `S.K22` | N/m | spring constant of S<ij> |" in page
    assert "| `by_speed_gait`, `by_stability_gait` | class | presets: by_<x>_member's gait" in page
    pareto = page.split("\n## pareto\n")[1].split("\n## ")[0]
    assert "| `member` | text | front member name" in pareto
    # one spring's column alone keeps its own text
    assert "| `end_tension_S22` | N | gait shape: S22's, as end_tension_S21 |" in page


def test_docs_page_is_the_glossary():
    from pathlib import Path

    page = (Path(__file__).parents[1] / "docs" / "columns.md").read_text()
    assert page == glossary.HEADER + glossary.markdown(), \
        "regenerate with: python -m biped_opt.glossary > docs/columns.md"
