"""docs/commands.md lists every script under benchmarks/ and no other, and no page, Makefile line
or package comment names a benchmarks/ script that does not exist."""
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = re.compile(r"benchmarks/([\w.-]+\.(?:py|sh|csv))")


def scripts() -> set[str]:
    """The runnable scripts in benchmarks/ (*.py and *.sh)."""
    return {p.name for p in (ROOT / "benchmarks").iterdir() if p.suffix in (".py", ".sh")}


def listed() -> set[str]:
    """The scripts named in commands.md's "Benchmarks and calibration scripts" section."""
    page = (ROOT / "docs" / "commands.md").read_text()
    section = page.split("\n## Benchmarks and calibration scripts\n", 1)[1].split("\n## ", 1)[0]
    return {n for n in SCRIPT.findall(section) if not n.endswith(".csv")}


def test_the_script_table_lists_what_is_in_benchmarks():
    assert {"throughput.py", "gpu_figures.sh", "compare_methods.py"} <= scripts()
    assert sorted(scripts() - listed()) == []
    assert sorted(listed() - scripts()) == []


def test_no_reference_to_a_missing_benchmark_script():
    sources = [ROOT / "README.md", ROOT / "Makefile", *(ROOT / "docs").glob("*.md"),
               *(ROOT / "biped_opt").rglob("*.py"), *(ROOT / "benchmarks").glob("*.*")]
    present = {p.name for p in (ROOT / "benchmarks").iterdir()}
    missing = {f"{src.relative_to(ROOT)}: benchmarks/{name}"
               for src in sources if src.is_file()
               for name in SCRIPT.findall(src.read_text(errors="replace"))
               if name not in present}
    assert sorted(missing) == []
