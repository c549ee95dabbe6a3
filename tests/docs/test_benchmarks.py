"""benchmarks/ holds maintained tools only: docs/commands.md lists every script there and no
other, each has a make target, a test or is a GPU one-call script (or run by one), every other
file is data a page cites, and no page, Makefile line or package comment names a benchmarks/ file
that does not exist (a removed script is cited as `git show REV:benchmarks/NAME`). The known
answers of the tools that only read tables or text (class_agreement.py, hlo_kernels.py), and
regen_cpu.sh covering every committed result's make target."""
import fnmatch
import importlib.util
import pathlib
import re

import pandas as pd
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
# A benchmarks/ file named in a page, but not `REV:benchmarks/NAME` (a file in git history).
SCRIPT = re.compile(r"(?<![\w:])benchmarks/([\w.-]+\.(?:py|sh|csv))")
# The one script kept without a make target or a test: the calibration passes' evidence that
# docs/calibration.md and docs/model.md cite (its `table` no longer reproduces calibration.md's
# string-length rows: the lead decides whether it is fixed or goes with its findings in the docs).
UNTESTED = {"calibrate.py"}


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


def _load(name: str):
    """A benchmarks/ script as a module (its folder is not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _recipes() -> str:
    """The Makefile's recipe lines (tab-indented), where a target runs a script."""
    return "\n".join(line for line in (ROOT / "Makefile").read_text().splitlines()
                     if line.startswith("\t"))


def _make_targets() -> set[str]:
    """Every target the Makefile defines, the study-<name> pattern targets expanded."""
    text = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([\w-]+):(?!=)", text, flags=re.M))
    studies = re.search(r"addprefix study-,([^)]*)\)", text).group(1)
    return targets | {f"study-{n}" for n in studies.replace("\\", " ").split()}


