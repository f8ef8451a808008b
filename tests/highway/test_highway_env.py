"""postcrash/CollisionRecovery-v0 (CollisionInjection on highway-fast-v0) with real highway-env:
gymnasium's checker, seeding, frames, traffic reaction, secondary collisions, agent mode."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import postcrash  # noqa: F401  (registers the environment)
from postcrash.highway import ENV_ID
from postcrash.highway.frames import from_highway, to_highway
from postcrash.highway.injection import injection

IDLE = 1  # highway-fast-v0's meta-action: keep lane and speed


def make(render_mode=None, config=None, agent=False, **scenario):
    if agent:
        scenario["highway"] = {"action_mode": "agent"}
    # These test the wrapper's interface, not contacts (tests/highway/test_contacts.py).
    scenario.setdefault("contacts", {"enabled": False})
    return gym.make(ENV_ID, config=config or {}, render_mode=render_mode, **scenario)


def action_of(env, action):
    return (np.asarray(action, dtype=np.float32)
            if injection(env).options.action_mode == "agent" else IDLE)


def episode(env, seed, action=(0.0, 0.0)):
    env.reset(seed=seed)
    observed = []
    while True:
        obs, _, terminated, truncated, info = env.step(action_of(env, action))
        observed.append(obs["env"])
        if terminated or truncated:
            return np.array(observed), info


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_env_checker_passes(render_mode):
    env = make(render_mode, config={"vehicles_count": 8}, duration=2.0,
               collision={"time": 1.0})
    check_env(env, skip_render_check=render_mode is None)


def test_registered_on_import_and_through_the_module_name():
    assert ENV_ID in gym.registry
    env = gym.make(f"postcrash:{ENV_ID}", duration=1.0)
    assert env.spec.id == ENV_ID
    assert env.unwrapped.spec.id == ENV_ID
    assert injection(env).scenario.duration == 1.0


def test_same_seed_same_episode_other_seed_other_traffic():
    env = make(duration=6.0)
    a, info_a = episode(env, 11)
    b, info_b = episode(env, 11)
    c, _ = episode(env, 12)
    np.testing.assert_array_equal(a, b)
    assert info_a["recovery"] == info_b["recovery"]
    assert not np.array_equal(a[0], c[0])


def test_frames_round_trip_and_mirror():
    rng = np.random.default_rng(0)
    for x, y, psi in rng.uniform(-100, 100, (50, 3)):
        assert from_highway(*to_highway(x, y, psi)) == (x, y, psi)
    # Left of travel in the world (+y) is up the screen in highway-env (-y).
    assert to_highway(0.0, 1.0, 0.1) == (0.0, -1.0, -0.1)


@pytest.mark.parametrize(("steer", "side"), [(0.5, 1.0), (-0.5, -1.0)])
def test_a_left_steer_moves_the_ego_left(steer, side):
    env = make(agent=True, config={"policy_frequency": 10}, duration=3.0,
               collision={"time": 1.0, "vy0": 0.0, "wz0": 0.0, "enabled": True})
    env.reset(seed=2)
    ego = env.unwrapped.vehicle
    for _ in range(10):  # up to the impact
        env.step(np.zeros(2, dtype=np.float32))
    y0 = ego.position[1]
    for _ in range(10):
        obs, *_ = env.step(np.array([steer, 0.0], dtype=np.float32))
    e_y = obs["recovery"][0]
    assert side * e_y > 0.1
    assert side * (y0 - ego.position[1]) > 0.1  # highway-env's y grows to the right


SEED_FOLLOWER = 0


def test_a_follower_in_the_intruded_lane_brakes():
    # A car behind the ego in the lane to its left, where the impact pushes it.
    def speeds(enabled):
        env = make(config={"policy_frequency": 10}, duration=10.0,
                   collision={"time": 5.0, "vy0": 20.0, "wz0": 0.0, "enabled": enabled})
        env.reset(seed=SEED_FOLLOWER)
        road = env.unwrapped.road
        log = []
        while True:
            *_, terminated, truncated, _ = env.step(IDLE)
            log.append([v.speed for v in road.vehicles])
            if env.unwrapped.steps == 50:
                ego = env.unwrapped.vehicle
                lane0 = [i for i, v in enumerate(road.vehicles) if v is not ego
                         and v.lane_index[2] == 0 and -30 < v.position[0] - ego.position[0] < 0]
            if terminated or truncated:
                return np.array(log), lane0

    hit, followers = speeds(True)
    calm, _ = speeds(False)
    assert followers
    slowed = [(calm[5:, i] - hit[5:, i]).max() for i in followers]
    assert max(slowed) > 1.0


def test_a_secondary_collision_is_counted_and_the_episode_goes_on():
    env = make(config={"policy_frequency": 10}, duration=8.0,
               collision={"time": 1.0, "vy0": 20.0, "wz0": 0.0, "enabled": True})
    env.reset(seed=4)
    u = env.unwrapped
    ego = u.vehicle
    # Stage it: a car right beside the ego in the lane to its left, at its speed.
    other = next(v for v in u.road.vehicles if v is not ego)
    other.position = ego.position + np.array([0.0, -4.0])
    other.heading, other.speed, other.target_speed = ego.heading, ego.speed, ego.speed
    other.on_state_update()
    other.target_lane_index = other.lane_index  # it stays in that lane
    other.enable_lane_change = False
    steps, infos = 0, []
    while True:
        _, _, terminated, truncated, info = env.step(IDLE)
        steps += 1
        infos.append(info)
        if terminated or truncated:
            break
    assert not terminated and truncated and steps == 90
    recovery = infos[-1]["recovery"]
    assert recovery["secondary_collisions"] >= 1 and recovery["min_gap_m"] == 0.0
    assert infos[20]["secondary_collisions"] >= 1  # seen while it happened
    # The ego was not frozen: it drove on at about its speed and recovered its lane.
    assert recovery["min_speed_mps"] > 25.0
    assert not ego.crashed


def test_agent_mode_with_zero_action_is_no_control():
    collision = {"time": 2.0, "vy0": 10.0, "wz0": 0.35, "enabled": True}
    agent = make(agent=True, collision=collision, duration=8.0)
    none = make(collision=collision, duration=8.0,
                control={"kind": "none", "preset": "paper-case2-generalized"})
    _, info_agent = episode(agent, 5)
    _, info_none = episode(none, 5)
    ta = injection(agent).takeover.trajectory()
    tn = injection(none).takeover.trajectory()
    for key in ta:
        np.testing.assert_array_equal(ta[key], tn[key], err_msg=key)
    assert info_agent["recovery"] == info_none["recovery"]
    assert info_none["recovery"]["recovered"] is False  # Case 2 drifts without control
    # And the agent's steering does steer: a constant left action ends far left of no action.
    episode(agent, 5, action=(0.3, 0.0))
    tl = injection(agent).takeover.trajectory()
    n = min(len(tl["t"]), len(ta["t"]))
    assert tl["lateral_error"][n - 1] > ta["lateral_error"][n - 1] + 1.0


def test_observation_holds_the_recovery_errors():
    env = make(config={"policy_frequency": 10}, duration=3.0,
               collision={"time": 1.0, "vy0": 20.0, "wz0": 0.0, "enabled": True})
    obs, _ = env.reset(seed=1)
    assert obs["recovery"][2:].tolist() == [0.0, 0.0]
    assert env.observation_space["env"].contains(obs["env"])
    for _ in range(11):
        obs, *_ = env.step(IDLE)
    e_y, e_psi, vy, wz = obs["recovery"]
    st = injection(env).takeover.state
    assert e_y > 0.5 and vy == pytest.approx(st.vy, rel=1e-6) and wz == pytest.approx(st.wz)
    assert math.isfinite(e_psi)


def test_an_environment_that_retunes_the_drivers_does_not_change_the_next_one():
    """intersection-v0 sets IDMVehicle's jam distance and comfort accelerations on the class
    at its reset; a highway-env environment made after it drives highway-env's own drivers."""
    from highway_env.vehicle.behavior import IDMVehicle

    from postcrash.highway.making import make

    make("highway-fast-v0", "test").close()
    before = (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN)
    env = make("intersection-v0", "test")
    env.reset(seed=1)
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX) == (7, 6)
    env.close()
    make("highway-fast-v0", "test").close()
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX,
            IDMVehicle.COMFORT_ACC_MIN) == before
