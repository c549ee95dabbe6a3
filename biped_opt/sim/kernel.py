"""The planar engine's whole-rollout kernel on the CPU (`SimConfig(engine="planar-kernel")`).

XLA's CPU backend runs the planar step as hundreds of loop fusions per step, each a pass over the
batch through memory (docs/performance.md). Here the worlds run all their steps in one compiled
loop: the JAX step itself (`simulator.rollout_advance` of one biped, its carry packed as
`simulator.rollout_scan` packs it under `SimConfig.packed`) is traced once and written out as
scalar Python (`codegen`), so there is one definition of the step, the JAX function the "planar"
engine compiles. A Numba driver
(`source`) runs a range of worlds through all `n` steps and writes only the final packed carry;
within the range, blocks of `LANES` worlds step together in a loop over the lanes that LLVM
vectorises; one range per core runs in a thread of its own (the driver releases the GIL).

The generated module is written under the cache directory (`io.cache_dir()/kernels`, named by a
hash of its source, written atomically) and imported from there, so Numba's own on-disk cache
(`cache=True`, beside the module) lets a later process skip the compile.

`rollout_start` and `rollout_finish` stay JAX. The commands call the kernel from the host
between them (`evaluate_host`, through `simulator.evaluate_np`); inside a jitted function
(`simulator.evaluate_program`) it is one `jax.pure_callback` (`rollout`). It has no
derivatives: `jax.grad`, `jax.jvp` and `jax.jacfwd` through it raise one ParamError naming the
"planar" engine, whose step `simulator.step`, `rollout` and `trace` run for this engine too.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import os
import platform
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from biped_opt import io, params
from biped_opt.sim import codegen

ENGINE = "planar-kernel"
_LOCK = threading.Lock()  # one kernel call at a time (host devices call back concurrently)
# MXCSR's flush-to-zero and denormals-are-zero bits (x86's SSE control register).
_FTZ_DAZ = 0x8040
# Worlds stepped together by one thread: one AVX register of float32 (the vector loop over them
# is what makes the kernel fast: docs/performance.md).
LANES = 8


def _mxcsr_intrinsics():
    """(flush_denormals, restore_mxcsr) as Numba intrinsics: the first sets MXCSR's
    flush-to-zero and denormals-are-zero bits and returns the previous register, the second
    puts it back. Off x86 both do nothing (returning 0)."""
    import numba
    from llvmlite import ir
    from numba.core import cgutils
    from numba.extending import intrinsic

    x86 = platform.machine().lower() in ("x86_64", "amd64", "i686", "x86")

    def mxcsr_call(builder, name, slot):
        i8p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p]), name)
        builder.call(fn, [builder.bitcast(slot, i8p)])

    @intrinsic
    def flush_denormals(typingctx):
        def codegen(context, builder, signature, args):
            if not x86:
                return ir.Constant(ir.IntType(32), 0)
            slot = cgutils.alloca_once(builder, ir.IntType(32))
            mxcsr_call(builder, "llvm.x86.sse.stmxcsr", slot)
            old = builder.load(slot)
            builder.store(builder.or_(old, ir.Constant(ir.IntType(32), _FTZ_DAZ)), slot)
            mxcsr_call(builder, "llvm.x86.sse.ldmxcsr", slot)
            return old
        return numba.types.uint32(), codegen

    @intrinsic
    def restore_mxcsr(typingctx, value):
        def codegen(context, builder, signature, args):
            if x86:
                slot = cgutils.alloca_once(builder, ir.IntType(32))
                builder.store(args[0], slot)
                mxcsr_call(builder, "llvm.x86.sse.ldmxcsr", slot)
            return context.get_dummy_value()
        return numba.types.void(numba.types.uint32), codegen

    return flush_denormals, restore_mxcsr


def __getattr__(name):
    # The intrinsics import Numba, which only the kernel needs: made on first use (by the
    # generated module's import).
    if name in ("flush_denormals", "restore_mxcsr"):
        globals()["flush_denormals"], globals()["restore_mxcsr"] = _mxcsr_intrinsics()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def step_config(cfg):
    """The configuration whose step the kernel runs: `cfg` on the JAX planar engine, unfenced
    (`layout="vmap"`: `fusion.fence` is a fusion boundary for XLA, an identity for the values)."""
    return dataclasses.replace(cfg, engine="planar", layout="vmap")


def step_jaxpr(cfg, q, carry):
    """The closed jaxpr of one biped's packed step, (q (nq,), carry (nc,), k, settle) ->
    carry (nc,), for the leaves' shapes and dtypes of `q` and `carry` (one world's: arrays or
    `jax.ShapeDtypeStruct`s; traced abstractly, so nothing is compiled)."""
    from biped_opt.sim import simulator as sim

    step_cfg = step_config(cfg)
    spec = lambda tree: jax.tree.map(  # (a Python float is a scalar of the default float)
        lambda a: jax.ShapeDtypeStruct(np.shape(a), jnp.result_type(a)), tree)
    zeros = lambda tree: jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), spec(tree))
    flat = lambda tree: jax.eval_shape(lambda t: ravel_pytree(t)[0], spec(tree))

    def packed(qf, cf, k, settle):
        unravel_q = ravel_pytree(zeros(q))[1]  # (the zeros are dead code, left out by codegen)
        unravel_c = ravel_pytree(zeros(carry))[1]
        new = sim.rollout_advance(step_cfg, unravel_q(qf), unravel_c(cf), k, settle)
        return ravel_pytree(new)[0]

    scalar = jax.ShapeDtypeStruct((), jnp.int32)
    return jax.make_jaxpr(packed)(flat(q), flat(carry), scalar, scalar)


def source(closed) -> str:
    """The kernel module's source for the packed step `closed` (`step_jaxpr`).

    `rollout(q, c, n, settle, lo, hi)` runs `n` steps of worlds lo..hi-1 from their packed carry
    c (B, nc), in place, with their parameters q (B, nq); steps from `settle` on count in the
    metrics. Worlds go in blocks of `LANES`, whose states live in one small array (lane last)
    for all `n` steps; each step is a loop over the lanes that LLVM vectorises (the step has no
    call in it: sin and cos are inlined polynomials, `codegen`; no branch: selects), and every
    lane computes exactly what one world alone would (IEEE arithmetic, no fast-math), so a
    world's numbers do not depend on its block. The last block of a range repeats its last
    world. Denormal results flush to zero for the call (`flush_denormals`), as XLA's CPU
    backend computes.
    """
    nq, nc = (int(np.prod(v.aval.shape, dtype=int)) for v in closed.jaxpr.invars[:2])
    qn = [f"q{i}" for i in range(nq)]
    cn = [f"c{i}" for i in range(nc)]
    lines, outs = codegen.body(closed, [qn, cn, ["k"], ["settle"]], " " * 16, inline_trig=True,
                               helpers=True)
    w, off = LANES, nq * LANES
    # Unsigned indices: Numba then adds no negative-index wraparound, which would keep LLVM
    # from proving the lanes' loads and stores independent.
    at = lambda i: f"x[u + np.uint64({i})]"
    preamble = [
        "# Generated by biped_opt.sim.kernel from the JAX planar step; do not edit.",
        "import numba",
        "import numpy as np",
        "",
        "from biped_opt.sim.kernel import flush_denormals, restore_mxcsr",
        "",
        "",
    ]
    head = [
        *_jitted_helpers(),
        '@numba.njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)',
        "def rollout(q, c, n, settle, lo, hi):",
        "    mxcsr = flush_denormals()",
        f"    x = np.empty({(nq + nc) * w}, c.dtype)  # q then the carry, (value, lane)",
        f"    for b in range(lo, hi, {w}):",
        f"        for j in range({w}):",
        "            world = min(b + j, hi - 1)",
        f"            for i in range({nq}):",
        f"                x[i * {w} + j] = q[world, i]",
        f"            for i in range({nc}):",
        f"                x[{off} + i * {w} + j] = c[world, i]",
        "        for k in range(n):",
        f"            for j in range({w}):",
        "                u = np.uint64(j)",
        *(f"                {name} = {at(i * w)}" for i, name in enumerate(qn)),
        *(f"                {name} = {at(off + i * w)}" for i, name in enumerate(cn)),
    ]
    tail = [
        *(f"                {at(off + i * w)} = {o}" for i, o in enumerate(outs)),
        f"        for j in range(min({w}, hi - b)):",
        f"            for i in range({nc}):",
        f"                c[b + j, i] = x[{off} + i * {w} + j]",
        "    restore_mxcsr(mxcsr)",
        "    return c",
        "",
    ]
    consts, code = codegen.hoist_literals(head + lines + tail)
    return "\n".join(preamble + consts + ["", ""] + code)


def _jitted_helpers() -> list[str]:
    """`codegen.HELPERS` as Numba functions (each line of the source; LLVM inlines them)."""
    out = []
    for line in codegen.HELPERS.splitlines():
        if line.startswith("def "):
            out.append('@numba.njit(cache=True, error_model="numpy", nogil=True)')
        out.append(line)
    return [*out, "", ""]


def load(src: str):
    """The `rollout` of a kernel module's source: written once under `io.cache_dir()/kernels`
    (named by its hash) and imported from there, so Numba caches its compile beside it."""
    digest = hashlib.sha256(src.encode()).hexdigest()[:20]
    name = f"biped_opt_kernel_{digest}"
    if name in sys.modules:
        return sys.modules[name].rollout
    path = os.path.join(io.cache_dir(), "kernels", f"{name}.py")
    if not os.path.exists(path):
        io.atomic_write_text(path, src)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # Numba's cache imports the module by name when it loads
    spec.loader.exec_module(module)
    return module.rollout


def structure_step(cfg, structure):
    """`step_jaxpr` for one world's (q, carry) structure: ((shape, dtype) of each leaf, treedefs)
    of each (`structure`), the hashable key the compiled kernels are cached by."""
    (q_leaves, q_def), (c_leaves, c_def) = structure
    q = q_def.unflatten([jax.ShapeDtypeStruct(s, d) for s, d in q_leaves])
    carry = c_def.unflatten([jax.ShapeDtypeStruct(s, d) for s, d in c_leaves])
    return step_jaxpr(cfg, q, carry)


@functools.lru_cache(maxsize=16)
def _compiled(cfg, structure):
    """The kernel for one world's (q, carry) structure (`structure_step`)."""
    return load(source(structure_step(cfg, structure)))


