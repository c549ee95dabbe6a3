"""A closed jaxpr of small static shapes -> the source of a plain Python function over scalars.

The whole-rollout kernel (`biped_opt.sim.kernel`) runs the JAX step itself, not a second copy of
it: the step is traced once (`jax.make_jaxpr`) and every equation is written out as Python over
scalars. Every array value becomes a row-major array of scalar local names (an (8,) leaf is eight
names); elementwise operations expand per element; slice, squeeze, stack, broadcast, reshape and
concatenate only rearrange names; reductions chain their elements left to right; nested `jit`
(and custom-derivative calls) are inlined; `cond` becomes if/elif/else over its inlined branches,
or selects when every branch is a few equations (branch-free code, which LLVM can vectorise);
`dot_general` sums its products left to right; with `inline_trig`, sin and cos are Cephes'
polynomials written out (no call left for LLVM to refuse vectorising). Constants carry their dtype (`np.float32(0.5)`), so a float32 program computes in float32 in
Python (numpy scalars) and in Numba alike. The source is valid Python; Numba compiles it
(`error_model="numpy"`: a division by zero gives inf or nan, as in JAX).

A primitive outside `SUPPORTED` raises NotImplementedError naming it.
"""
from __future__ import annotations

import math
import re

import numpy as np

# Elementwise primitives: a format of their operands' scalar atoms (float semantics as lax's:
# max/min propagate NaN, sign of NaN is NaN).
_UNARY = {
    "neg": "(-{0})", "sin": "np.sin({0})", "cos": "np.cos({0})", "tan": "np.tan({0})",
    "sqrt": "np.sqrt({0})", "exp": "np.exp({0})", "log": "np.log({0})",
    "log1p": "np.log1p({0})", "expm1": "np.expm1({0})", "tanh": "np.tanh({0})",
    "abs": "np.abs({0})", "sign": "np.sign({0})", "floor": "np.floor({0})",
    "ceil": "np.ceil({0})", "is_finite": "np.isfinite({0})", "square": "({0} * {0})",
    "atan": "np.arctan({0})", "asin": "np.arcsin({0})", "acos": "np.arccos({0})",
}
_BINARY = {
    "add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})",
    "max": "({0} if ({0} >= {1} or {0} != {0}) else {1})",
    "min": "({0} if ({0} <= {1} or {0} != {0}) else {1})",
    "lt": "({0} < {1})", "le": "({0} <= {1})", "gt": "({0} > {1})", "ge": "({0} >= {1})",
    "eq": "({0} == {1})", "ne": "({0} != {1})", "pow": "({0} ** {1})",
    "atan2": "np.arctan2({0}, {1})", "nextafter": "np.nextafter({0}, {1})",
}
_LOGICAL = {"and": "({0} & {1})", "or": "({0} | {1})", "xor": "({0} ^ {1})"}
# Primitives that only rename (their operand, same dtype and value).
_IDENTITY = ("copy", "copy_p", "optimization_barrier")
# Primitives whose body is one closed or open jaxpr, inlined.
_CALLS = {"jit": "jaxpr", "pjit": "jaxpr", "closed_call": "call_jaxpr", "core_call": "call_jaxpr",
          "custom_jvp_call": "call_jaxpr", "custom_vjp_call": "call_jaxpr",
          "custom_vjp_call_jaxpr": "fun_jaxpr", "checkpoint": "jaxpr", "remat": "jaxpr"}
_SHAPE = ("slice", "squeeze", "stack", "broadcast_in_dim", "reshape", "concatenate",
          "transpose", "expand_dims", "rev")
