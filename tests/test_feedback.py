"""The closed-loop controllers of DESIGN §3.8 in the kernel: feedback (LQR, rate-limited
steering), the multi-collision brake, and the curvature feedforward of the paper's law."""

import numpy as np
import pytest

from postcrash import control
from postcrash.control import ControlSpec, feedback, pack
from postcrash.control import layout as L
from postcrash.models import GENERALIZED, REFERENCE_3DOF
from postcrash.path import ReferencePath
from postcrash.runner import run_scenario
from postcrash.scenario import validate
from postcrash.takeover import EgoState, Takeover
from postcrash.track import project
from postcrash.vehicle import PRESETS as VEHICLES

PAPER = VEHICLES["paper"]


def scenario(**control_keys):
    collision = control_keys.pop("collision", {"vx0": 30.0, "vy0": 20.0, "wz0": 0.0})
    model = control_keys.pop("model", "generalized")
    return validate({"model": {"name": model}, "collision": collision,
                     "control": {"kind": "feedback", **control_keys}}, "test")


@pytest.mark.parametrize("model", ["generalized", "reference_3dof"])
@pytest.mark.parametrize("case", [(20.0, 0.0), (10.0, 0.35)])
def test_feedback_recovers_the_papers_cases_fast_within_its_limits(model, case):
    vy0, wz0 = case
    result = run_scenario(scenario(model=model, collision={"vx0": 30.0, "vy0": vy0,
                                                            "wz0": wz0}))
    m = result.metrics
    assert m["recovered"] and m["time_to_recovery_s"] <= 4.0
    assert m["max_steer_rad"] <= 0.5 and m["max_steer_rate_rad_s"] <= 0.6
    # It steers back against the push: the first steering is to the right (negative).
    steer = result.trajectory["steer"]
    assert steer[np.flatnonzero(steer)[0]] < 0.0
    # It holds the speed at the impact.
    assert abs(result.trajectory["vx"][-1] - 30.0) < 0.05


def test_the_steering_rate_limit_is_a_ramp_at_the_limit():
    tight = run_scenario(scenario(max_steer_rate_rad_s=0.1, max_steer_rad=0.05)).trajectory
    rate = np.diff(tight["steer"]) / np.diff(tight["t"])
    assert np.abs(rate).max() <= 0.1
    assert np.abs(rate).max() > 0.0999  # the limit is reached: it is what bounds the steering
    assert np.abs(tight["steer"]).max() <= 0.05


def test_inputs_are_held_between_updates_at_rate_hz():
    tr = run_scenario(validate({"log_interval": 0.001, "duration": 1.0, "collision": {
        "vy0": 5.0}, "control": {"kind": "feedback", "rate_hz": 20.0}}, "test")).trajectory
    force = tr["force"]
    changes = np.flatnonzero(np.diff(force) != 0.0) + 1
    # The force changes only at updates, every 50 ms (a row a ms).
    assert len(changes) > 5 and np.all(changes % 50 == 0)
    rate = np.round(np.diff(tr["steer"]) / 1e-3, 9)
    assert np.all(np.flatnonzero(np.diff(rate) != 0.0) % 50 == 49)


def test_gains_come_from_the_model_and_are_scheduled_on_speed():
    gains_slow, steady_slow = feedback.design(GENERALIZED, 10.0, PAPER.as_tuple(), 0.01)
    gains_fast, steady_fast = feedback.design(GENERALIZED, 40.0, PAPER.as_tuple(), 0.01)
    assert not np.allclose(gains_slow, gains_fast)
    # Neutral steer (the paper's car): the steady state of a curve κ steers δ = κ·L, no more.
    assert steady_slow[1] == pytest.approx(PAPER.lf + PAPER.lr, rel=1e-3)
    assert steady_fast[1] == pytest.approx(PAPER.lf + PAPER.lr, rel=5e-3)
    # The closed loop of the design is stable at every tabled speed.
    for v in feedback.SPEEDS_MPS:
        jac = feedback.jacobian(REFERENCE_3DOF, v, PAPER.as_tuple())
        assert jac[0, 0] < 0.0 and jac[1, 1] < 0.0


