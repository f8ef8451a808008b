import numpy as np

from postcrash.paper import paper_scenario
from postcrash.runner import model_takeover, run_scenario


def test_host_steps_give_the_same_run_bit_for_bit():
    scenario = paper_scenario(2, "generalized", controlled=True)
    whole = model_takeover(scenario)
    whole.advance(scenario.duration)
    stepped = model_takeover(scenario)
    while not stepped.finished:
        stepped.advance(0.1)
    assert stepped.t == whole.t
    a, b = whole.trajectory(), stepped.trajectory()
    assert len(a["t"]) == 2001
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert whole.metrics() == stepped.metrics()


def test_host_step_not_aligned_with_the_log():
    scenario = paper_scenario(1, "reference", controlled=True)
    whole = model_takeover(scenario)
    whole.advance(scenario.duration)
    odd = model_takeover(scenario)
    for _ in range(20000 // 7):
        odd.advance(0.007)
    odd.advance(scenario.duration - odd.t)
    np.testing.assert_array_equal(whole.trajectory()["y"], odd.trajectory()["y"])


def test_advancing_past_the_duration_keeps_logging():
    scenario = paper_scenario(1, "generalized", controlled=False)
    takeover = model_takeover(scenario)
    takeover.advance(25.0)
    tr = takeover.trajectory()
    assert len(tr["t"]) == 2501 and tr["t"][-1] == 25.0


def test_same_scenario_same_numbers():
    scenario = paper_scenario(2, "reference", controlled=True)
    a, b = run_scenario(scenario), run_scenario(scenario)
    assert a.metrics == b.metrics
    for key in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key])


def test_trajectory_errors_are_against_the_path_y0():
    result = run_scenario(paper_scenario(1, "generalized", controlled=True))
    tr = result.trajectory
    np.testing.assert_array_equal(tr["lateral_error"], tr["y"])
    np.testing.assert_array_equal(tr["heading_error"], tr["psi"])
    assert tr["t"][0] == 0.0 and tr["vy"][0] == 20.0
    assert result.metrics["status"] == "ok" and result.metrics["kinematic_from_s"] is None
