import struct
from pathlib import Path

import pytest

from postcrash import control, vehicle
from postcrash.errors import InputError
from postcrash.paper import CASES, MODELS, paper_scenario
from postcrash.scenario import fitting_substep, load_scenario, parse_set, read_toml, validate

from .conftest import SCENARIOS


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_paper_scenario_files_are_the_paper_runs():
    for case in CASES:
        for model in MODELS:
            from_file = load_scenario(SCENARIOS / f"paper_case{case}_{model}.toml")
            assert from_file == paper_scenario(case, model, controlled=True)
            assert from_file.control.law() == control.PRESETS[f"paper-case{case}-{model}"]


def test_defaults_and_name_from_the_file(tmp_path):
    s = load_scenario(write(tmp_path, ""))
    assert s.name == "s"
    assert (s.duration, s.substep, s.log_interval) == (20.0, 0.001, 0.01)
    assert s.vehicle.params() == vehicle.PRESETS["paper"]


@pytest.mark.parametrize(("text", "key", "value"), [
    ("collision.vy0=12.5", ["collision", "vy0"], 12.5),
    ("collision.enabled=false", ["collision", "enabled"], False),
    ('model.name="reference_3dof"', ["model", "name"], "reference_3dof"),
    ("model.name=reference_3dof", ["model", "name"], "reference_3dof"),
    ("duration=10", ["duration"], 10),
    ("vehicle.preset=commonroad_bmw_320i", ["vehicle", "preset"], "commonroad_bmw_320i"),
])
def test_set_values_are_read_as_toml(text, key, value):
    assert parse_set(text) == (key, value)


def test_set_overrides_file_and_preset(tmp_path):
    path = write(tmp_path, '[vehicle]\npreset = "paper"\nm = 1500.0\n[control]\n'
                           'preset = "paper-case2-generalized"\n')
    s = load_scenario(path, ["vehicle.m=1600", "control.k1=-1.5", "collision.vy0=3"])
    assert s.vehicle.params().m == 1600.0
    assert s.vehicle.params().iz == vehicle.PRESETS["paper"].iz
    law = s.control.law()
    assert law.k1 == -1.5 and law.k_dir == control.PRESETS["paper-case2-generalized"].k_dir
    assert s.collision.vy0 == 3.0


def test_control_fields_without_a_preset(tmp_path):
    fields = ("k_dir = -0.2\na1_deg = 0.175\nk1 = -1.9\ntau0 = 1.0\ntau1 = 3.0\ntau2 = 10.0\n"
              "tau3 = 11.0\na_c = 900.0\ntau_c1 = 5.443\ntau_c2 = 10.0\nf_i = 400.0\n")
    s = load_scenario(write(tmp_path, "[control]\n" + fields))
    law = s.control.law()
    assert (law.k1, law.f_i, law.tau_c1) == (-1.9, 400.0, 5.443)


