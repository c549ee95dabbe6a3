"""The package's layering rules, read from its import graph (`ast`; no module is imported).

- `biped_opt.vocabulary` (the names every room shares) imports neither JAX nor MuJoCo (nor
  what imports them), through every biped_opt module it imports in turn, and each of its names
  is defined there only (other modules import it);
- `viz` draws tables: it imports no `sim`, `optim` or `experiments` module;
- the simulator's configuration (`sim.config`) imports no engine: neither the engines' room
  (`sim.engines`) nor what they run (`compiled`, `pipeline`, `planar`, `kernel`, `codegen`) nor
  the step;
- a geometry's MjModel, addresses and planar constants are built in `sim.compiled` only;
- the library (`experiments`, `analysis`, `sim`, `optim`, `problems`, `viz`) imports no command:
  neither `biped_opt.cli` nor a `python -m biped_opt.<command>` module;
- a package module uses no other module's underscore name (`from m import _x`, `m._x`): what
  one module needs of another has a public name (tests may still reach into the module they
  test).

A package's `__init__.py` is not followed: `biped_opt/sim/__init__.py` imports MJX (to silence
its import notice); `biped_opt/__init__.py` imports neither JAX nor MuJoCo (tests/test_cli.py
checks the commands' parsers in a fresh interpreter).
"""
from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "biped_opt"
HEAVY = {"jax", "jaxlib", "mujoco", "evosax", "optax", "numba"}  # JAX, MuJoCo, what imports them
LIBRARY = ("experiments", "analysis", "sim", "optim", "problems", "viz")
# The `python -m biped_opt.<command>` modules, and the plumbing only commands share.
COMMANDS = {"cli", "simulate", "study", "search", "stability", "pareto", "onebody",
            "calibrate", "robustness", "adoption", "report", "compare_methods"}


def _name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _trees() -> dict[str, ast.Module]:
    return {name: ast.parse(path.read_text(), str(path)) for name, path in MODULES.items()}


TREES = _trees()


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module an ImportFrom in `module` names (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not MODULES[module].name == "__init__.py":
        base = base[:-1]
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports(module: str, tree: ast.Module | None = None) -> list[tuple[str, str | None, int]]:
    """(imported module, name taken from it or None, line) for every import of `module`,
    deferred ones inside functions included; `from biped_opt.x import y` names module
    `biped_opt.x.y` where that is a module."""
    out = []
    for node in ast.walk(tree or TREES[module]):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, node)
            for a in node.names:
                sub = f"{src}.{a.name}"
                out.append((sub, None, node.lineno) if sub in MODULES
                           else (src, a.name, node.lineno))
    return out


def closure(module: str) -> tuple[set[str], set[str]]:
    """(biped_opt modules `module` imports, transitively, itself included; the top-level
    packages outside biped_opt they import)."""
    seen, outside, todo = set(), set(), [module]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        for target, _, _ in imports(m):
            if target in MODULES:
                todo.append(target)
            elif target.split(".")[0] != "biped_opt":
                outside.add(target.split(".")[0])
    return seen, outside


def room(module: str) -> str:
    """The package a module belongs to: 'sim' for biped_opt.sim.x, 'cli' for biped_opt.cli."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_the_graph_is_read():
    """The reader sees what is there: the simulator imports JAX and MuJoCo, the study runner
    the simulator, and every command module exists."""
    assert {"jax", "mujoco"} <= closure("biped_opt.sim.simulator")[1]
    assert "biped_opt.sim.simulator" in closure("biped_opt.experiments.study")[0]
    assert {f"biped_opt.{c}" for c in COMMANDS} <= set(MODULES)


def test_vocabulary_imports_neither_jax_nor_mujoco():
    assert "biped_opt.vocabulary" in MODULES
    modules, outside = closure("biped_opt.vocabulary")
    assert not outside & HEAVY, (sorted(outside & HEAVY), sorted(modules))


def _top_level_names(tree: ast.Module) -> dict[str, int]:
    """{name: line} of the names a module's top level assigns (imports are not assignments)."""
    out = {}
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) else [])
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    out[n.id] = node.lineno
    return out


def test_each_vocabulary_name_is_defined_once():
    names = {n for n in _top_level_names(TREES["biped_opt.vocabulary"]) if not n.startswith("_")}
    assert {"GAITS", "ENGINES", "SPRINGS", "MUSCLES", "GRAVITY"} <= names
    bad = [f"{m}:{line} defines {n}" for m in MODULES if m != "biped_opt.vocabulary"
           for n, line in _top_level_names(TREES[m]).items() if n in names]
    assert not bad, bad