def test_every_file_in_benchmarks_is_a_maintained_tool_or_cited_data():
    here = pathlib.Path(__file__).read_text()
    tests = "\n".join(p.read_text() for p in (ROOT / "tests").rglob("*.py")
                      if p.name != pathlib.Path(__file__).name)
    # This module's own known-answer tests: the scripts it loads or reads.
    tested_here = ({f"{n}.py" for n in re.findall(r'_load\("(\w+)"\)', here)}
                   | set(re.findall(r'"benchmarks" / "([\w.]+)"', here)))
    recipes, gpu_scripts = _recipes(), sorted((ROOT / "benchmarks").glob("gpu_*.sh"))
    gpu_runs = "\n".join(p.read_text() for p in gpu_scripts)
    pages = "\n".join(p.read_text() for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
    cited = re.findall(r"benchmarks/([\w.*-]+)", pages)  # names and globs (batched_search*.csv)
    orphans = []
    for path in sorted((ROOT / "benchmarks").iterdir()):
        name = path.name
        if path.is_dir():  # __pycache__
            continue
        if path.suffix in (".py", ".sh"):
            maintained = (f"benchmarks/{name}" in recipes  # a make target runs it
                          or f"benchmarks/{name}" in tests  # a test runs it
                          or f'"benchmarks" / "{name}"' in tests or name in tested_here
                          or name in {p.name for p in gpu_scripts}  # a GPU one-call script
                          or f"benchmarks/{name}" in gpu_runs  # run by one
                          or name in UNTESTED)
        else:  # data: a page cites it
            maintained = any(fnmatch.fnmatchcase(name, c) for c in cited)
        if not maintained:
            orphans.append(name)
    assert orphans == []
    assert {"compare_methods.py", "recheck_front.py", "throughput.py"} <= {
        n for n in SCRIPT.findall(recipes)}


def test_class_agreement_counts_the_worlds_that_changed_class():
    ca = _load("class_agreement")
    a = pd.read_parquet(ROOT / "results" / "studies" / "run_speed" / "table.parquet")
    b = a.copy()
    b["gait"] = b["gait"].astype(str)
    first = b["gait"].iloc[0]
    other = "walk" if first != "walk" else "run"
    b.loc[b.index[0], "gait"] = other
    share, moved = ca.agreement(a, b)
    assert share == pytest.approx((len(a) - 1) / len(a), abs=1e-12)
    assert moved.to_dict() == {f"{first} -> {other}": 1}
    assert ca.agreement(a, a)[0] == 1.0
    with pytest.raises(ValueError, match="different worlds"):
        ca.agreement(a, b.iloc[::-1].reset_index(drop=True))
    assert ca.main([str(ROOT / "results" / "studies" / "run_speed" / "table.parquet")]) == 2


# The shape of XLA's optimised HLO text: an entry with the time loop, whose body holds two
# fusions, a custom call and a nested loop (with one more fusion) besides free ops.
HLO = """\
%fused_a (p: f32[8]) -> f32[8] {
  %p = f32[8] parameter(0)
  ROOT %e = f32[8] exponential(%p)
}

%inner_body (t: (f32[8])) -> (f32[8]) {
  %t = (f32[8]) parameter(0)
  ROOT %f = f32[8] fusion(%t), kind=kLoop, calls=%fused_a
}

%inner_cond (t: (f32[8])) -> pred[] {
  %t = (f32[8]) parameter(0)
  ROOT %c = pred[] constant(true)
}

%step_body (s: (f32[8])) -> (f32[8]) {
  %s = (f32[8]) parameter(0)
  %g = f32[8] get-tuple-element(%s), index=0
  %f1 = f32[8] fusion(%g), kind=kLoop, calls=%fused_a
  %f2 = f32[8] fusion(%f1), kind=kInput, calls=%fused_a
  %ch = f32[8] custom-call(%f2), custom_call_target="cusolver_potrf"
  %w = (f32[8]) while(%s), condition=%inner_cond, body=%inner_body
  ROOT %r = (f32[8]) tuple(%ch)
}

%step_cond (s: (f32[8])) -> pred[] {
  %s = (f32[8]) parameter(0)
  ROOT %c = pred[] constant(true)
}

ENTRY %main (x: f32[8]) -> f32[8] {
  %x = f32[8] parameter(0)
  %w = (f32[8]) while(%x), condition=%step_cond, body=%step_body
  ROOT %o = f32[8] get-tuple-element(%w), index=0
}
"""


def test_hlo_kernels_counts_the_kernel_like_ops_of_the_time_loop_body():
    hk = _load("hlo_kernels")
    assert hk.time_loop_body(hk.computations(HLO)) == "step_body"
    assert dict(hk.body_ops(HLO)) == {("fusion", "kLoop"): 2, ("fusion", "kInput"): 1,
                                      ("custom-call", "cusolver_potrf"): 1, ("while", ""): 1}


def test_regen_cpu_runs_every_committed_result_make_target():
    script = (ROOT / "benchmarks" / "regen_cpu.sh").read_text()
    code = "\n".join(line for line in script.splitlines() if not line.lstrip().startswith("#"))
    runs = set(re.findall(r"\bmake ([\w-]+)", code))
    for names, prefix in re.findall(r"for s in ([^;]+); do\s+timed \"\$s\" make \"([\w-]*)\$s\"",
                                    code):
        runs |= {prefix + n for n in names.split()}
    page = (ROOT / "docs" / "results.md").read_text()
    table = page.split("\n## Every committed result\n", 1)[1].split("\n## ", 1)[0]
    committed = {t for row in table.splitlines() if row.startswith("| `results/")
                 or row.startswith("| the other")
                 for t in re.findall(r"`make ([\w-]+)`", row.split(" | ")[1])}
    assert {"simulate-walk", "pareto", "calibrate", "adoption", "studies"} <= committed
    # A GPU-size result (make <name>-gpu) regenerates on a GPU, not in the CPU script.
    committed = {t for t in committed if not t.endswith("-gpu")}
    # `make studies` is every study-<name>, then the report.
    studies = {t for t in _make_targets() if t.startswith("study-") and t != "study-one-body"}
    want = (committed - {"studies"}) | studies | {"report"}
    assert sorted(want - runs) == []
    assert sorted(runs - _make_targets()) == []
