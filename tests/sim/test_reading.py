"""A reading of the paper as every command takes it (`sim.reading`): the design under a reading
is the identification's, through simulate, the api, stability, study, search and pareto; bad
readings and unknowns are one line and exit 2; no reading is the identified robot (I1), R6
the model as it was."""
import json

import jax
import numpy as np
import pytest

from biped_opt import api, io, params, simulate, stability
from biped_opt.experiments import calibrate as cal
from biped_opt.experiments import calibrate_scoring as cal_scoring
from biped_opt.experiments import pareto as pareto_runner
from biped_opt.experiments import search as search_runner
from biped_opt.experiments import study as study_runner
from biped_opt.problems import batches
from biped_opt.sim import model, reading, simulator as sim

R = "servo/force/front_back/s22/own"
DURATION = 0.5  # s: the rollouts here only have to be the same, not to walk


def _unknowns() -> dict[str, float]:
    u = {k: float(v) for k, v in cal_scoring.to_unknowns(cal_scoring.start_point()).items()}
    return {**u, "ground_k": 1.0e5, "knee_lo": 2.0}


def _best_file(tmp_path, preset: str = "walk"):
    """The parameter file calibrate writes for a search's best (`calibrate.best_params`)."""
    rec = {"reading": R, **_unknowns(), "mode": "walk", "seed": 0, "budget": "full",
           "score": 1.5}
    f = tmp_path / f"best.{preset}.json"
    io.write_json(f, cal.best_params(rec, preset))
    return f


