"""Slow for the road ahead (issue 17, item 2): the feedback controller holds the speed to what
its tyres take on the curvature ahead, so a car struck before u-turn-v0's 20 m bend (at 16 m/s
it would need 12.8 m/s², more than the friction gives) takes the bend on its path."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import postcrash  # noqa: F401  (registers the environment)
from postcrash.control.feedback import LATERAL_SHARE
from postcrash.highway import CollisionInjection
from postcrash.highway.injection import env_idle_action

G = 9.8  # the paper vehicle's


def test_the_feedback_slows_for_the_bend_and_recovers_in_it():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = gym.make("u-turn-v0")
    env = CollisionInjection(base, duration=10.0, substep=1.0 / 900.0,
                             collision={"time": 2.0, "vy0": 1.5, "wz0": 0.0},
                             control={"kind": "feedback"}, contacts={"enabled": False},
                             model={"tyres": "fiala"})
    np.random.seed(1)
    env.reset(seed=1)
    while True:
        _, _, terminated, truncated, info = env.step(env_idle_action(env.unwrapped))
        if terminated or truncated:
            break
    m = info["recovery"]
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 0.5, m
    tr = env.takeover.trajectory()
    kappa = env.reference.curvature_at(np.asarray(tr["x"]), np.asarray(tr["y"]))
    vx = np.asarray(tr["vx"])
    assert np.abs(kappa).max() == pytest.approx(0.05, rel=0.1)  # the bend is reached
    # What the bend asks of the tyres at the speed the car takes it, v²·|κ|, stays within the
    # friction μ·g (at the 16 m/s it came at, 12.8 m/s²); in the bend the speed settles at
    # its limit, sqrt(share·μ·g/κ).
    assert (vx**2 * np.abs(kappa)).max() <= G
    assert vx[-1] == pytest.approx(np.sqrt(LATERAL_SHARE * G / abs(kappa[-1])), abs=0.5)
    assert vx[0] > 15.0


def _recover(env_id: str, duration: float, seed: int = 2):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = gym.make(env_id)
    env = CollisionInjection(base, duration=duration, substep=1.0 / 900.0,
                             collision={"time": 2.0, "vy0": 1.5, "wz0": 0.0},
                             control={"kind": "feedback"}, contacts={"enabled": False},
                             model={"tyres": "fiala"})
    np.random.seed(seed)
    env.reset(seed=seed)
    while True:
        _, _, terminated, truncated, info = env.step(env_idle_action(env.unwrapped))
        if terminated or truncated:
            return env, info["recovery"]


def test_a_racetrack_path_is_one_a_car_can_drive_round_and_round():
    """highway-env's racetrack arcs overrun into the next lane by 1°: a path that doubled back
    there was a cusp (κ of 1.7/m, the heading turned 180°) and the car left the road; a path
    that stopped short of its start left the car past its end within 20 s."""
    env, m = _recover("racetrack-v0", 10.0)
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 0.5, m
    base = env.unwrapped
    path, lanes = env._route_path(base, base.vehicle)
    table = path.table()
    from postcrash.track import PKAPPA, PS, PTHETA

    kappa = table[:, PKAPPA]
    # The tightest lane is the inner arc of 15 m radius: nothing tighter, and the heading's
    # rate along the path is its curvature (the two agree: no heading transient to follow).
    assert np.abs(kappa).max() < 1.0 / 13.0
    rate = np.diff(table[:, PTHETA]) / np.diff(table[:, PS])
    assert np.abs(rate - 0.5 * (kappa[1:] + kappa[:-1])).max() < 0.005
    # A 40 s recovery goes round the track again (one lap of its lanes is 380 m).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        long = CollisionInjection(gym.make("racetrack-v0"), duration=40.0,
                                  collision={"time": 2.0, "vy0": 1.5})
    long.reset(seed=2)
    path, lanes = long._route_path(long.unwrapped, long.unwrapped.vehicle)
    assert len(lanes) > len(set(lanes)) and path.length > 40.0 * 9.0


def test_the_roundabout_is_recovered_on_the_default_window():
    """Through the ring and out of its exit (the exit's S-bend lies at 8-10 s: a window that
    ends there ends in a transient)."""
    _, m = _recover("roundabout-v0", 20.0, seed=1)
    assert m["recovered"] and m["final_heading_error_rad"] == pytest.approx(0.0, abs=0.01), m


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_racetrack_is_recovered_on_the_default_window(seed):
    """Round the racetrack's S-bends for the default 20 s: the car holds its path through
    every change of curvature to the yaw-rate threshold (0.05 rad/s). With the curvature read
    0.2 s ahead, as the paper's law reads it, the LQR regulated to the next bend's steady state
    early, cut into it by 0.19 m and came out of it turning 0.09 rad/s off the path's rate:
    seeds 2 and 3 did not recover."""
    env, m = _recover("racetrack-v0", 20.0, seed=seed)
    assert m["recovered"] and m["peak_lateral_deviation_m"] < 2.5, m
    tr = env.takeover.trajectory()
    late = np.asarray(tr["t"]) > 16.0
    assert np.abs(np.asarray(tr["lateral_error"])[late]).max() < 0.15
