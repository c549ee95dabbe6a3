"""Parameter names, units, ranges, presets and parameter files (biped_opt.params)."""
import json
import math

import pytest

from biped_opt import params
from biped_opt.params import ParamError


def test_presets_are_the_papers_appendix_values():
    walk, run = params.preset("walk"), params.preset("run")
    assert set(walk) == set(run) == set(params.DESIGN_NAMES)
    # Appendix: S_walk and S_run differ in K and in N11 only; C_walk = (20, 0, 2.2), C_run = (20, -5, 3.2).
    assert (walk["S.K11"], walk["S.K12"], walk["S.K21"], walk["S.K22"]) == (2000, 100, 7000, 4000)
    assert (run["S.K11"], run["S.K12"], run["S.K21"], run["S.K22"]) == (12000, 8000, 20000, 18000)
    assert [walk[f"S.N{s}"] - run[f"S.N{s}"] for s in ("12", "21", "22")] == [0, 0, 0]
    assert walk["S.N11"] == pytest.approx(0.131) and run["S.N11"] == pytest.approx(0.122)
    assert (walk["C.A"], walk["C.B"], walk["C.w"]) == (20, 0, 2.2)
    assert (run["C.A"], run["C.B"], run["C.w"]) == (20, -5, 3.2)


def test_preset_is_a_copy():
    params.preset("walk")["C.B"] = 99.0
    assert params.preset("walk")["C.B"] == 0.0


def test_unknown_preset_lists_the_allowed_names():
    with pytest.raises(ParamError, match="unknown preset 'jog'; allowed: walk, run"):
        params.preset("jog")


def test_presets_lie_inside_the_search_bounds():
    for name in ("walk", "run"):
        for k, v in params.preset(name).items():
            lo, hi = params.SEARCH_BOUNDS[k]
            assert lo <= v <= hi, (name, k, v)


@pytest.mark.parametrize("name,value,match", [
    ("S.K11", -1, r"outside its physical range \[0, 1e\+06\]"),
    ("S.N11", 0.0, r"outside its physical range \(0, 1\]"),
    ("C.w", float("nan"), "not a finite number"),
    ("C.B", "abc", "not a number"),
    ("S.K99", 1.0, "unknown parameter 'S.K99'; allowed: S.K11"),
    ("mu_stick", 2.0, r"\(0, 2\)"),
])
def test_check_value_names_the_value_and_the_range(name, value, match):
    with pytest.raises(ParamError, match=match):
        params.check_value(name, value)


def test_every_name_has_a_unit_and_bounds():
    for n in params.DESIGN_NAMES:
        assert params.SPECS[n].unit and n in params.SEARCH_BOUNDS
    assert params.FRICTION_NAMES == ("mu_stick", "mu_slide")


def test_parse_set():
    assert params.parse_set(["C.B=-5", " S.K11 = 2500 "]) == {"C.B": -5.0, "S.K11": 2500.0}
    with pytest.raises(ParamError, match="is not NAME=VALUE"):
        params.parse_set(["C.B"])


def test_resolve_applies_overrides_to_the_preset():
    p = params.resolve("run", None, ["C.B=-2.5"])
    assert p["C.B"] == -2.5 and p["S.K11"] == 12000.0


def test_params_file_forms(tmp_path):
    f = tmp_path / "best.json"
    f.write_text(json.dumps({"params": dict(params.preset("walk"), **{"C.B": 3.0})}))
    assert params.load_params_file(f)["C.B"] == 3.0
    f.write_text(json.dumps({"preset": "run", "C.w": 3.5}))
    p = params.load_params_file(f)
    assert p["C.w"] == 3.5 and p["S.K22"] == 18000.0
    f.write_text(json.dumps({"C.w": 3.5}))
    with pytest.raises(ParamError, match="lacks S.K11"):
        params.load_params_file(f)
    f.write_text("{not json")
    with pytest.raises(ParamError, match="is not valid JSON"):
        params.load_params_file(f)
    with pytest.raises(ParamError, match="does not exist"):
        params.load_params_file(tmp_path / "missing.json")


def test_friction_range_is_the_papers():
    assert params.FRICTION_RANGE == {"mu_stick": (0.65, 0.85), "mu_slide": (0.45, 0.65)}
    assert all(math.isfinite(v) for r in params.FRICTION_RANGE.values() for v in r)


def test_check_engine_is_the_one_check_of_an_engine_name():
    from biped_opt.vocabulary import ENGINES

    assert [params.check_engine(e) for e in ENGINES] == list(ENGINES)
    assert params.check_engine(None) is None  # a command's default: the simulator's
    with pytest.raises(ParamError, match="engine None is unknown; allowed: planar, mjx, "
                                         "planar-kernel"):
        params.check_engine(None, "engine", none_ok=False)
    with pytest.raises(ParamError, match="--engine 'warp' is unknown"):
        params.check_engine("warp")


def test_spring_descriptions_name_the_vocabularys_muscles():
    from biped_opt.vocabulary import MUSCLE_NAMES, SPRINGS

    assert [params.SPECS[f"S.K{s}"].description for s in SPRINGS] == [
        "spring constant of S11 (biceps femoris)", "spring constant of S12 (tibialis anterior)",
        "spring constant of S21 (rectus femoris)", "spring constant of S22 (gastrocnemius)"]
    assert MUSCLE_NAMES["22"] == "gastrocnemius"
