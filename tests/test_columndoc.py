"""docs/columns.md (biped_opt.columndoc) lists every glossary column once, by section and
family, each meaning's gist."""
import numpy as np

from biped_opt import columndoc, glossary, params


def test_markdown_lists_each_column_once():
    rows = [r for r in columndoc.markdown().splitlines() if r.startswith("| `")]
    names = [n for r in rows for n in r.split(" | ")[0].split("`")[1::2]]
    known = [*params.SPECS, *glossary.METRICS, *glossary.OTHER, *glossary.TABLES]
    assert sorted(names) == sorted(set(known))
    assert "| `speed` | m/s |" in columndoc.markdown()
    assert np.all([r.count("|") == 4 for r in rows])


def test_a_family_shares_a_row_and_a_command_its_section():
    """The four springs' constants are one row; a column a command's name opens is listed in
    that command's section with the name left out."""
    page = columndoc.markdown()
    assert "| `S.K11`, `S.K12`, `S.K21`, `S.K22` | N/m | spring constant of S<ij> |" in page
    assert "| `by_speed_gait`, `by_stability_gait` | class | presets: by_<x>_member's gait" in page
    assert "| `duty_r`, `duty_l` | - | duty factor of the right (_r) or left (_l) leg |" in page
    assert "| `walk.class`, `walk.forward`," in page  # every criterion's share: one row
    pareto = page.split("\n## pareto\n")[1].split("\n## ")[0]
    assert "| `member` | text | front member name" in pareto
    # a column alone keeps its own text, its gist marked where the full text goes on
    assert "| `stop_reason` | text | why a search ended (`optim.SearchResult.stop_reason`) |" in page
    assert "| `best_fitness` | objective | history: best fitness so far, minimised ... |" in page


def test_the_page_prints_a_gist_and_the_metadata_the_full_text():
    """An entry of several parts prints its first on the page; `describe` joins them all."""
    unit, *parts = glossary.OTHER["speed_mean"]
    assert glossary.describe("speed_mean")[1].startswith("".join(parts) + "; ")
    assert f"| `speed_mean` | {unit} | {parts[0]} ...;" in columndoc.markdown()


def test_docs_page_is_the_glossary():
    from pathlib import Path

    page = (Path(__file__).parents[1] / "docs" / "columns.md").read_text()
    assert page == columndoc.HEADER + columndoc.markdown(), \
        "regenerate with: python -m biped_opt.glossary > docs/columns.md"
