"""The search box: `Bounds`, and the transformation between unbounded coordinates and the box.

Owns pycma's periodic linear-quadratic transformation (`to_box`, `from_box`), which CMA-ES
uses to search an unbounded space whose every point is a candidate in the box, and the
rounding of the bounds into a working dtype (`box_arrays`) that every optimiser state stores.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

#: Width of the quadratic margin at each edge, as a fraction of the box width. With the box
#: normalised to [0, 1] this is exactly pycma's `BoxConstraintsLinQuadTransformation` for the
#: bounds [0, 1] (its default margin max(1, |bound|) / 20 = 0.05 on both sides).
MARGIN = 0.05


def linquad(y: jax.Array) -> jax.Array:
    """Unbounded normalised y -> u in [0, 1] (pycma's periodic linear-quadratic transform).

    Identity on [a, 1 - a] (a = MARGIN), quadratic on [-a, a] -> [0, a] and on
    [1 - a, 1 + a] -> [1 - a, 1] (so the map is C^1 with zero slope at the edges), mirrored
    beyond and periodic with period 2 (1 + 2a). Follows pycma's steps one for one.
    """
    a = MARGIN
    period = 2.0 * (1.0 + 2.0 * a)
    start = -2.0 * a - 0.5
    # Shift into [start, start + period); a no-op (floor = 0) for y already there.
    y = y - period * jnp.floor((y - start) / period)
    y = jnp.where(y > 1.0 + a, y - 2.0 * (y - 1.0 - a), y)  # mirror about 1 + a
    y = jnp.where(y < -a, y + 2.0 * (-a - y), y)  # mirror about -a
    y = jnp.where(y < a, (y + a) ** 2 / (4.0 * a), y)
    y = jnp.where(y > 1.0 - a, 1.0 - (y - (1.0 + a)) ** 2 / (4.0 * a), y)
    return y


def linquad_inverse(u: jax.Array) -> jax.Array:
    """u in [0, 1] -> y in the principal branch [-a, 1 + a] (inverse of `linquad`)."""
    a = MARGIN
    u = jnp.clip(u, 0.0, 1.0)
    y = jnp.where(u < a, -a + 2.0 * jnp.sqrt(a * u), u)
    y = jnp.where(u > 1.0 - a, 1.0 + a - 2.0 * jnp.sqrt(a * (1.0 - u)), y)
    return y


def safe_width(lo: jax.Array, hi: jax.Array) -> jax.Array:
    """hi - lo, with 1 where the width is 0."""
    # A zero-width coordinate is a fixed parameter: normalising by 1 keeps it at lo.
    w = hi - lo
    return jnp.where(w > 0, w, jnp.ones_like(w))


@jax.jit
def to_box(y: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Map unbounded normalised coordinates y to the box [lo, hi].

    x = lo + (hi - lo) * T(y), with T pycma's periodic linear-quadratic transform on [0, 1]
    (affine inside the box apart from 5 % margins, C^1, mirrored and periodic outside).

    Why this transform rather than a sigmoid or tanh: it is affine over 90 % of the box, so
    CMA-ES sees the objective undistorted there (a sigmoid squashes everything and slows the
    search near the edges), and it is C^1 with zero slope at the edges, so an optimum on the
    boundary becomes a smooth interior optimum in y that CMA-ES converges to like any other.
    The result is clipped to [lo, hi] to absorb rounding. In float32 a coordinate is
    resolved to about 6e-8 of its box width (the ulp of y near 0.5); enable x64 and pass
    dtype=jnp.float64 to the searches when an optimum must be located more finely.

    Args:
        y: (..., dim) unbounded normalised coordinates (y = 0 is lo, y = 1 is hi).
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.

    Returns:
        (..., dim) points in the box, same dtype as y.
    """
    y = jnp.asarray(y)
    lo = jnp.asarray(lo, dtype=y.dtype)
    hi = jnp.asarray(hi, dtype=y.dtype)
    x = lo + (hi - lo) * linquad(y)
    return jnp.clip(x, lo, hi)


@jax.jit
def from_box(x: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Inverse of `to_box` on the box: x in [lo, hi] -> y in [-0.05, 1.05] (principal branch).

    Points outside the box are clipped onto it first. `to_box(from_box(x)) == x` up to
    rounding for every x in the box.

    Args:
        x: (..., dim) points in the box.
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.

    Returns:
        (..., dim) normalised coordinates y.
    """
    x = jnp.asarray(x)
    lo = jnp.asarray(lo, dtype=x.dtype)
    hi = jnp.asarray(hi, dtype=x.dtype)
    return linquad_inverse((x - lo) / safe_width(lo, hi))


@dataclasses.dataclass(frozen=True, eq=False)
class Bounds:
    """An axis-aligned box lo <= x <= hi (read-only float64 numpy arrays of shape (dim,)).

    A coordinate with lo == hi is a fixed parameter. Equality and hashing compare values.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        lo = np.array(self.lo, dtype=np.float64, copy=True).reshape(-1)
        hi = np.array(self.hi, dtype=np.float64, copy=True).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"lo and hi differ in shape: {lo.shape} vs {hi.shape}")
        if lo.size == 0:
            raise ValueError("Bounds need at least one coordinate")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("Bounds must be finite (the box transformation needs a width)")
        if np.any(lo > hi):
            raise ValueError(f"lo > hi at indices {np.nonzero(lo > hi)[0].tolist()}")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def dim(self) -> int:
        """Number of coordinates."""
        return int(self.lo.size)

    @property
    def width(self) -> np.ndarray:
        """(dim,) hi - lo."""
        return self.hi - self.lo

    def to_box(self, y: jax.Array) -> jax.Array:
        """(..., dim) unbounded normalised y -> points in the box (see module `to_box`)."""
        return to_box(y, self.lo, self.hi)

    def from_box(self, x: jax.Array) -> jax.Array:
        """(..., dim) points in the box -> normalised y (see module `from_box`)."""
        return from_box(x, self.lo, self.hi)

    def contains(self, x: np.ndarray) -> bool:
        """Whether every point of (..., dim) x lies in the box."""
        x = np.asarray(x)
        return bool(np.all((x >= self.lo) & (x <= self.hi)))

    def __eq__(self, other):
        if not isinstance(other, Bounds):
            return NotImplemented
        return np.array_equal(self.lo, other.lo) and np.array_equal(self.hi, other.hi)

    def __hash__(self):
        return hash((self.lo.tobytes(), self.hi.tobytes()))


def box_arrays(bounds: Bounds, dtype) -> tuple[jax.Array, jax.Array]:
    """The bounds in the working dtype, rounded inwards so that [lo, hi] stays in the box.

    (float32(5.0001) > 5.0001, say: plain rounding would let samples leave the box.) A fixed
    coordinate (lo == hi) that the dtype cannot represent gets the nearest value.
    """
    np_dtype = np.dtype(jnp.dtype(dtype).name)
    lo = bounds.lo.astype(np_dtype)
    hi = bounds.hi.astype(np_dtype)
    lo = np.where(lo < bounds.lo, np.nextafter(lo, np_dtype.type(np.inf)), lo)
    hi = np.where(hi > bounds.hi, np.nextafter(hi, np_dtype.type(-np.inf)), hi)
    crossed = lo > hi  # fixed, or narrower than one ulp
    nearest = bounds.lo.astype(np_dtype)
    lo = np.where(crossed, nearest, lo).astype(np_dtype)
    hi = np.where(crossed, nearest, hi).astype(np_dtype)
    return jnp.asarray(lo), jnp.asarray(hi)


def check_bounds_match(state, bounds: Bounds):
    """Raise ValueError unless `state` (any optimiser state: it has lo, hi) has these bounds."""
    lo, hi = box_arrays(bounds, state.lo.dtype)
    if lo.shape != state.lo.shape or not (
        np.array_equal(np.asarray(lo), np.asarray(state.lo))
        and np.array_equal(np.asarray(hi), np.asarray(state.hi))
    ):
        raise ValueError("the given state was created with different bounds")
