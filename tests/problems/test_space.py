"""The design space: which names are searched, their bounds, the pinned remainder."""
import numpy as np
import pytest

from biped_opt import params
from biped_opt.params import ParamError
from biped_opt.problems.space import make_space


def test_full_space_is_every_design_name_in_the_search_bounds():
    sp = make_space(params.preset("run"), None)
    assert sp.names == tuple(params.DESIGN_NAMES) and sp.fixed == {}
    for n, lo, hi in zip(sp.names, sp.lo, sp.hi):
        assert (lo, hi) == tuple(params.SEARCH_BOUNDS[n])


def test_fix_accepts_groups_names_and_comma_lists():
    start = params.preset("walk")
    sp = make_space(start, ["C", "S.K11,S.N11"])
    assert not any(n.startswith("C.") for n in sp.names) and "S.K11" not in sp.names
    assert set(sp.fixed) == {"C.A", "C.B", "C.w", "S.K11", "S.N11"}
    assert sp.fixed["C.w"] == start["C.w"]
    d = sp.design(np.arange(len(sp.names), dtype=float))
    assert d["C.w"] == start["C.w"] and d[sp.names[1]] == 1.0 and len(d) == len(params.DESIGN_NAMES)


@pytest.mark.parametrize("fix, word", [(["S.K99"], "S.K99"), (["S", "C"], "every parameter")])
def test_bad_fix_fails_loudly(fix, word):
    with pytest.raises(ParamError, match=word):
        make_space(params.preset("walk"), fix)


def test_log_scale_maps_the_box_and_round_trips():
    sp = make_space(params.preset("walk"), None)  # the default scale: log
    lo, hi = sp.search_lo, sp.search_hi
    for i, n in enumerate(sp.names):
        a, b = params.SEARCH_BOUNDS[n]
        if n.startswith("S.K"):
            assert sp.transforms[i] == "log"
            np.testing.assert_allclose((lo[i], hi[i]), (np.log(a), np.log(b)))
        elif n.startswith("S.D"):  # dampers may be 0: log(1 + D)
            assert sp.transforms[i] == "log1p" and a == 0.0
            np.testing.assert_allclose((lo[i], hi[i]), (0.0, np.log1p(b)))
        else:
            assert sp.transforms[i] == "linear" and (lo[i], hi[i]) == (a, b)
    # Round trip, numpy and jax, corners and interior of the box.
    rng = np.random.default_rng(0)
    x = np.concatenate([sp.lo[None], sp.hi[None], rng.uniform(sp.lo, sp.hi, (16, len(lo)))])
    np.testing.assert_allclose(sp.to_physical(sp.to_search(x)), x, rtol=1e-12, atol=1e-12)
    import jax.numpy as jnp

    u = jnp.asarray(sp.to_search(x), jnp.float32)
    np.testing.assert_allclose(np.asarray(sp.to_physical(u)), x, rtol=2e-6, atol=1e-5)
    # A uniform draw in the search box puts as many springs below 2,000 N/m as between 2,000
    # and 40,000 only on a log scale: the search step is a fraction of a decade.
    i = sp.names.index("S.K11")
    mid = sp.to_physical(0.5 * (lo + hi))[i]
    assert abs(mid - np.sqrt(100.0 * 40000.0)) < 1e-6
    # The start is the preset in search coordinates, and design_of undoes it.
    d = sp.design_of(sp.start(params.preset("walk")))
    for n, v in params.preset("walk").items():
        assert abs(d[n] - v) <= 1e-9 * max(1.0, abs(v)), n


def test_linear_scale_is_physical_and_bad_scale_fails_loudly():
    sp = make_space(params.preset("walk"), None, "linear")
    assert set(sp.transforms) == {"linear"}
    np.testing.assert_array_equal(sp.search_lo, sp.lo)
    x = np.linspace(sp.lo, sp.hi, 3)
    np.testing.assert_array_equal(sp.to_search(x), x)
    with pytest.raises(ParamError, match="cubic"):
        make_space(params.preset("walk"), None, "cubic")
