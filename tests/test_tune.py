import json
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from postcrash.control import PRESETS, ControlSpec
from postcrash.control import tune as T
from postcrash.metrics import Thresholds
from postcrash.runner import model_start, run_scenario
from postcrash.scenario import load_scenario, read_toml, validate
from postcrash.takeover import EgoState
from postcrash.vehicle import PRESETS as VEHICLES

from .conftest import SCENARIOS

PAPER = VEHICLES["paper"]
CASE2_IMPACT = EgoState(vx=30.0, vy=10.0, wz=0.35, x=0.0, y=0.0, psi=0.0)


def _tune(spec: ControlSpec, start: EgoState = CASE2_IMPACT, model: str = "generalized"):
    return T.tune(spec, vehicle=PAPER, model=model, start=start, duration=20.0,
                  thresholds=Thresholds(), min_speed=1.0)


def _spec(budget: int, seed: int = 0, preset: str = "paper-case2-generalized") -> ControlSpec:
    return ControlSpec(kind="tuned", law=PRESETS[preset], tune_budget=budget, tune_seed=seed)


def _bits(law) -> bytes:
    return np.array([getattr(law, k) for k in T._FIELDS], dtype=np.float64).tobytes()


def test_same_seed_same_law_bit_for_bit():
    a, b = _tune(_spec(300)), _tune(_spec(300))
    assert _bits(a.law) == _bits(b.law) and a.law == b.law
    assert a.cost == b.cost and a.history == b.history
    assert _bits(_tune(_spec(300, seed=1)).law) != _bits(a.law)


def test_never_worse_than_the_start_and_within_the_budget():
    t = _tune(_spec(300))
    assert t.cost <= t.cost_start
    assert t.cost < t.cost_start  # Table 2's Case 2 preset recovers after 9.4 s: room to gain
    assert t.evaluations <= 300
    assert all(a >= b for a, b in zip(t.history, t.history[1:], strict=False))
    assert t.history[-1] == t.cost
    # The cost is the tuned law's own, evaluated again from its fields.
    runs = T._Runs(t.spec, PAPER, "generalized", CASE2_IMPACT, 20.0, Thresholds(), 1.0)
    fields = np.array([[getattr(t.law, k) for k in T._FIELDS]])
    assert runs.costs(fields)[0] == t.cost
    assert t.spec.kind == "heuristic" and t.spec.law == t.law
    assert replace(t.spec, kind="tuned", law=PRESETS["paper-case2-generalized"]) == _spec(300)
    assert t.law.f_i is None  # the holding force stays the paper's


def test_a_budget_without_room_for_a_search_keeps_the_start():
    t = _tune(_spec(3))
    assert t.law == PRESETS["paper-case2-generalized"]
    assert t.cost == t.cost_start and t.evaluations == 1 and t.history == ()


def test_the_search_space_keeps_the_law_ordered():
    rng = np.random.default_rng(3)
    lo, hi = np.array(T._BOUNDS).T
    points = lo + rng.random((2000, len(lo))) * (hi - lo)
    points[:10] = hi  # every span at its longest: they must shrink to end by the duration
    f = T._decode(points, 20.0, -0.5)
    k_dir, a1, _, tau0, tau1, tau2, tau3, _, tau_c1, tau_c2 = f.T
    assert np.all(tau0 < tau1) and np.all(tau1 <= tau2) and np.all(tau2 < tau3)
    assert np.all(tau3 <= 20.0) and np.all(tau_c1 < tau_c2) and np.all(tau_c2 <= 20.0)
    assert np.all(k_dir == -0.5)
    assert np.allclose(k_dir * a1, points[:, T.AMP], rtol=1e-15)


@pytest.mark.parametrize("name", ["paper_case1_generalized", "paper_case1_reference",
                                  "paper_case2_generalized", "paper_case2_reference"])
def test_tuned_recovers_the_papers_cases_sooner_than_table_2(name):
    preset = run_scenario(load_scenario(SCENARIOS / f"{name}.toml")).metrics
    tuned = run_scenario(load_scenario(SCENARIOS / f"{name}.toml",
                                       ["control.kind=tuned"])).metrics
    assert preset["recovered"] and tuned["recovered"]
    assert tuned["time_to_recovery_s"] < preset["time_to_recovery_s"]
    assert tuned["status"] == "ok"


def test_a_run_of_kind_tuned_is_the_heuristic_run_of_its_law():
    scenario = load_scenario(SCENARIOS / "paper_case2_generalized.toml",
                             ["control.kind=tuned", "control.tune_budget=200"])
    tuning = _tune(scenario.control.spec(), model_start(scenario))
    data = read_toml(SCENARIOS / "paper_case2_generalized.toml")
    data["control"] = {"kind": "heuristic", **{k: getattr(tuning.law, k) for k in T._FIELDS}}
    assert (run_scenario(validate(data, "pasted")).metrics
            == run_scenario(scenario).metrics)


def test_cli_writes_a_control_table_that_reproduces_the_tuned_run(cli, tmp_path):
    scenario = SCENARIOS / "paper_case1_generalized.toml"
    sets = ["control.tune_budget=300", "control.tune_seed=4"]
    out = tmp_path / "tune"
    r = cli("tune", scenario, "-o", out, *[a for s in sets for a in ("--set", s)])
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [".postcrash.json", "control.toml",
                                                      "convergence.png", "tune.json"]
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = tomllib.loads((out / "control.toml").read_text())
    assert list(table) == ["control"]
    control = table["control"]
    assert control["kind"] == "heuristic"
    assert set(T._FIELDS) <= set(control)
    record = json.loads((out / "tune.json").read_text())
    assert record["cost_s"] <= record["cost_start_s"]
    assert record["evaluations"] <= 300 and record["generations"] == len(record["history"])
    assert record["law"] == {**record["law"], **{k: control[k] for k in T._FIELDS}}
    pasted = read_toml(scenario)
    pasted["control"] = control
    tuned = run_scenario(load_scenario(scenario, ["control.kind=tuned", *sets])).metrics
    assert run_scenario(validate(pasted, "pasted")).metrics == tuned
    assert record["run"] == {"model": "generalized", **json.loads(json.dumps(tuned))}


def test_cli_refuses_a_budget_of_zero_and_writes_nothing(cli, tmp_path):
    r = cli("tune", SCENARIOS / "paper_case2_generalized.toml", "-o", tmp_path / "out",
            "--set", "control.tune_budget=0")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "control.tune_budget" in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []
