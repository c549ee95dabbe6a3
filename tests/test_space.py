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