def test_viz_imports_no_simulator_optimiser_or_runner():
    bad = [f"{m}:{line} imports {t}" for m in MODULES if room(m) == "viz"
           for t, _, line in imports(m)
           if t.startswith("biped_opt.") and room(t) in ("sim", "optim", "experiments")]
    assert not bad, bad


SIM_ENGINES = {f"biped_opt.sim.{m}" for m in
               ("compiled", "engines", "pipeline", "planar", "planar_compiler", "planar_solve",
                "fusion", "kernel", "codegen", "dynamics", "simulator")}


def test_the_simulator_config_imports_no_engine():
    modules, _ = closure("biped_opt.sim.config")
    assert not modules & SIM_ENGINES, sorted(modules & SIM_ENGINES)


# What a geometry compiles to is built in one place (`sim.compiled`) and handed down from there.
COMPILERS = {"biped_opt.sim.model": ("build_model", "indices"),
             "biped_opt.sim.planar_compiler": ("compile_model",)}


def _compiler_uses(tree: ast.Module, module: str) -> list[str]:
    """'line: m.f' for each use in `tree` of a function of COMPILERS (as `alias.f` or imported
    by name)."""
    aliases, out = {}, []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            src = _resolve(module, node)
            for a in node.names:
                if f"{src}.{a.name}" in COMPILERS:
                    aliases[a.asname or a.name] = f"{src}.{a.name}"
                elif a.name in COMPILERS.get(src, ()):
                    out.append(f"{node.lineno}: from {src} import {a.name}")
        elif isinstance(node, ast.Import):
            aliases.update({a.asname: a.name for a in node.names
                            if a.name in COMPILERS and a.asname})
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.attr in COMPILERS.get(aliases.get(node.value.id, ""), ())):
            out.append(f"{node.lineno}: {aliases[node.value.id]}.{node.attr}")
    return out


def test_the_compiled_model_is_built_in_one_place():
    """The simulator's MjModel, its addresses and the planar constants of a geometry are built
    by `sim.compiled` only; every other module takes them from `compiled(geometry)`."""
    bad = [f"{m}:{use}" for m in MODULES if m not in {"biped_opt.sim.compiled", *COMPILERS}
           for use in _compiler_uses(TREES[m], m)]
    assert not bad, bad
    found = _compiler_uses(ast.parse("from biped_opt.sim import model as mm\nmm.indices(1)\n"
                                     "from biped_opt.sim.planar_compiler import compile_model\n"),
                           "biped_opt.x")
    assert found == ["3: from biped_opt.sim.planar_compiler import compile_model",
                     "2: biped_opt.sim.model.indices"]
    assert _compiler_uses(TREES["biped_opt.sim.compiled"], "biped_opt.sim.compiled")


def test_the_library_imports_no_command():
    bad = [f"{m}:{line} imports {t}" for m in MODULES if room(m) in LIBRARY
           for t, _, line in imports(m)
           if t.startswith("biped_opt.") and t.count(".") == 1 and room(t) in COMMANDS]
    assert not bad, bad


def _private_uses(tree: ast.Module, module: str | None) -> list[str]:
    """`from m import _x` and `alias._x` (alias an imported biped_opt module other than
    `module`) in `tree`: 'line: m._x' each. Dunder names are public."""
    private = lambda n: n.startswith("_") and not n.startswith("__")
    aliases, out = {}, []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in MODULES and a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, node) if module else node.module or ""
            for a in node.names:
                sub = f"{src}.{a.name}"
                if sub in MODULES:
                    aliases[a.asname or a.name] = sub
                elif src in MODULES and src != module and private(a.name):
                    out.append(f"{node.lineno}: from {src} import {a.name}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and aliases.get(node.value.id, module) != module and private(node.attr)):
            out.append(f"{node.lineno}: {aliases[node.value.id]}.{node.attr}")
    return out


def test_no_module_uses_another_modules_private_names():
    bad = [f"{m}:{use}" for m in MODULES for use in _private_uses(TREES[m], m)]
    assert not bad, bad


@pytest.mark.parametrize("source, found", [
    ("from biped_opt.sim import simulator as sim\nsim._step(1)\n", ["2: biped_opt.sim.simulator._step"]),
    ("from biped_opt.sim.planar import _stack\n", ["1: from biped_opt.sim.planar import _stack"]),
    ("from biped_opt.sim import simulator as sim\nsim.step(1)\nsim.__name__\n", []),
])
def test_the_private_name_reader(source, found):
    assert _private_uses(ast.parse(source), None) == found
