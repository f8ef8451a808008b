import math

import numpy as np

from postcrash.metrics import Thresholds
from postcrash.paper import paper_scenario
from postcrash.path import ReferencePath
from postcrash.runner import model_takeover, run_scenario
from postcrash.scenario import ControlSection, VehicleSection
from postcrash.takeover import EgoState, Takeover, cornering_sideslip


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


def test_the_errors_follow_the_run_where_the_path_comes_back_near_itself():
    # A spiral: a second turn 0.4 m inside the first. A car 0.25 m inside the first turn is
    # 0.15 m from the second, which a nearest-point projection takes; the run is on the first.
    a = np.linspace(0.0, 4.0 * math.pi, 800)
    radius = 20.0 - 0.4 * a / (2.0 * math.pi)
    path = ReferencePath.smoothed(np.c_[radius * np.sin(a), 20.0 - radius * np.cos(a)])
    b = np.linspace(0.3, 2.0, 50)
    r = 20.0 - 0.4 * b / (2.0 * math.pi) - 0.25
    x, y, psi = r * np.sin(b), 20.0 - r * np.cos(b), b
    nearest, _ = path.errors(x, y, psi)
    e_y, e_psi, station = path.along(x, y, psi)
    np.testing.assert_allclose(e_y, 0.25, atol=0.03)
    np.testing.assert_allclose(nearest[10:], -0.15, atol=0.03)
    np.testing.assert_allclose(station, 20.0 * b, rtol=0.02)
    np.testing.assert_allclose(e_psi, 0.0, atol=0.01)


def test_along_a_straight_path_is_errors_bit_for_bit():
    path = ReferencePath.straight()
    x, y, psi = np.linspace(0.0, 50.0, 11), np.linspace(-1.0, 2.0, 11), np.full(11, 0.1)
    e_y, e_psi, station = path.along(x, y, psi)
    ref_y, ref_psi = path.errors(x, y, psi)
    np.testing.assert_array_equal(e_y, ref_y)
    np.testing.assert_array_equal(e_psi, ref_psi)
    np.testing.assert_array_equal(station, x)


def arc_takeover(duration: float = 6.0) -> Takeover:
    """A car on a 100 m arc at 15 m/s in its steady cornering state: on its path, turning at
    its path's rate, its CG slipping at the cornering sideslip."""
    vehicle = VehicleSection().params()
    radius, speed = 100.0, 15.0
    a = np.linspace(-0.5, 2.5, 301)
    path = ReferencePath.smoothed(np.c_[radius * np.sin(a), radius - radius * np.cos(a)])
    beta = float(cornering_sideslip(np.array(1.0 / radius), np.array(speed), vehicle))
    start = EgoState(vx=speed * math.cos(beta), vy=speed * math.sin(beta), wz=speed / radius,
                     x=0.0, y=0.0, psi=-beta)
    return Takeover(vehicle=vehicle, model="generalized",
                    control=ControlSection(kind="feedback").spec(), start=start, substep=0.001,
                    log_interval=0.01, duration=duration, reference=path,
                    thresholds=Thresholds())


def test_a_car_driving_its_curved_path_is_recovered():
    takeover = arc_takeover()
    takeover.advance(6.0)
    m = takeover.metrics()
    assert m["recovered"] is True and m["time_to_recovery_s"] < 0.2  # the steering settles
    assert m["recovered_reason"] is None and abs(m["final_lateral_error_m"]) < 0.05


def test_a_window_shorter_than_the_hold_is_null_with_its_reason():
    takeover = arc_takeover(duration=1.5)
    takeover.advance(1.5)
    m = takeover.metrics()
    assert m["recovered"] is None and "shorter than hold_s" in m["recovered_reason"]


def test_struck_again_near_the_end_is_null_naming_the_impact():
    takeover = arc_takeover()
    takeover.advance(5.5)
    st = takeover.state
    takeover.kick(st.vx, st.vy + 3.0, st.wz + 0.3)
    takeover.advance(0.5)
    m = takeover.metrics()
    assert m["recovered"] is None
    assert "struck again at 5.50 s" in m["recovered_reason"]
