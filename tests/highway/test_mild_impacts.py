"""A mild impact (1.5 m/s across the ego, 0.1 rad/s) under the feedback on every highway-env
environment with one controlled vehicle: recovered, or the record says why; never "not
recovered" on a car that ends on its path (scripts/highway_mild_impacts.py makes the table,
two seeds each). Real highway-env throughout."""

import importlib.util
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from postcrash.highway import CollisionInjection
from postcrash.highway.injection import env_idle_action

_spec = importlib.util.spec_from_file_location(
    "highway_mild_impacts", Path(__file__).parents[2] / "scripts" / "highway_mild_impacts.py")
mild = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mild)

# What a record that is not recovered gives as its reason, where the car ends on its path.
UNDECIDED = ("inside the thresholds for the last", "struck again at")


@pytest.mark.parametrize("env_id", mild.highway_env_ids())
def test_a_mild_impact_recovers_or_the_record_says_why(env_id):
    row = mild.mild_impact(env_id, seed=1)
    if not row["ran"]:
        if "multi-agent" in env_id:
            assert "several controlled vehicles" in row["reason"]
        else:  # random-road-v0 generates its road with noise, not in the lock
            assert "expected the package 'noise' installed" in row["reason"]
            assert importlib.util.find_spec("noise") is None
        return
    if env_id.startswith("parking"):
        # The ego starts in the car park, off every lane: nothing to recover to.
        assert row["status"] == "left_road" and row["recovered"] is False
        assert row["reason"] == "left the road"
        return
    if row["speed_before_impact_mps"] == 0.0:
        # random-road-v0 (with noise installed) stands its ego still, 3.4 m beside its lane:
        # a car at rest is not driven back; the record says so (low speed, its e_y named).
        assert row["status"] == "low_speed" and row["recovered"] is False, row
        assert row["reason"].startswith("outside the thresholds") and "|e_y|" in row["reason"]
        return
    assert row["status"] == "ok", row
    # lane-keeping-v0 puts its ego 4 m beside its lane: the task is to steer back to it.
    offset = 4.0 if env_id == "lane-keeping-v0" else 0.0
    assert abs(row["final_lateral_error_m"]) < 0.5
    assert row["peak_lateral_deviation_m"] < offset + 1.0
    if row["recovered"] is not True:
        # Too little of the window left after a bend's change of curvature (the feedback's
        # yaw rate lags the path's there) or after another car's contact to show the hold.
        assert row["recovered"] is None and row["reason"].startswith(UNDECIDED), row


def issue_example(env_id: str) -> dict:
    """The issue's impact: 1.5 m/s and 0.1 rad/s at 2 s, 8 s of feedback, seed 3."""
    env = CollisionInjection(gym.make(env_id), collision={"time": 2.0, "vy0": 1.5, "wz0": 0.1},
                             control={"kind": "feedback"}, duration=8.0)
    np.random.seed(3)
    env.reset(seed=3)
    action = env_idle_action(env.unwrapped)
    while True:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info["recovery"]


def test_on_the_racetrack_a_car_back_on_its_path_is_recovered():
    # Was recovered False 0.016 m and 0.0015 rad from its path: its yaw rate was read against
    # the path's turn alone, not the turn of the cornering attitude as the bends come and go.
    recovery = issue_example("racetrack-v0")
    assert recovery["recovered"] is True and recovery["recovered_reason"] is None
    assert abs(recovery["final_lateral_error_m"]) < 0.02
    assert recovery["peak_lateral_deviation_m"] < 0.1 and recovery["secondary_impacts"] == 0


def test_on_the_two_way_road_struck_again_at_the_end_is_not_a_failed_recovery():
    # Was recovered False 0.006 m from its path: the oncoming traffic struck it at 7.22 s,
    # after it had recovered from the impact, its contact lasting to the window's end.
    recovery = issue_example("two-way-v0")
    assert recovery["recovered"] is None and recovery["secondary_impacts"] >= 1
    assert recovery["recovered_reason"].startswith("struck again at ")
    assert float(recovery["recovered_reason"].split()[3]) > 8.0 - 2.0
    assert any(7.0 < c["time_s"] - 2.0 < 8.0 for c in recovery["collisions"])
    for key, value in recovery.items():
        if isinstance(value, float):
            assert math.isfinite(value), key
