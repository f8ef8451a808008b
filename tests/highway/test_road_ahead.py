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
    assert np.abs(kappa).max() == pytest.approx(0.05, rel=0.05)  # the bend is reached
    # What the bend asks of the tyres at the speed the car takes it, v²·|κ|, stays within the
    # friction μ·g (at the 16 m/s it came at, 12.8 m/s²); in the bend the speed settles at
    # its limit, sqrt(share·μ·g/κ).
    assert (vx**2 * np.abs(kappa)).max() <= G
    assert vx[-1] == pytest.approx(np.sqrt(LATERAL_SHARE * G / abs(kappa[-1])), abs=0.5)
    assert vx[0] > 15.0