def test_brake_decelerates_at_6_down_to_10_kmh_without_steering():
    tr = run_scenario(validate({"collision": {"vy0": 0.0}, "control": {"kind": "brake"}},
                               "test")).trajectory
    assert np.all(tr["steer"] == 0.0)
    decel = -np.diff(tr["vx"]) / np.diff(tr["t"])
    braking = tr["vx"][1:] > 3.0
    np.testing.assert_allclose(decel[braking][5:], 6.0, rtol=1e-3)
    assert tr["vx"][-1] == pytest.approx(10.0 / 3.6, abs=0.1)


def arc(radius: float, length: float, sign: float = 1.0) -> np.ndarray:
    a = np.linspace(0.0, length / radius, int(length / 10.0) + 1)
    return np.c_[radius * np.sin(a), sign * radius * (1.0 - np.cos(a))]


def takeover(kind: str, path: ReferencePath, **keys) -> Takeover:
    return Takeover(vehicle=PAPER, model="generalized",
                    control=ControlSpec(kind=kind, law=control.PRESETS[
                        "paper-case1-generalized"], **keys),
                    start=EgoState(30.0, 0.0, 0.0, 0.0, 0.0, 0.0), substep=1e-3,
                    log_interval=0.01, duration=20.0, reference=path)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_feedback_follows_a_curve_without_an_impact(sign):
    path = ReferencePath.smoothed(arc(500.0, 1200.0, sign))
    t = takeover("feedback", path)
    t.advance(20.0)
    tr = t.trajectory()
    # The car starts straight on the arc's tangent: the error stays within centimetres.
    assert np.abs(tr["lateral_error"]).max() < 0.05
    assert np.sign(tr["steer"][-1]) == sign


def test_heuristic_feedforward_follows_a_curve_and_is_zero_on_a_straight_path():
    path = ReferencePath.smoothed(arc(800.0, 1200.0))
    with_ff = takeover("heuristic", path)
    without = takeover("heuristic", path, feedforward=False)
    for t in (with_ff, without):
        t.advance(20.0)
    # Open loop: the feedforward holds the bend, but nothing corrects the start's transient
    # (the steady state has a sideslip the car does not start with), so some error is left.
    ff = np.abs(with_ff.trajectory()["lateral_error"]).max()
    assert ff < 10.0 and np.abs(without.trajectory()["lateral_error"]).max() > 20.0 * ff
    c, _ = pack(ControlSpec(kind="heuristic", law=control.PRESETS["paper-case1-generalized"]),
                vehicle=PAPER, model="generalized", vx0=30.0, substep=1e-3,
                path=ReferencePath.straight())
    assert c[L.FEEDFORWARD] == 0.0 and c[L.UPDATE_STEPS] > 1e18  # the paper's open loop


def test_projection_onto_the_path_table_matches_the_metrics():
    path = ReferencePath.smoothed(arc(400.0, 800.0))
    table = path.table()
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 700.0, 200)
    s = np.array([path.station(xi, 0.0) for xi in x])
    pts = np.array([path.points[min(int(si), len(path.points) - 1)] for si in s])
    px, py = pts[:, 0], pts[:, 1] + rng.uniform(-3.0, 3.0, 200)
    e_y, _ = path.errors(px, py, np.zeros(200))
    got = np.array([project(table, a, b, 0)[1] for a, b in zip(px, py, strict=True)])
    np.testing.assert_allclose(got, e_y, atol=1e-9)


def test_update_period_must_be_whole_substeps():
    with pytest.raises(Exception, match="rate_hz"):
        validate({"control": {"kind": "feedback", "rate_hz": 300.0}}, "test")