def test_simulate_and_the_api_run_the_identifications_world_bit_for_bit(tmp_path):
    fr = batches.sample_friction(jax.random.PRNGKey(0), 2)
    want = cal_scoring.designs(reading.parse_reading(R),
                               {k: np.array([v]) for k, v in _unknowns().items()}, fr,
                               presets=("walk",))
    a = simulate.parser().parse_args(["--params", str(_best_file(tmp_path)), "--duration",
                                      str(DURATION), "--frictions", "2"])
    cfg, design, name = simulate.resolve(a)
    got = batches.broadcast(design, fr)
    assert name == R
    assert list(got) == list(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    # The identification's check simulates under this config (`calibrate_checks.check`).
    assert cfg == sim.SimConfig.for_duration(DURATION, engine="planar",
                                             geometry=reading.geometry(reading.parse_reading(R)))
    assert cfg.geometry.string_offset == (0.0, 0.0, 0.0, 0.0)
    # front_back: the model's S11 slot takes the paper's column 21, and only S22 has a string.
    assert design["S.K11"] == params.preset("walk")["S.K21"] == 7000.0
    assert [design[f"U.string_on{s}"] for s in model.SPRINGS] == [0.0, 0.0, 0.0, 1.0]
    table = api.simulate_design({**params.preset("walk"),
                                 **{f"U.{k}": v for k, v in _unknowns().items()}},
                                frictions=2, reading=R,
                                config=sim.SimConfig.for_duration(DURATION))
    ref = sim.evaluate_np(cfg, want)
    for k in ("speed", "z_mean", "grf_peak", "duty"):
        np.testing.assert_array_equal(table[k].to_numpy(), ref[k], err_msg=k)
    assert list(table["gait"]) == list(ref["gait"])


def test_no_reading_is_the_identified_robot_and_r6_is_the_model_as_it_was():
    # The default, I1: the identification's search, its axes and unknowns as
    # results/readings/I1.{walk,run}.json carry them (the files `make adoption-i1` checks).
    i1 = params.NAMED_READINGS[params.DEFAULT_READING]
    assert params.DEFAULT_READING == "I1"
    for name in ("I1", "I2"):  # each named reading's values are those of its files
        named = params.NAMED_READINGS[name]
        for preset in ("walk", "run"):
            chosen = json.loads(open(f"results/readings/{name}.{preset}.json").read())
            assert chosen["reading"] == named.axes and named.source.startswith(
                f"results/readings/{name}.")
            assert {k[2:]: v for k, v in chosen.items() if k.startswith("U.")} == dict(
                named.unknowns)
    for preset in ("walk", "run"):  # I2 is the committed identification's chosen search
        chosen = json.loads(open(f"results/calibration/best/chosen.{preset}.json").read())
        assert {k[2:]: v for k, v in chosen.items() if k.startswith("U.")} == dict(
            params.NAMED_READINGS["I2"].unknowns)
    a = simulate.parser().parse_args(["--preset", "run", "--duration", "1"])
    cfg, design, name = simulate.resolve(a)
    assert name == "I1"
    assert design == reading.apply(params.preset("run"), i1.axes, i1.unknowns)
    assert cfg == sim.SimConfig.for_duration(1.0, geometry=reading.geometry(i1.axes))
    # A design's own unknowns override the named reading's.
    assert reading.apply({**params.preset("run"), "U.ground_k": 2e5}, "I1")["U.ground_k"] == 2e5
    c = stability.config(stability.parser().parse_args(["--preset", "run"]))
    world, name = c.world(), c.reading
    assert name == "I1" and world == reading.apply(
        {**params.preset("run"), "mu_stick": 0.75, "mu_slide": 0.55}, "I1")
    # R6 by name: the model before the identification, the design and geometry as they are.
    a = simulate.parser().parse_args(["--preset", "run", "--duration", "1", "--reading", "R6"])
    cfg, design, name = simulate.resolve(a)
    assert name == params.MODEL_READING == "R6"
    assert design == params.preset("run")
    assert cfg == sim.SimConfig.for_duration(1.0) and cfg.geometry == model.Geometry()
    c = stability.config(stability.parser().parse_args(["--preset", "run", "--reading", "R6"]))
    world, p, name = c.world(), c.params(), c.reading
    assert world == p == {**params.preset("run"), "mu_stick": 0.75, "mu_slide": 0.55}
    assert stability.sim_config(stability.parser().parse_args([]), name) == sim.SimConfig()


def test_stability_takes_a_reading_and_unknowns(tmp_path):
    a = stability.parser().parse_args(["--preset", "run", "--reading", R, "--set",
                                       "U.ground_k=2e5", "--set", "U.ankle_lo=-50"])
    c = stability.config(a)
    world, p, name = c.world(), c.params(), c.reading
    assert c.sim == stability.sim_config(a, name)
    assert name == R and p["U.ground_k"] == 2e5 and p["S.K11"] == 12000.0
    assert world == reading.apply(p, R)
    assert world["S.K11"] == 20000.0 and world["U.ankle_lo"] == -50.0
    assert world["U.string_N22"] == params.preset("run")["S.N22"]  # "own": the preset's own N
    assert stability.sim_config(a, name).geometry == reading.geometry(R)
    # The reading and unknowns of a parameter file, and of a stability record read back.
    f = _best_file(tmp_path, "run")
    c = stability.config(stability.parser().parse_args(["--params", str(f)]))
    world, p, name = c.world(), c.params(), c.reading
    assert name == R and p["U.ground_k"] == 1e5 and world["U.knee_lo"] == 2.0
    rec = tmp_path / "record.json"
    rec.write_text(json.dumps({"label": "x", "reading": R, "params": p}))
    assert params.read_params_file(rec) == ({k: v for k, v in p.items()}, R)


def test_apply_on_a_batch_is_apply_on_each_design():
    d = [dict(params.preset(n), **{"U.ground_k": k}) for n, k in (("walk", 1e5), ("run", 3e5))]
    batch = {k: np.array([x[k] for x in d]) for k in d[0]}
    for r in ("prescribed/velocity/front_back/all/run", R, "I1"):
        one = [reading.apply(x, r) for x in d]
        many = reading.apply(batch, r)
        traced = jax.jit(lambda b: reading.apply(b, r))({k: v for k, v in batch.items()})
        assert list(many) == list(one[0])
        for k in many:
            np.testing.assert_array_equal(many[k], [x[k] for x in one], err_msg=k)
            np.testing.assert_allclose(np.asarray(traced[k]), many[k], rtol=1e-6, err_msg=k)
    assert reading.apply(d[0], params.MODEL_READING) == d[0]
    assert reading.geometry(params.MODEL_READING) == model.Geometry()


def test_unknown_specs_are_the_simulators_and_hold_the_identifications_box():
    names = {f"U.{k}" for k in sim.UNKNOWNS}
    names |= {f"U.{k}{s}" for k in sim.STRING_KEYS for s in model.SPRINGS} | {
        f"U.{sim.SPRING_LAW}"}
    assert set(params.UNKNOWN_NAMES) <= names
    for k, u in params.UNKNOWN_SPACE.items():
        for v in (u.lo, u.hi, sim.unknown_default(model.Geometry(), k)):
            assert params.check_value(f"U.{k}", v) == v
    assert set(params.UNKNOWN_SPACE) == set(reading.SPACE) and len(params.reading_names()) == 48


@pytest.mark.parametrize("run, argv, word", [
    (simulate.run, ["--reading", "servo/glue/muscle/all/run"], "'servo/glue/muscle/all/run'"),
    (simulate.run, ["--set", "U.ground_k=-5"], "U.ground_k=-5"),
    (simulate.run, ["--set", "U.string_on11=0.5"], "U.string_on11=0.5"),
    (stability.run, ["--reading", "R7", "--out", "none"], "'R7'"),
    (stability.run, ["--set", "U.knee_lo=500", "--out", "none"], "[-90, 180]"),
    (stability.run, ["--set", "U.nope=1", "--out", "none"], "'U.nope'"),
])
def test_bad_reading_or_unknown_is_one_line_exit_2(run, argv, word, capsys):
    with pytest.raises(SystemExit) as e:
        run(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and word in err[0], err


def test_a_params_file_with_a_bad_reading_is_refused(tmp_path, capsys):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"preset": "walk", "reading": "servo/force"}))
    with pytest.raises(SystemExit) as e:
        simulate.run(["--params", str(f), "--figures", "none"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "reading 'servo/force'" in err[0], err
    assert "servo|prescribed" in err[0]


def test_study_search_and_pareto_take_the_reading(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(f'name = "r"\npreset = "run"\nreading = "{R}"\nduration = 1.0\n'
                    '[sweep]\n"U.ground_k" = [1e5, 2e5]\n[set]\n"U.knee_lo" = 2.0\n')
    st = study_runner.load_study(toml)
    assert st.reading == R and st.base["U.knee_lo"] == 2.0
    assert study_runner.sim_config(st).geometry == reading.geometry(R)
    assert st.to_dict()["reading"] == R
    plain = study_runner.load_study("studies/run_speed.toml")
    assert plain.to_dict()["reading"] == "I1"  # recorded, whatever the study file names
    assert study_runner.sim_config(plain).geometry == reading.geometry("I1")
    toml.write_text('name = "r"\nreading = "R9"\n[sweep]\n"C.B" = [0]\n')
    with pytest.raises(params.ParamError, match="study field 'reading' 'R9'"):
        study_runner.load_study(toml)

    f = _best_file(tmp_path, "run")
    cfg = search_runner.SearchConfig(from_=str(f), gait="run", frictions=2, duration=DURATION)
    prob = search_runner.problem(cfg)
    assert cfg.reading == R and prob.space.reading == R
    assert prob.space.fixed["U.ground_k"] == 1e5 and "U.ground_k" not in prob.space.names
    assert prob.scfg.geometry == reading.geometry(R)
    assert cfg.identity()["reading"] == R
    plain = search_runner.SearchConfig(from_="run")
    assert plain.identity()["reading"] == "I1"
    with pytest.raises(params.ParamError, match="--reading 'x/y'"):
        search_runner.SearchConfig(reading="x/y")

    start = tuple(params.load_params_file(f).items())
    pc = pareto_runner.ParetoConfig(points=4, frictions=2, duration=DURATION, start=start,
                                    reading=R, fix=("S",))
    d = {k: np.array([v, v]) for k, v in params.preset("walk").items()}
    got = pc.model_designs(d)
    assert got["U.ground_k"].tolist() == [1e5, 1e5]
    np.testing.assert_array_equal(got["S.K11"], [7000.0, 7000.0])  # front_back: column 21
    assert pc.sim_config().geometry == reading.geometry(R)
    assert pc.identity(4)["reading"] == R
    assert pareto_runner.ParetoConfig(points=4).identity(4)["reading"] == "I1"