@pytest.mark.parametrize(("text", "needles"), [
    ("[vehicle]\nm = -5.0\n", ["vehicle.m", "-5.0", "> 0"]),
    ("[vehicle]\nmass = 5.0\n", ["vehicle.mass", "unknown key", "iz"]),
    ('[model]\nname = "bicycle"\n', ["model.name", "'bicycle'", "generalized"]),
    ("[collision]\nvx0 = 0.0\n", ["collision.vx0", "> 0"]),
    ("[collision]\nvy0 = nan\n", ["collision.vy0", "finite"]),
    ('[collision]\nvy0 = "fast"\n', ["collision.vy0", "a number"]),
    ("substep = 0.02\n", ["substep", "log_interval"]),
    ("log_interval = 0.0105\n", ["log_interval", "whole number"]),
    ("duration = 0.0\n", ["duration", "> 0"]),
    ('[vehicle]\npreset = "tank"\n', ["vehicle.preset", "'tank'", "commonroad_bmw_320i"]),
    ('[control]\npreset = "paper-case1-generalized"\ntau1 = 0.5\n',
     ["control.tau0", "tau0 < tau1"]),
    ('[control]\npreset = "paper-case1-generalized"\ntau2 = 12.0\n', ["tau1 <= tau2 < tau3"]),
    ('[control]\npreset = "paper-case1-generalized"\ntau_c2 = 5.0\n', ["tau_c1 < tau_c2"]),
    ("[control]\nk_dir = 1.0\n", ["control.a1_deg", "preset"]),
    ("backend = \"carla\"\n", ["backend", "'carla'"]),
    ("[vehicle]\niz = 0\n", ["vehicle.iz", "> 0"]),
    ("[vehicle]\nlf = -1.0\n", ["vehicle.lf"]),
    ("[vehicle]\nc_ar = 0.0\n", ["vehicle.c_ar"]),
])
def test_bad_values_name_the_file_key_and_expectation(tmp_path, text, needles):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_scenario(path)
    message = str(e.value)
    assert message.startswith(str(path))
    for needle in needles:
        assert needle in message, message


def test_bad_set_names_the_override(tmp_path):
    path = write(tmp_path, "")
    with pytest.raises(InputError, match=r"with --set.*collision\.vyy0.*unknown key"):
        load_scenario(path, ["collision.vyy0=1"])
    with pytest.raises(InputError, match="section.key=value"):
        load_scenario(path, ["collision.vy0"])
    with pytest.raises(InputError, match="duration = {'x': 1}: expected a number"):
        load_scenario(path, ["duration.x=1"])
    with pytest.raises(InputError, match="duration is a value, not a section"):
        load_scenario(write(tmp_path, "duration = 5.0\n"), ["duration.x=1"])


def test_toml_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"s\.toml: not valid TOML.*line 2"):
        load_scenario(write(tmp_path, "[vehicle]\nm = = 3\n"))
    with pytest.raises(InputError, match="nope.toml: no such file"):
        load_scenario(tmp_path / "nope.toml")


def test_validate_is_strict_about_booleans_for_numbers():
    with pytest.raises(InputError, match="collision.vy0"):
        validate({"collision": {"vy0": True}}, "x.toml")


@pytest.mark.parametrize(("step", "intervals", "substep"), [
    (0.1, (0.01, 0.01), 0.001),  # SUMO's 0.1 s step, the default log interval and rate
    (0.05, (0.01, 0.01), 0.001),
    (1 / 10, (0.01, 0.01), 0.001),  # highway-env at 10 Hz, 5 Hz
    (1 / 5, (0.01, 0.01), 0.001),
    (1 / 15, (0.01, 0.01), 1 / 1200),  # at 15 Hz, with the log interval and a 100 Hz update
    (1 / 15, (), 1 / 1005),  # the frame alone
    (0.1, (0.01, 1 / 30), 1 / 1200),  # a 30 Hz controller
    (0.1, (0.0131,), 1e-4),
    (0.0005, (0.01,), 0.0005),  # a step shorter than 1 ms is its own sub-step
    (1 / 15, (0.01, 1 / 37), None),  # 1/11100 s: shorter than 0.1 ms
    (0.1, (0.01234567891,), None),  # no fraction of a microsecond
])
def test_the_default_substep_is_the_longest_of_at_most_1_ms_that_fits(step, intervals, substep):
    assert fitting_substep(step, *intervals) == substep


def _without_substep(path: Path) -> dict:
    data = read_toml(path)
    data.setdefault("name", path.stem)
    del data["substep"]
    return data


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_scenario_at_1_ms_gets_the_float_0_001_as_its_default(path):
    """Bit for bit: the paper's runs, the SUMO and highway scenarios at 0.1 s, 0.05 s and 10 Hz
    run exactly as with substep = 0.001 written out."""
    given = load_scenario(path)
    default = validate(_without_substep(path), str(path), base=path.parent)
    if given.substep == 0.001:
        assert default.substep == 0.001
        assert struct.pack("<d", default.substep) == struct.pack("<d", 0.001)
        assert default.model_dump() == given.model_dump()
    else:  # highway_roundabout's 1/900 s: roundabout-v0's 15 Hz frames
        assert default.substep == 1 / 1200


