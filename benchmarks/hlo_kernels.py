"""What one physics step compiles to: the ops of the rollout's loop body in XLA's optimised HLO.

On a GPU every top-level op of the while body (a fusion, a custom call such as a Cholesky, a
cuBLAS gemm, a copy, ...) is at least one kernel launch per step, so their count is the
launch-latency floor of a small batch (a 610-world study) and their kinds show what XLA could
not fuse. Nested loops (the step's own small while loops) are counted with their trip count
unknown, once each.

    python benchmarks/hlo_kernels.py --batch 610                 # default step
    python benchmarks/hlo_kernels.py --batch 610 --engine mjx    # MJX's generic stages
    python benchmarks/hlo_kernels.py --batch 1024 --engine planar --unroll 4 --json
    python benchmarks/hlo_kernels.py --batch 610 --jacobian sparse --json
    XLA_FLAGS=--xla_gpu_triton_gemm_any=true python benchmarks/hlo_kernels.py --batch 610
"""
from __future__ import annotations

import argparse
import collections
import os
import pathlib
import re


# Ops that move no data or only rename it: no kernel.
FREE = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "after-all",
        "partition-id", "replica-id", "opt-barrier"}
_COMP = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")  # unindented header line
_INSTR = re.compile(r"^\s+(?:ROOT\s+)?%?[\w.\-]+\s*=\s*(?:\([^)]*\)|\S+)\s+([a-z][\w\-]*)\((.*)$")


def computations(text: str) -> dict[str, list[str]]:
    """Computation name -> its instruction lines, from HLO module text."""
    comps, name = {}, None
    for line in text.splitlines():
        m = _COMP.match(line)
        if m and not line[:1].isspace():
            name = m.group(1)
            comps[name] = []
        elif name is not None and line.strip() == "}":
            name = None
        elif name is not None:
            comps[name].append(line)
    return comps


def op_of(line: str) -> tuple[str, str] | None:
    m = _INSTR.match(line)
    if not m:
        return None
    op = m.group(1)
    if op == "custom-call":
        t = re.search(r'custom_call_target="([^"]+)"', line)
        return op, t.group(1) if t else "?"
    if op == "fusion":
        k = re.search(r"kind=(k\w+)", line)
        return op, k.group(1) if k else "?"
    return op, ""


def time_loop_body(comps: dict[str, list[str]]) -> str:
    """Name of the rollout's time loop body: of all while bodies, the one with the most
    instructions (the step's own nested loops are smaller)."""
    bodies = []
    for lines in comps.values():
        for line in lines:
            if re.search(r"\swhile\(", line):
                b = re.search(r"body=%?([\w.\-]+)", line)
                if b:
                    bodies.append(b.group(1))
    if not bodies:
        raise SystemExit("no while loop in the compiled module")
    return max(bodies, key=lambda b: len(comps.get(b, [])))


def emit(text: str, out: str | None) -> None:
    """Print a result and, with `out`, append it to that file."""
    print(text, end="")
    if out:
        with open(out, "a") as fh:
            fh.write(text)


def body_ops(text: str) -> collections.Counter:
    """Kernel-like ops of the outermost while loop's body (the time loop), nested loops'
    bodies included once."""
    comps = computations(text)
    seen, count = set(), collections.Counter()

    def walk(name):
        if name in seen or name not in comps:
            return
        seen.add(name)
        for line in comps[name]:
            o = op_of(line)
            if o is None or o[0] in FREE:
                continue
            if o[0] == "while":
                b = re.search(r"body=%?([\w.\-]+)", line)
                c = re.search(r"condition=%?([\w.\-]+)", line)
                count[("while", "")] += 1
                for x in (b, c):
                    if x:
                        walk(x.group(1))
                continue
            if o[0] in ("call", "conditional"):
                for callee in re.findall(r"(?:to_apply|branch_computations=\{|calls)=?%?([\w.\-]+)", line):
                    walk(callee)
            count[o] += 1

    walk(time_loop_body(comps))
    return count


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=610)
    ap.add_argument("--jacobian", choices=("dense", "sparse"), default="sparse")
    ap.add_argument("--unroll", type=int, default=1)
    ap.add_argument("--engine", choices=("planar", "mjx"), default=None,
                    help="smooth-dynamics engine (default: SimConfig's)")
    ap.add_argument("--packed", action="store_true", help="scan carry as one flat vector")
    ap.add_argument("--layout", choices=("auto", "fenced", "vmap"), default="auto",
                    help="evaluate's batch layout (SimConfig.layout; default auto: the backend's)")
    ap.add_argument("--dump", default=None, help="also write the optimised HLO text here")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default=None, help="append the table (or JSON line) to this file")
    a = ap.parse_args(argv)

    from biped_opt import cli, io as bio, provenance

    cli.setup_jax()

    from throughput import run_batch  # a sibling script: its folder is sys.path[0]

    from biped_opt.sim import simulator as sim

    engine = a.engine or sim.SimConfig().engine
    cfg = sim.SimConfig(duration=0.1, settle=0.05, jacobian=a.jacobian, unroll=a.unroll,
                        engine=engine, packed=a.packed, layout=a.layout)
    text = sim.lowered(cfg, run_batch(a.batch)).compile().as_text()
    if a.dump:
        pathlib.Path(a.dump).write_text(text)
    count = body_ops(text)
    rows = [{"op": op, "kind": kind, "count": n} for (op, kind), n in count.most_common()]
    kernels = sum(r["count"] for r in rows if r["op"] != "while")
    # With unroll u the body holds u steps.
    out = {"device": provenance.device_name(), "batch": a.batch, "engine": engine,
           "jacobian": a.jacobian, "unroll": a.unroll, "packed": a.packed, "layout": a.layout,
           "kernel_ops_per_body": kernels, "kernel_ops_per_step": kernels / a.unroll, "ops": rows}
    flags = os.environ.get("XLA_FLAGS", "")
    out["xla_flags"] = flags
    if a.json:
        text = bio.dumps(out, indent=None) + "\n"
    else:
        text = (f"\n# Loop body of the rollout on {out['device']}, batch {a.batch}, engine "
                f"{engine}, jacobian {a.jacobian}, unroll {a.unroll}"
                f"{', packed' if a.packed else ''}, layout {a.layout}{', XLA_FLAGS=' + flags if flags else ''}: "
                f"{kernels} kernel-like ops per loop body, {kernels / a.unroll:g} per step"
                f"\n\n| op | kind | count |\n|---|---|---|\n"
                + "".join(f"| {r['op']} | {r['kind']} | {r['count']} |\n" for r in rows))
    emit(text, a.out)


if __name__ == "__main__":
    main()
