"""CollisionInjection keeps the environment's observation and action spaces; RecoveryObservation
adds the recovery's errors (real highway-env throughout)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import postcrash  # noqa: F401  (registers the environment)
from postcrash.highway import ENV_ID, CollisionInjection, RecoveryObservation
from postcrash.highway.injection import env_idle_action, injection

KEYWORDS = {"collision": {"time": 1.0, "vy0": 1.0}, "control": {"kind": "feedback"},
            "duration": 2.0, "contacts": {"enabled": False}}
# highway-env's own tests' observation (test_occupancy_grid_shape_no_uint8_overflow): a
# uint8 grid, the space the Dict observation broke.
GRID = {"observation": {"type": "OccupancyGrid", "features": ["presence"],
                        "grid_size": [[-50, 50], [-50, 50]], "grid_step": [1, 1]}}


@pytest.mark.parametrize("env_id, config", [("highway-fast-v0", {}), ("highway-fast-v0", GRID),
                                            ("parking-v0", {}), ("racetrack-v0", {})])
def test_the_wrapped_environment_has_its_own_spaces_and_observations(env_id, config):
    raw = gym.make(env_id, config=config)
    wrapped = CollisionInjection(gym.make(env_id, config=config), **KEYWORDS)
    assert wrapped.observation_space == raw.observation_space
    assert wrapped.action_space == raw.action_space
    obs_raw, _ = raw.reset(seed=3)
    obs, _ = wrapped.reset(seed=3)
    assert wrapped.observation_space.contains(obs)
    # Before the impact the observations are the environment's, value for value.
    for a, b in zip(gym.spaces.flatten(raw.observation_space, obs_raw),
                    gym.spaces.flatten(wrapped.observation_space, obs), strict=True):
        assert a == b
    idle = env_idle_action(raw.unwrapped)
    while True:
        obs, _, terminated, truncated, info = wrapped.step(idle)
        assert wrapped.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert wrapped.takeover is not None and "recovery" in info


def test_agent_mode_changes_the_action_space_only():
    raw = gym.make("highway-fast-v0")
    wrapped = CollisionInjection(gym.make("highway-fast-v0"), **KEYWORDS,
                                 highway={"action_mode": "agent"})
    assert wrapped.action_space == gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    assert wrapped.observation_space == raw.observation_space


def test_recovery_observation_adds_the_errors_beside_the_environments_own():
    inner = CollisionInjection(gym.make("highway-fast-v0"), **KEYWORDS)
    env = RecoveryObservation(inner)
    assert env.observation_space["env"] == inner.observation_space
    assert env.observation_space["recovery"].shape == (4,)
    obs, _ = env.reset(seed=2)
    assert obs["recovery"][2:].tolist() == [0.0, 0.0]  # no takeover before the impact
    for _ in range(3):  # 1 Hz policy: the impact at 1 s is in the second step
        obs, *_ = env.step(env_idle_action(env.unwrapped))
    st = inner.takeover.state
    assert obs["recovery"].tolist() == inner.recovery_state().astype(np.float32).tolist()
    assert obs["recovery"][3] == pytest.approx(st.wz, abs=1e-6) and st.wz != 0.0
    assert injection(env) is inner
    check_env(RecoveryObservation(CollisionInjection(gym.make("highway-fast-v0"), **KEYWORDS)),
              skip_render_check=True)


def test_recovery_observation_needs_a_collision_injection():
    with pytest.raises(ValueError, match="no CollisionInjection"):
        RecoveryObservation(gym.make("highway-fast-v0"))


def test_the_registered_environment_has_it_on_and_can_leave_it_off():
    on = gym.make(ENV_ID, duration=1.0)
    off = gym.make(ENV_ID, duration=1.0, recovery_observation=False)
    assert set(on.observation_space.spaces) == {"env", "recovery"}
    assert off.observation_space == on.observation_space["env"]