def structure(tree):
    """((shape, dtype) of each leaf, treedef) of arrays, tracers or `jax.ShapeDtypeStruct`s."""
    leaves, treedef = jax.tree.flatten(tree)
    return tuple((tuple(a.shape), np.dtype(a.dtype)) for a in leaves), treedef


def threads() -> int:
    """Threads a kernel call runs on: one per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


@functools.lru_cache(maxsize=1)
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(threads(), thread_name_prefix="biped_opt_kernel")


def _host_call(fn, dtype, q, c, n, settle):
    """fn over every world of (q, c), in `threads()` contiguous ranges at once (the kernel
    releases the GIL). q and c come as the uint32 words of `dtype` arrays (see `_callback`)."""
    q = np.ascontiguousarray(np.asarray(q)).view(dtype)
    c = np.array(np.asarray(c), order="C").view(dtype)  # a copy: written in place
    cuts = np.linspace(0, len(c), min(threads(), len(c)) + 1).astype(int)
    with _LOCK:
        list(_pool().map(lambda i: fn(q, c, int(n), int(settle), cuts[i], cuts[i + 1]),
                         range(len(cuts) - 1)))
    return c.view(np.uint32)  # see `_callback`


def rollout(cfg, q, carry, n, settle):
    """`n` steps of every world of a batch, from `carry` (every leaf (B, ...)), on the kernel.

    Args:
      cfg: the simulator configuration (its step: `step_config`).
      q: `simulator.physical` of each world, every leaf (B, ...).
      carry: the rollout's carry (`simulator.rollout_start`), every leaf (B, ...).
      n, settle: steps to run and the first step the metrics count (ints or int32 scalars).

    Returns:
      the carry after `n` steps, as `carry`.
    """
    one = lambda tree: jax.tree.map(lambda a: a[0], tree)
    fn = _compiled(cfg, (structure(one(q)), structure(one(carry))))
    unravel_c = ravel_pytree(one(carry))[1]
    qf = jax.vmap(lambda t: ravel_pytree(t)[0])(q)
    cf = jax.vmap(lambda t: ravel_pytree(t)[0])(carry)
    out = _callback(functools.partial(_host_call, fn, np.dtype(cf.dtype)), qf, cf,
                    jnp.asarray(n, jnp.int32),
                    jnp.asarray(settle, jnp.int32))
    return jax.vmap(unravel_c)(out)


def _words(a):
    """a (B, n) float as its bytes, (B, n * itemsize / 4) uint32 (numpy in, numpy out)."""
    if isinstance(a, np.ndarray):
        return np.ascontiguousarray(a).view(np.uint32)
    w = jax.lax.bitcast_convert_type(a, jnp.uint32)
    return w.reshape(a.shape[0], -1)


def evaluate_host(cfg, batch, clock) -> dict:
    """`simulator.evaluate_program` of the kernel from the host, without a callback: `rollout_start`
    and `rollout_finish` are jitted programs of their own (JAX's persistent compilation cache keeps
    them; it keeps no program with a host callback, whose compile, about 5 s, a command would
    otherwise pay in every process) and the kernel is called directly in between.

    Args:
      cfg: the program's configuration (`simulator.program`).
      batch: every leaf (B, ...), on one device.
      clock: (n_steps, settle_steps), or None for cfg's own.

    Returns:
      dict of (B,) metric arrays.
    """
    fn, qf, cf, n, settle = prepare(cfg, batch, clock, _compiled)
    out = _host_call(fn, cf.dtype, _words(qf), _words(cf), n, settle).view(cf.dtype)
    return finish_packed(cfg, batch, jnp.asarray(out))


def prepare(cfg, batch, clock, compiled):
    """What a host call of a kernel needs: (kernel, q, carry, n, settle): the kernel
    `compiled(cfg, structure)` returns for the batch's one-world structure, the packed
    parameters (B, nq) and carry (B, nc) as numpy (`start_packed`), and the clock (cfg's own
    for None). The CPU's (`evaluate_host`) and the GPU's (`kernel_cuda.evaluate`)."""
    from biped_opt.sim import simulator as sim

    n, settle = sim.rollout_clock(cfg) if clock is None else clock
    q, carry = one_world(cfg, batch)
    fn = compiled(cfg, (structure(q), structure(carry)))
    qf, cf = (np.asarray(a) for a in start_packed(cfg, batch))
    return fn, qf, cf, n, settle


def one_world(cfg, batch):
    """(q, carry) of one world of `batch`, as shapes (`jax.eval_shape`). Traced once per
    configuration, leaf shapes and dtypes and float width (`_one_world`): a search calls the
    kernel every generation, and tracing `rollout_start` costs a third of a second."""
    spec = tuple(sorted((k, tuple(np.shape(v))[1:], np.dtype(v.dtype).str)
                        for k, v in batch.items()))
    return _one_world(cfg, spec, np.dtype(jnp.result_type(float)).str)


@functools.lru_cache(maxsize=64)
def _one_world(cfg, spec, _float):
    from biped_opt.sim import simulator as sim

    world = {k: jax.ShapeDtypeStruct(shape, np.dtype(dt)) for k, shape, dt in spec}
    return jax.eval_shape(lambda b: sim.rollout_start(cfg, b), world)


@functools.partial(jax.jit, static_argnums=0)
def start_packed(cfg, batch):
    """q and the carry of every world, packed: (B, nq), (B, nc)."""
    from biped_opt.sim import simulator as sim

    q, carry = jax.vmap(functools.partial(sim.rollout_start, cfg))(batch)
    pack = jax.vmap(lambda t: ravel_pytree(t)[0])
    return pack(q), pack(carry)


@functools.partial(jax.jit, static_argnums=0)
def finish_packed(cfg, batch, cf):
    """The metrics (`simulator.rollout_finish`) of every world's packed carry cf (B, nc); `batch`
    gives the carry's structure."""
    from biped_opt.sim import simulator as sim

    _, carry = one_world(cfg, batch)
    zeros = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), carry)
    carry = jax.vmap(ravel_pytree(zeros)[1])(cf)
    return jax.vmap(functools.partial(sim.rollout_finish, cfg))(carry)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _callback(host, qf, cf, n, settle):
    # The floats cross as their bytes in uint32 words: the callback runs in a thread where a
    # caller's `jax.enable_x64` context does not hold, and there JAX would convert a float64
    # argument, or check a float64 result, as float32.
    out = jax.pure_callback(host, jax.ShapeDtypeStruct(_words(cf).shape, jnp.uint32),
                            _words(qf), _words(cf), n, settle, vmap_method="sequential")
    words = cf.dtype.itemsize // 4
    if words > 1:
        out = out.reshape(cf.shape[0], cf.shape[1], words)
    return jax.lax.bitcast_convert_type(out, cf.dtype)


@_callback.defjvp
def _no_derivatives(host, primals, tangents):
    raise params.ParamError(
        f"engine {ENGINE!r} has no derivatives (jax.grad, jax.jacfwd): use engine 'planar' for "
        "gradient searches and Floquet analysis")