def test_the_default_substep_follows_the_environment_s_frame_and_is_not_given():
    path = SCENARIOS / "highway_roundabout.toml"
    data = _without_substep(path)
    s = validate(data, str(path), base=path.parent)
    assert s.substep == 1 / 1200  # roundabout-v0's own 15 Hz
    assert "substep" not in s.model_dump(exclude_unset=True)  # a running host decides afresh
    assert s.model_dump()["substep"] == 1 / 1200  # scenario.json: the sub-step used
    data["highway"]["simulation_frequency"] = 10
    assert validate(data, str(path), base=path.parent).substep == 0.001


def test_the_default_substep_follows_sumo_s_step(tmp_path):
    path = SCENARIOS / "sumo_case1.toml"
    data = _without_substep(path)
    data["sumo"]["step_length"] = 0.05
    assert validate(data, str(path), base=path.parent).substep == 0.001
    data["control"]["rate_hz"] = 30.0
    assert validate(data, str(path), base=path.parent).substep == 1 / 1200


@pytest.mark.parametrize(("scenario", "changes", "needles"), [
    # No default fits: the message says what to change.
    ("highway_roundabout.toml", {"control": {"rate_hz": 37.0}},
     ["control.rate_hz = 37.0", "0.0001 to 0.001 s", "a 15 Hz frame", "or a substep"]),
    ("sumo_case1.toml", {"log_interval": 0.01234567891},
     ["log_interval = 0.01234567891", "SUMO's step (0.1 s)", "or a substep"]),
    # A substep given that does not fit is refused naming it and the step, as before.
    ("sumo_case1.toml", {"substep": 0.003, "log_interval": 0.03, "duration": 3.0,
                         "control": {"rate_hz": 100 / 3}},
     ["sumo.step_length = 0.1", "substep = 0.003;", "substep = 0.001 would do"]),
    ("highway_roundabout.toml", {"substep": 0.001},
     ["highway.simulation_frequency = 15 (roundabout-v0's own)", "substep = 0.001;",
      "substep = 0.0008333333333333334 (1/1200 s) would do, as would no substep"]),
])
def test_a_substep_that_does_not_fit_names_what_to_change(scenario, changes, needles):
    path = SCENARIOS / scenario
    data = _without_substep(path)
    for key, value in changes.items():
        if isinstance(value, dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    with pytest.raises(InputError) as e:
        validate(data, str(path), base=path.parent)
    for needle in needles:
        assert needle in str(e.value), str(e.value)


@pytest.mark.parametrize(("env", "needles"), [
    ("nope-v0", ["highway.env = 'nope-v0'", "registered", "'highway-fast-v0'",
                 "'roundabout-v0'"]),
    ("roundabot-v0", ["highway.env = 'roundabot-v0'", "the closest: 'roundabout-v0'"]),
    ("Highway-v0", ["the closest: 'highway-v0'"]),
    ("CartPole-v1", ["highway.env = 'CartPole-v1'", "a highway-env environment"]),
    ("postcrash/CollisionRecovery-v0", ["env = 'highway-fast-v0' is the same environment"]),
    ("intersection-multi-agent-v0", ["one controlled vehicle"]),
])
def test_an_environment_postcrash_cannot_wrap_is_refused_at_load(tmp_path, env, needles):
    path = write(tmp_path, f'backend = "highway"\n[highway]\nenv = "{env}"\n')
    with pytest.raises(InputError) as e:
        load_scenario(path)
    for needle in needles:
        assert needle in str(e.value), str(e.value)