_REDUCE = ("reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "reduce_and", "reduce_or")
_OTHER = ("dot_general", "split", "div", "rem", "integer_pow", "select_n",
          "convert_element_type", "not", "clamp", "cond")
SUPPORTED = tuple(sorted({*_UNARY, *_BINARY, *_LOGICAL, *_IDENTITY, *_CALLS, *_SHAPE, *_REDUCE,
                          *_OTHER}))
# A `cond` whose every branch has at most this many equations becomes selects (see module doc).
SELECT_EQNS = 8


def literal(value, dtype) -> str:
    """The source of one scalar constant of `dtype` (`np.float32(0.5)`, `True`, `np.int32(3)`)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "True" if bool(value) else "False"
    if np.issubdtype(dtype, np.floating):
        v = float(value)
        text = ("np.nan" if math.isnan(v) else "np.inf" if v == math.inf
                else "(-np.inf)" if v == -math.inf else repr(v))
        return f"np.{dtype.name}({text})"
    if np.issubdtype(dtype, np.integer):
        return f"np.{dtype.name}({int(value)})"
    raise NotImplementedError(f"codegen: constants of dtype {dtype} are not supported")


# A typed scalar constant as `literal` writes it: np.float32(0.5), np.int32(-3), np.float32(np.nan).
_LITERAL = re.compile(r"np\.(?:float32|float64|int32|int64|uint32|uint64)\("
                      r"(?:-?[0-9][0-9.e+-]*|np\.nan|np\.inf|\(-np\.inf\))\)")


def hoist_literals(lines: list[str], prefix: str = "_K") -> tuple[list[str], list[str]]:
    """`lines` with every typed constant (`literal`'s np.float32(0.5)) replaced by a module-level
    name, and those names' definitions (`_K0 = np.float32(0.5)`, one per distinct constant).
    Numba (and numba-cuda) take a module's globals as compile-time constants of their type, so
    the compiled code is the same, while its type inference and lowering no longer resolve one
    call per constant (about 900 in the planar step): the kernel compiles faster."""
    names: dict[str, str] = {}

    def name(m):
        return names.setdefault(m.group(0), f"{prefix}{len(names)}")

    out = [_LITERAL.sub(name, line) for line in lines]
    return [f"{n} = {text}" for text, n in names.items()], out


class _Value:
    """An array value: `atoms`, an object ndarray (the value's shape) of scalar sources (local
    names or literals), and its dtype."""

    __slots__ = ("atoms", "dtype")

    def __init__(self, atoms: np.ndarray, dtype):
        self.atoms, self.dtype = atoms, np.dtype(dtype)


class _Stmt:
    """`targets` = `expr` (one line), or an if-chain: `branches` [(test or None, [stmts])]."""

    __slots__ = ("targets", "expr", "uses", "branches")

    def __init__(self, targets, expr=None, uses=(), branches=None):
        self.targets, self.expr, self.uses = tuple(targets), expr, set(uses)
        self.branches = branches


class _Writer:
    def __init__(self, prefix: str):
        self.prefix, self.count = prefix, 0

    def fresh(self) -> str:
        self.count += 1
        return f"{self.prefix}{self.count}"


def _names_in(expr: str, known) -> set:
    import re

    return {w for w in re.findall(r"[A-Za-z_][A-Za-z_0-9]*", expr) if w in known}


# With `helpers`, selects and max/min are calls of these (defined by the module that runs the
# code, `HELPERS`): a conditional expression is a branch in Numba's IR, whose passes (SSA,
# reaching definitions, type inference) grow with the branches, while a call of a small jitted
# function is one instruction there and is inlined by LLVM.
_HELPER_FORMATS = {"select": "_sel({0}, {1}, {2})", "max": "_max({0}, {1})",
                   "min": "_min({0}, {1})"}
HELPERS = f"""\
def _sel(c, a, b):
    return a if c else b


def _max(a, b):
    return {_BINARY["max"].format("a", "b")}


def _min(a, b):
    return {_BINARY["min"].format("a", "b")}
"""


class _Translator:
    def __init__(self, prefix: str, select_eqns: int, inline_trig: bool = False,
                 helpers: bool = False, unary=None):
        self.w = _Writer(prefix)
        self.select_eqns = select_eqns
        self.inline_trig = inline_trig
        self.helpers = helpers
        self.unary = {**_UNARY, **(unary or {})}
        self.defined: set[str] = set()

    def sel(self, c: str, a: str, b: str) -> str:
        """The expression `a if c else b` (a call of `_sel` with `helpers`)."""
        return (_HELPER_FORMATS["select"].format(c, a, b) if self.helpers
                else f"({a} if {c} else {b})")

    def binary(self, name: str) -> str:
        """The format of a binary primitive (max and min as helper calls with `helpers`)."""
        return _HELPER_FORMATS[name] if self.helpers and name in ("max", "min") else _BINARY[name]

    # -- statements --------------------------------------------------------------------------
    def emit(self, stmts: list, expr: str, uses_from) -> str:
        name = self.w.fresh()
        self.defined.add(name)
        stmts.append(_Stmt([name], expr, _names_in(expr, self.defined | uses_from)))
        return name

    def elementwise(self, stmts, fmt: str, operands: list[_Value], dtype, shape) -> _Value:
        arrays = [np.broadcast_to(o.atoms, shape) for o in operands]
        out = np.empty(shape, object)
        t = np.dtype(dtype).name if dtype is not None else ""
        for idx in np.ndindex(*shape):
            out[idx] = self.emit(stmts, fmt.format(*(a[idx] for a in arrays), t=t), self.inputs)
        return _Value(out, dtype)

    # -- jaxprs ------------------------------------------------------------------------------
    def jaxpr(self, jaxpr, consts, args: list[_Value], stmts: list) -> list[_Value]:
        env = {}

        def read(v):
            if hasattr(v, "val"):  # a Literal
                return _const(v.val, v.aval.dtype, v.aval.shape)
            return env[v]

        for v, c in zip(jaxpr.constvars, consts):
            env[v] = _const(c, v.aval.dtype, v.aval.shape)
        for v, a in zip(jaxpr.invars, args):
            env[v] = a
        for eqn in jaxpr.eqns:
            outs = self.eqn(eqn, [read(v) for v in eqn.invars], stmts)
            for v, o in zip(eqn.outvars, outs):
                env[v] = o
        return [read(v) for v in jaxpr.outvars]

    def eqn(self, eqn, ins: list[_Value], stmts) -> list[_Value]:
        name, p = eqn.primitive.name, eqn.params
        avals = [v.aval for v in eqn.outvars]
        shape = tuple(avals[0].shape) if avals else ()
        dtype = avals[0].dtype if avals else None
        if name in ("sin", "cos") and self.inline_trig:
            return [self.sincos(stmts, name, ins[0], dtype, shape)]
        if name in self.unary:
            return [self.elementwise(stmts, self.unary[name], ins, dtype, shape)]
        if name in _BINARY:
            return [self.elementwise(stmts, self.binary(name), ins, dtype, shape)]
        if name in _LOGICAL:
            return [self.elementwise(stmts, _LOGICAL[name], ins, dtype, shape)]
        if name == "not":
            fmt = "(not {0})" if ins[0].dtype == np.bool_ else "(~{0})"
            return [self.elementwise(stmts, fmt, ins, dtype, shape)]
        if name == "div":
            if np.issubdtype(dtype, np.integer):  # lax rounds toward zero, Python's // floors
                fmt = f"np.{np.dtype(dtype).name}(np.trunc({{0}} / {{1}}))"
            else:
                fmt = "({0} / {1})"
            return [self.elementwise(stmts, fmt, ins, dtype, shape)]
        if name == "rem":
            return [self.elementwise(stmts, "np.fmod({0}, {1})", ins, dtype, shape)]
        if name == "integer_pow":
            return [self.integer_pow(stmts, ins[0], p["y"], dtype, shape)]
        if name == "clamp":  # clamp(lo, x, hi)
            lo, x, hi = ins
            m = self.elementwise(stmts, self.binary("max"), [x, lo], dtype, shape)
            return [self.elementwise(stmts, self.binary("min"), [m, hi], dtype, shape)]
        if name == "select_n":
            return [self.select(stmts, ins[0], ins[1:], dtype, shape)]
        if name == "convert_element_type":
            return [self.convert(stmts, ins[0], np.dtype(p["new_dtype"]), shape)]
        if name in _IDENTITY:
            return list(ins)
        if name in _CALLS:
            return self.call(p[_CALLS[name]], ins, stmts)
        if name in _SHAPE:
            return [self.rearrange(name, p, ins, dtype, shape)]
        if name == "dot_general":
            return [self.dot_general(stmts, p["dimension_numbers"], ins, dtype, shape)]
        if name == "split":
            cuts = np.cumsum(p["sizes"])[:-1]
            return [_Value(np.array(part, object), dtype)
                    for part in np.split(ins[0].atoms, cuts, axis=p["axis"])]
        if name in _REDUCE:
            return [self.reduce(stmts, name, p["axes"], ins[0], dtype)]
        if name == "cond":
            return self.cond(stmts, p["branches"], ins[0], ins[1:], avals)
        raise NotImplementedError(
            f"codegen: primitive {name!r} is not supported (supported: {', '.join(SUPPORTED)})")

    def call(self, sub, ins, stmts):
        if hasattr(sub, "jaxpr"):  # a ClosedJaxpr
            return self.jaxpr(sub.jaxpr, sub.consts, ins, stmts)
        return self.jaxpr(sub, (), ins, stmts)

    def sincos(self, stmts, name, x: _Value, dtype, shape) -> _Value:
        """sin or cos as straight-line arithmetic (`_SINCOS`), per element."""
        out = np.empty(shape, object)
        xs = np.broadcast_to(x.atoms, shape)
        for idx in np.ndindex(*shape):
            out[idx] = self.polynomial_sincos(stmts, name, xs[idx], np.dtype(dtype))
        return _Value(out, dtype)

    def polynomial_sincos(self, stmts, name, x: str, dtype: np.dtype) -> str:
        if dtype not in _SINCOS:
            raise NotImplementedError(f"codegen: inline {name} of dtype {dtype} is not supported")
        c = _SINCOS[dtype]
        f = lambda v: literal(v, dtype)
        i = lambda v: literal(v, np.int32)
        e = lambda expr: self.emit(stmts, expr, self.inputs)
        # Cephes' reduction: j = the octant of |x| rounded up to even, z = |x| - j pi/4 in three
        # parts (Cody-Waite), then the sine or cosine polynomial on z by the octant, all selects.
        fn = lambda op, arg: self.unary[op].format(arg, t=dtype.name)
        ax = e(fn("abs", x))
        y = e(fn("floor", f"{ax} * {f(4 / np.pi)}"))
        j = e(f"np.int32({y} - {fn('floor', f'{y} * {f(0.125)}')} * {f(8.0)})")  # octant mod 8
        odd = e(f"({j} & {i(1)})")
        j = e(f"({j} + {odd})")
        y = e(f"({y} + np.{dtype.name}({odd}))")
        j = e(f"({j} & {i(7)})")
        z = e(f"((({ax} - {y} * {f(c['dp'][0])}) - {y} * {f(c['dp'][1])}) - {y} * {f(c['dp'][2])})")
        zz = e(f"({z} * {z})")
        ps = c["sin"][0]
        for k in c["sin"][1:]:
            ps = e(f"({f(ps) if isinstance(ps, float) else ps} * {zz} + {f(k)})")
        sin_poly = e(f"({z} + {z} * {zz} * {ps})")
        pc = c["cos"][0]
        for k in c["cos"][1:]:
            pc = e(f"({f(pc) if isinstance(pc, float) else pc} * {zz} + {f(k)})")
        cos_poly = e(f"(({f(1.0)} - {zz} * {f(0.5)}) + {zz} * {zz} * {pc})")
        if name == "sin":  # sin(-x) = -sin(x); octants 4-7 flip the sign
            use_cos = e(f"(({j} & {i(3)}) == {i(1)}) | (({j} & {i(3)}) == {i(2)})")
            neg = e(f"({j} > {i(3)}) ^ ({x} < {f(0.0)})")
        else:  # cos(-x) = cos(x); octants 2-5 are negative
            use_cos = e(f"(({j} & {i(3)}) == {i(0)}) | (({j} & {i(3)}) == {i(3)})")
            neg = e(f"(({j} + {i(2)}) & {i(7)}) > {i(3)}")
        v = e(self.sel(use_cos, cos_poly, sin_poly))
        return e(self.sel(neg, f"(-{v})", v))

    def dot_general(self, stmts, dims, ins, dtype, shape) -> _Value:
        """Batch, then lhs free, then rhs free dimensions (lax's order); each element a sum of
        products over the contracting dimensions, left to right."""
        (lc, rc), (lb, rb) = dims
        a, b = (np.asarray(v.atoms, object) for v in ins)
        lf = [d for d in range(a.ndim) if d not in lc and d not in lb]
        rf = [d for d in range(b.ndim) if d not in rc and d not in rb]
        size = lambda arr, ds: int(np.prod([arr.shape[d] for d in ds], dtype=int))
        nb, k = size(a, lb), size(a, lc)
        A = np.transpose(a, [*lb, *lf, *lc]).reshape(nb, size(a, lf), k)
        B = np.transpose(b, [*rb, *rf, *rc]).reshape(nb, size(b, rf), k)
        out = np.empty((nb, A.shape[1], B.shape[1]), object)
        for idx in np.ndindex(*out.shape):
            n, i, j = idx
            terms = [self.emit(stmts, f"({A[n, i, t]} * {B[n, j, t]})", self.inputs)
                     for t in range(k)]
            acc = terms[0] if terms else literal(0, dtype)
            for t in terms[1:]:
                acc = self.emit(stmts, f"({acc} + {t})", self.inputs)
            out[idx] = acc
        return _Value(out.reshape(shape), dtype)

    def integer_pow(self, stmts, x: _Value, y: int, dtype, shape) -> _Value:
        # lax's own lowering (binary powering), so the products round as XLA's do.
        if y == 0:
            return _const(1, dtype, shape)
        recip, y = y < 0, abs(y)
        acc = None
        while y > 0:
            if y & 1:
                acc = x if acc is None else self.elementwise(stmts, _BINARY["mul"], [acc, x],
                                                             dtype, shape)
            y >>= 1
            if y > 0:
                x = self.elementwise(stmts, _BINARY["mul"], [x, x], dtype, shape)
        if recip:
            acc = self.elementwise(stmts, "({0} / {1})", [_const(1, dtype, shape), acc], dtype,
                                   shape)
        return acc

    def select(self, stmts, which: _Value, cases: list[_Value], dtype, shape) -> _Value:
        if len(cases) == 2:  # which is a bool (or 0/1)
            return self.elementwise(stmts, self.sel("{0}", "{2}", "{1}"), [which, *cases], dtype,
                                    shape)
        fmt = "{%d}" % len(cases)
        for i in range(len(cases) - 2, -1, -1):
            fmt = self.sel(f"({{0}} == {i})", f"{{{i + 1}}}", fmt)
        return self.elementwise(stmts, fmt, [which, *cases], dtype, shape)

    def convert(self, stmts, x: _Value, new: np.dtype, shape) -> _Value:
        if new == x.dtype:
            return _Value(x.atoms, new)
        fmt = "({0} != 0)" if new == np.bool_ else f"np.{new.name}({{0}})"
        return self.elementwise(stmts, fmt, [x], new, shape)

    def rearrange(self, name, p, ins, dtype, shape) -> _Value:
        a = ins[0].atoms
        if name == "slice":
            strides = p["strides"] or (1,) * a.ndim
            out = a[tuple(slice(s, e, st) for s, e, st in
                          zip(p["start_indices"], p["limit_indices"], strides))]
        elif name == "stack":
            out = np.stack([i.atoms for i in ins], axis=p["axis"])
        elif name == "concatenate":
            out = np.concatenate([i.atoms for i in ins], axis=p["dimension"])
        elif name == "transpose":
            out = np.transpose(a, p["permutation"])
        elif name == "rev":
            out = np.flip(a, p["dimensions"])
        elif name == "broadcast_in_dim":
            dims = p["broadcast_dimensions"]
            expanded = a.reshape([a.shape[dims.index(d)] if d in dims else 1
                                  for d in range(len(shape))])
            out = np.broadcast_to(expanded, shape)
        else:  # squeeze, reshape, expand_dims: the same elements in row-major order
            out = a.reshape(shape)
        return _Value(np.array(out, object).reshape(shape), dtype)

    def reduce(self, stmts, name, axes, x: _Value, dtype) -> _Value:
        fmt = {"reduce_sum": "({0} + {1})", "reduce_prod": "({0} * {1})",
               "reduce_max": self.binary("max"), "reduce_min": self.binary("min"),
               "reduce_and": "({0} & {1})", "reduce_or": "({0} | {1})"}[name]
        a = np.moveaxis(x.atoms, axes, range(-len(axes), 0))
        keep = a.shape[:a.ndim - len(axes)]
        a = a.reshape(keep + (-1,))
        out = np.empty(keep, object)
        for idx in np.ndindex(*keep):
            row = a[idx]
            if len(row) == 0:
                init = {"reduce_sum": 0, "reduce_prod": 1, "reduce_and": True,
                        "reduce_or": False, "reduce_max": -np.inf, "reduce_min": np.inf}[name]
                out[idx] = literal(init, dtype)
                continue
            acc = row[0]
            for atom in row[1:]:
                acc = self.emit(stmts, fmt.format(acc, atom), self.inputs)
            out[idx] = acc
        return _Value(out, dtype)

    def cond(self, stmts, branches, index: _Value, operands, avals) -> list[_Value]:
        idx = index.atoms.reshape(())[()]
        if max(len(b.jaxpr.eqns) for b in branches) <= self.select_eqns:
            results = [self.jaxpr(b.jaxpr, b.consts, operands, stmts) for b in branches]
            idx_value = _Value(np.array(idx, object), index.dtype)
            return [self.select(stmts, idx_value, [r[i] for r in results], a.dtype,
                                tuple(a.shape)) for i, a in enumerate(avals)]
        outs = [_Value(np.empty(tuple(a.shape), object), a.dtype) for a in avals]
        for o in outs:
            for i in np.ndindex(*o.atoms.shape):
                o.atoms[i] = self.w.fresh()
        targets = [t for o in outs for t in o.atoms.ravel()]
        chain = []
        for k, b in enumerate(branches):
            body: list = []
            res = self.jaxpr(b.jaxpr, b.consts, operands, body)
            for o, r in zip(outs, res):
                for i in np.ndindex(*o.atoms.shape):
                    atom = r.atoms[i]
                    body.append(_Stmt([o.atoms[i]], atom,
                                      _names_in(atom, self.defined | self.inputs)))
            test = (None if k == len(branches) - 1 else
                    f"{idx} <= 0" if k == 0 else f"{idx} == {k}")  # lax.cond clamps the index
            chain.append((test, body))
        self.defined.update(targets)
        uses = {idx} & (self.defined | self.inputs)
        for _, body in chain:
            uses |= _free(body)
        stmts.append(_Stmt(targets, uses=uses, branches=chain))
        return outs


# Cephes' sinf/cosf (float32) and sin/cos (float64): pi/4 in three parts for the reduction, the
# sine and cosine polynomials in z^2 (highest power first), about 1 ulp for |x| below 8192
# (float32) or 1e9 (float64); NaN and inf give NaN.
_SINCOS = {
    np.dtype(np.float32): {
        "dp": (0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8),
        "sin": (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1),
        "cos": (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)},
    np.dtype(np.float64): {
        "dp": (7.85398125648498535156e-1, 3.77489470793079817668e-8,
               2.69515142907905952645e-15),
        "sin": (1.58962301576546568060e-10, -2.50507477628578072866e-8,
                2.75573136213857245213e-6, -1.98412698295895385996e-4,
                8.33333333332211858878e-3, -1.66666666666666307295e-1),
        "cos": (-1.13585365213876817300e-11, 2.08757008419747316778e-9,
                -2.75573141792967388112e-7, 2.48015872888517045348e-5,
                -1.38888888888730564116e-3, 4.16666666666665929218e-2)},
}


def _const(value, dtype, shape) -> _Value:
    arr = np.broadcast_to(np.asarray(value), tuple(shape))
    atoms = np.empty(tuple(shape), object)
    for i in np.ndindex(*atoms.shape):
        atoms[i] = literal(arr[i], dtype)
    return _Value(atoms, dtype)


def _free(stmts) -> set:
    """Names a block reads (a superset: reads of names the block itself defines included)."""
    out = set()
    for s in stmts:
        out |= s.uses
    return out


def _prune(stmts: list, live: set) -> list:
    """Dead-code elimination, last statement first; `live` is updated in place."""
    kept = []
    for s in reversed(stmts):
        needed = [t for t in s.targets if t in live]
        if not needed:
            continue
        if s.branches is None:
            kept.append(s)
            live.update(s.uses)
            continue
        inner_live = set(needed)
        chain = []
        for test, body in s.branches:
            branch_live = set(inner_live)
            chain.append((test, _prune(body, branch_live)))
            live.update(branch_live - set(needed))
        s = _Stmt(needed, uses=s.uses, branches=chain)
        kept.append(s)
        for test, _ in chain:
            if test is not None:
                live.add(test.split(" ")[0])
    return kept[::-1]


def _render(stmts, indent: str, out: list[str]) -> None:
    for s in stmts:
        if s.branches is None:
            out.append(f"{indent}{s.targets[0]} = {s.expr}")
            continue
        for k, (test, body) in enumerate(s.branches):
            head = "else:" if test is None else f"{'if' if k == 0 else 'elif'} {test}:"
            out.append(f"{indent}{head}")
            _render(body, indent + "    ", out)
            if not body:
                out.append(f"{indent}    pass")


def body(closed, inputs: list[list[str]], indent: str = "", prefix: str = "t",
         select_eqns: int = SELECT_EQNS, inline_trig: bool = False,
         helpers: bool = False, unary=None) -> tuple[list[str], list[str]]:
    """The statements of `closed` (a ClosedJaxpr) over scalar names.

    Args:
      closed: the jaxpr; its inputs and outputs of static shapes.
      inputs: per jaxpr input, the names of its scalars in row-major order (a () input: one).
      indent: prefix of every line.
      prefix: of the temporaries' names (`t1`, `t2`, ...); must not begin any input's name.
      select_eqns: a `cond` with branches of at most this many equations becomes selects.
      inline_trig: sin and cos as straight-line polynomials (`_SINCOS`) instead of calls, so a
        loop over worlds around the code has no call in it (LLVM can vectorise it).
      helpers: selects, max and min as calls of `HELPERS`' functions, which the code's module
        defines (Numba compiles a few branches instead of hundreds).
      unary: formats replacing `_UNARY`'s for some primitives ({0} the operand, {t} the dtype's
        name), for a target without numpy's ufuncs (`kernel_cuda.CUDA_UNARY`).

    Returns:
      (lines, outputs): the source lines, and per output scalar (the jaxpr's outputs flattened
      row-major, in order) its source atom: a temporary, an input's name or a literal.
    """
    tr = _Translator(prefix, select_eqns, inline_trig, helpers, unary)
    jaxpr = closed.jaxpr
    if len(inputs) != len(jaxpr.invars):
        raise ValueError(f"codegen: {len(inputs)} inputs given, the jaxpr takes "
                         f"{len(jaxpr.invars)}")
    args = []
    for v, names in zip(jaxpr.invars, inputs):
        shape = tuple(v.aval.shape)
        if len(names) != int(np.prod(shape, dtype=int)):
            raise ValueError(f"codegen: input of shape {shape} given {len(names)} names")
        args.append(_Value(np.array(list(names), object).reshape(shape), v.aval.dtype))
    tr.inputs = {n for names in inputs for n in names}
    stmts: list = []
    outs = tr.jaxpr(jaxpr, closed.consts, args, stmts)
    atoms = [str(a) for o in outs for a in o.atoms.ravel()]
    live = {a for a in atoms if a in tr.defined}
    lines: list[str] = []
    _render(_prune(stmts, live), indent, lines)
    return lines, atoms


def scalar_source(closed, name: str = "step", select_eqns: int = SELECT_EQNS,
                  helpers: bool = False) -> str:
    """Source of `def <name>(x0, x1, ...): ... return (y0, y1, ...)`: the arguments are the
    jaxpr's inputs flattened to scalars (row-major, in order), the result its outputs flattened
    the same way, as a tuple. Needs `numpy as np` (and, with `helpers`, `HELPERS`' functions)
    in the namespace it is executed in."""
    sizes = [int(np.prod(v.aval.shape, dtype=int)) for v in closed.jaxpr.invars]
    names, inputs = [], []
    for s in sizes:
        inputs.append([f"x{len(names) + i}" for i in range(s)])
        names += inputs[-1]
    lines, outs = body(closed, inputs, "    ", select_eqns=select_eqns, helpers=helpers)
    ret = ", ".join(outs) + ("," if len(outs) == 1 else "")
    return "\n".join([f"def {name}({', '.join(names)}):", *lines, f"    return ({ret})", ""])


def compile_python(closed, name: str = "step", helpers: bool = False):
    """`scalar_source` executed: a plain Python function over numpy scalars (tests, debugging)."""
    namespace = {"np": np}
    src = (HELPERS + "\n\n" if helpers else "") + scalar_source(closed, name, helpers=helpers)
    exec(compile(src, f"<codegen {name}>", "exec"), namespace)
    return namespace[name]
