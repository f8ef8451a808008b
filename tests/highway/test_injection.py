"""CollisionInjection on highway-env's own environments, real highway-env throughout: the episode
runs to the recovery's end, the traffic reacts, the feedback recovers on straight and curved
roads, nothing changes before the impact, gymnasium's checker passes."""

import importlib.util
import math
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import postcrash  # noqa: F401  (registers the environment)
from postcrash.errors import InputError
from postcrash.highway import CollisionInjection, making
from postcrash.highway.injection import env_idle_action, injection

SEED = 1
# Seeds with a vehicle near the ego at the impact (roundabout-v0 has four others).
SEEDS = {"roundabout-v0": 4, "highway-v0": 2, "intersection-v0": 3, "u-turn-v0": 3}
SUB_15HZ = 1.0 / 900.0  # 60 sub-steps a 15 Hz frame
# Impacts that make sense at each environment's speeds (the ego's, under its own control): a
# few m/s of lateral velocity at 24-30 m/s on the straight roads, 1-1.5 m/s at 8-16 m/s.
CASES = {
    # env: (config, impact time s, vy0 m/s, wz0 rad/s, recovery s, substep s, metrics)
    # At 9 s the ego has caught up with a vehicle in the next lane (at 9.73 s highway-env's
    # crash check would freeze it: the environment's episode ends there).
    "highway-v0": ({"vehicles_count": 10}, 9.0, 6.0, 0.1, 4.0, SUB_15HZ, {}),
    # At 12 s the ego (25 m/s) has caught up with the traffic highway-env places ahead of it.
    "highway-fast-v0": ({}, 12.0, 8.0, 0.1, 4.0, 0.001, {}),
    "merge-v0": ({}, 2.0, 5.0, 0.1, 4.0, SUB_15HZ, {}),
    "two-way-v0": ({}, 1.0, 5.0, 0.1, 4.0, SUB_15HZ, {}),
    "exit-v0": ({}, 2.0, 6.0, 0.1, 4.0, 0.001, {}),
    "u-turn-v0": ({}, 2.0, 1.5, 0.0, 4.0, SUB_15HZ, {}),
    # At 5 s the ego is at the junction, crossing traffic close.
    "intersection-v0": ({}, 5.0, 1.5, 0.0, 4.0, SUB_15HZ, {}),
    "roundabout-v0": ({}, 4.0, 2.0, 0.0, 4.0, SUB_15HZ, {}),
    "racetrack-v0": ({}, 1.0, 1.0, 0.0, 3.0, SUB_15HZ, {}),
}
STRAIGHT = ["highway-v0", "highway-fast-v0", "merge-v0", "two-way-v0", "exit-v0", "u-turn-v0"]
# The roundabout's ring (circular lanes); the junction's turn. racetrack-v0 (arcs of 15-25 m
# that highway-env's track joins with gaps of 0.3-1.2 m) runs but does not meet the thresholds.
CURVED = ["roundabout-v0", "intersection-v0"]
# The traffic meets the ego within the recovery in these (racetrack's two other cars are far,
# exit-v0's ahead of it).
WITH_TRAFFIC = ["highway-v0", "highway-fast-v0", "merge-v0", "two-way-v0", "u-turn-v0",
                "intersection-v0", "roundabout-v0"]


def wrap(env_id, enabled=True, **keywords):
    config, time, vy0, wz0, duration, substep, metrics = CASES[env_id]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # "merge-v0 is out of date"
        base = gym.make(env_id, config=config)
    # Contacts off: these test the takeover, its path and its metrics on every environment,
    # with the traffic as an observer (tests/highway/test_contacts.py tests contacts; with
    # them on, highway-v0's ego rear-ends the car ahead at 2.7 m/s and does not recover).
    scenario = {"duration": duration, "substep": substep, "metrics": metrics,
                "collision": {"time": time, "vy0": vy0, "wz0": wz0, "enabled": enabled},
                "control": {"kind": "feedback"}, "contacts": {"enabled": False}, **keywords}
    return CollisionInjection(base, **scenario)


def episode(env, seed=SEED):
    """Run with the idle action; the per-step log of the other vehicles and the last info."""
    # highway-env's vehicles without a route pick their next road with numpy's global
    # generator: seeded too, an episode with the impact and one without differ by it alone.
    np.random.seed(seed)
    env.reset(seed=seed)
    road_vehicles = env.unwrapped.road.vehicles
    action = env_idle_action(env.unwrapped)
    steps = []
    while True:
        _, _, terminated, truncated, info = env.step(action)
        ego = env.unwrapped.vehicle
        steps.append([(v.position.copy(), float(v.action.get("acceleration", 0.0)))
                      for v in road_vehicles if v is not ego])
        if terminated or truncated:
            return {"info": info, "terminated": terminated, "truncated": truncated,
                    "steps": steps, "frames": env.unwrapped.steps, "env": env}


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(env_id, enabled=True):
        if (env_id, enabled) not in cache:
            cache[env_id, enabled] = episode(wrap(env_id, enabled), SEEDS.get(env_id, SEED))
        return cache[env_id, enabled]

    return get


@pytest.mark.parametrize("env_id", list(CASES))
def test_an_impact_runs_to_the_end_of_the_recovery_with_finite_metrics(runs, env_id):
    run = runs(env_id)
    env = run["env"]
    recovery = run["info"]["recovery"]
    assert run["truncated"] and not run["terminated"], recovery["status"]
    # The environment's own duration (roundabout-v0: 11 s, u-turn-v0: 10 s) or a crash does
    # not end it: the recovery does, to the frame.
    assert run["frames"] == env.end_frame
    assert env.takeover.t == pytest.approx(env.scenario.duration)
    assert recovery["impact_time_s"] == pytest.approx(env.scenario.collision.time)
    for key, value in recovery.items():
        if isinstance(value, float):
            assert math.isfinite(value), key
    trajectory = env.takeover.trajectory()
    for name, column in trajectory.items():
        assert np.isfinite(column).all(), name
    assert not env.unwrapped.vehicle.crashed


@pytest.mark.parametrize("env_id", WITH_TRAFFIC)
def test_the_traffic_reacts_to_the_impact(runs, env_id):
    hit, calm = runs(env_id), runs(env_id, enabled=False)
    moved = braked = 0.0
    for a, b in zip(hit["steps"], calm["steps"], strict=False):
        for (pa, acc_a), (pb, acc_b) in zip(a, b, strict=True):
            moved = max(moved, float(np.linalg.norm(pa - pb)))
            braked = max(braked, acc_b - acc_a)
    # Some vehicle brakes harder or drives elsewhere than without the impact, same seed.
    assert moved > 0.5 or braked > 0.5, (moved, braked)


@pytest.mark.parametrize("env_id", STRAIGHT + CURVED)
def test_feedback_recovers_after_a_modest_impact(runs, env_id):
    recovery = runs(env_id)["info"]["recovery"]
    assert recovery["recovered"] is True, recovery
    assert recovery["status"] == "ok"
    assert abs(recovery["final_lateral_error_m"]) < 0.5


def test_the_impact_takes_the_ego_off_its_path_on_the_straight_road(runs):
    recovery = runs("highway-fast-v0")["info"]["recovery"]
    assert recovery["peak_lateral_deviation_m"] > 0.5
    assert recovery["back_in_original_lane"] is True


def test_on_the_roundabout_ring_the_path_follows_the_lanes_curve(runs):
    env = runs("roundabout-v0")["env"]
    trajectory = env.takeover.trajectory()
    assert env.impact_lane[:2] == ("se", "ex")  # a ring segment (CircularLane)
    late = trajectory["t"] >= 1.0
    # The path is the ring as a car drives it (TRANSITION_M): up to κ·σ²/2 = 0.19 m inside
    # the lane's centre, where the car was struck; it closes on it and stays.
    assert np.abs(trajectory["lateral_error"][late]).max() < 0.15
    last = trajectory["t"] >= trajectory["t"][-1] - 1.0
    assert np.abs(trajectory["lateral_error"][last]).max() < 0.05
    # It turns with the ring: about 8 m/s over 24 m.
    assert np.median(trajectory["wz"][late]) == pytest.approx(8.0 / 24.0, rel=0.1)
    # Its heading error settles at the body's steady sideslip, which the default 2° threshold
    # would reject: the reason for the 4° in CASES.
    e_psi = trajectory["heading_error"][late]
    assert 2.0 < np.degrees(np.abs(e_psi)).mean() < 4.0


def test_before_the_impact_the_environment_runs_as_without_the_wrapper():
    # highway-fast-v0: 5 Hz frames, 1 Hz policy; the impact at 2.4 s is frame 12, inside the
    # third policy step.
    config = {"vehicles_count": 10}
    raw = gym.make("highway-fast-v0", config=config)
    wrapped = CollisionInjection(gym.make("highway-fast-v0", config=config), duration=2.6,
                                 collision={"time": 2.4, "vy0": 3.0},
                                 control={"kind": "feedback"})
    frames = []
    obs_raw, _ = raw.reset(seed=5)
    ego = raw.unwrapped.vehicle
    own_step = ego.step

    def logged(dt):
        own_step(dt)
        frames.append(ego.position.copy())

    ego.step = logged
    obs, _ = wrapped.reset(seed=5)
    np.testing.assert_array_equal(obs, obs_raw)
    idle = env_idle_action(raw.unwrapped)
    for _ in range(2):
        obs_raw, reward_raw, *_ = raw.step(idle)
        obs, reward, *_ = wrapped.step(idle)
        np.testing.assert_array_equal(obs, obs_raw)
        assert reward == reward_raw
    assert wrapped.takeover is None
    raw.step(idle)
    wrapped.step(idle)
    start = wrapped.takeover.start
    # Taken over at the frame of the impact, from where the ego was then without the wrapper.
    assert wrapped.impact_time == pytest.approx(2.4)
    assert (start.x, -start.y) == pytest.approx(tuple(frames[11]), abs=1e-9)
    assert wrapped.unwrapped.vehicle.color == (230, 120, 0)


@pytest.mark.parametrize("env_id", list(CASES))
def test_gymnasium_env_checker_passes_on_wrapped_environments(env_id):
    env = wrap(env_id)
    check_env(env, skip_render_check=True)


def test_an_environment_with_several_egos_is_refused():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        base = gym.make("intersection-multi-agent-v0")
    with pytest.raises(ValueError, match="several controlled vehicles"):
        CollisionInjection(base)


@pytest.mark.parametrize(("keywords", "needle"), [
    ({"collision": {"vy0": "fast"}}, "collision.vy0"),
    ({"collision": {"tme": 5.0}}, "collision.tme: unknown key"),
    ({"duration": -1.0}, "duration"),
    ({"control": {"kind": "magic"}}, "control.kind"),
    ({"highway": {"lanes_count": 3}}, "highway.lanes_count"),
    ({"highway": {"simulation_frequency": 10}}, "highway.simulation_frequency"),
    # 5 Hz frames: 0.3 s is not a whole number of them.
    ({"collision": {"time": 0.3}}, "collision.time = 0.3: expected a whole number of frames"),
    # 1 Hz policy: the recovery must end on a policy step.
    ({"collision": {"time": 2.2}, "duration": 3.0}, "duration = 3.0"),
])
def test_bad_keywords_name_the_key(keywords, needle):
    base = gym.make("highway-fast-v0")
    with pytest.raises(InputError, match=needle.replace(".", r"\.")) as e:
        CollisionInjection(base, **keywords)
    assert "postcrash.highway.CollisionInjection" in str(e.value)


def test_a_given_substep_that_does_not_divide_the_frame_is_refused_naming_both():
    base = gym.make("roundabout-v0")  # 15 Hz: 1/15 s is not a whole number of 1 ms
    with pytest.raises(InputError, match="simulation_frequency = 15") as e:
        CollisionInjection(base, substep=0.001, collision={"time": 1.0})
    assert "substep = 0.001;" in str(e.value)
    assert "1/1200 s" in str(e.value)


@pytest.mark.parametrize("env_id", ["roundabout-v0", "racetrack-v0", "u-turn-v0",
                                    "intersection-v0"])
def test_with_no_substep_a_15_hz_environment_runs_at_one_that_fits(env_id):
    """The default sub-step: the longest of at most 1 ms that divides the 1/15 s frame, the
    0.01 s log interval and the 100 Hz control period: 1/1200 s; in the metrics."""
    config, time, vy0, wz0, duration, _, metrics = CASES[env_id]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        base = gym.make(env_id, config=config)
    assert base.unwrapped.config["simulation_frequency"] == 15
    env = CollisionInjection(base, duration=duration, metrics=metrics,
                             collision={"time": time, "vy0": vy0, "wz0": wz0},
                             control={"kind": "feedback"}, contacts={"enabled": False})
    run = episode(env, SEEDS.get(env_id, SEED))
    recovery = run["info"]["recovery"]
    assert run["truncated"] and recovery["status"] == "ok"
    assert env.takeover.t == pytest.approx(duration)
    substep = recovery["substep_s"]
    assert substep == env.scenario.substep == 1.0 / 1200.0
    assert substep <= 0.001 and round(1.0 / 15.0 / substep) * substep == pytest.approx(
        1.0 / 15.0, rel=1e-12)


def test_with_no_substep_a_10_hz_environment_keeps_1_ms_exactly():
    env = gym.make("postcrash/CollisionRecovery-v0")
    assert injection(env).scenario.substep == 0.001  # the float 0.001, bit for bit


def test_on_the_ring_the_heading_error_is_taken_from_the_cornering_attitude(runs):
    """On the 24 m ring at 8 m/s the body corners about 2.6° inside the lane's direction (the
    CG's steady sideslip): the trajectory shows it, the recovery's measure takes it off."""
    env = runs("roundabout-v0")["env"]
    trajectory = env.takeover.trajectory()
    late = trajectory["t"] >= 1.0
    assert np.median(trajectory["heading_error"][late]) < -math.radians(2.0)
    recovery = runs("roundabout-v0")["info"]["recovery"]
    assert abs(recovery["final_heading_error_rad"]) < math.radians(0.5)
    assert recovery["recovered"] is True


def _registered():
    import highway_env  # noqa: F401  (registers its environments)

    return sorted(k for k, spec in gym.registry.items() if "highway_env" in str(spec.entry_point))


def refused_for_a_missing_package(env_id: str, error: InputError) -> str:
    """The package an InputError of ``making.make`` names as missing; checked to be one that
    cannot be imported here."""
    message = str(error)
    assert message.startswith(f"test: highway.env = {env_id!r}: expected the package "), message
    package = message.split("'")[3]
    assert f"(pip install {package})" in message and f"{env_id} imports it" in message
    assert importlib.util.find_spec(package) is None, package
    return package


@pytest.mark.parametrize("env_id", _registered())
def test_every_registered_environment_runs_an_impact_to_its_end_or_is_refused(env_id):
    """All of highway-env's environments, whatever its release registers: one ego, the
    recovery runs to its end with finite metrics at the sub-step that fits the frame (parking's
    ego starts off the lanes: left_road); several egos: refused; one that needs a package of
    its own that is not installed (random-road-v0 without noise): refused, naming it."""
    try:
        base = making.make(env_id, "test")
    except InputError as e:
        refused_for_a_missing_package(env_id, e)
        return
    frequency = base.unwrapped.config["simulation_frequency"]
    keywords = dict(duration=2.0, collision={"time": 1.0, "vy0": 1.0},
                    control={"kind": "feedback"})
    if len(base.unwrapped.controlled_vehicles) > 1 or "multi-agent" in env_id:
        with pytest.raises(ValueError, match="several controlled vehicles"):
            CollisionInjection(base, **keywords)
        return
    env = CollisionInjection(base, **keywords)
    run = episode(env)
    recovery = run["info"]["recovery"]
    # random-road-v0's ego starts at rest: the kinematic model drives it (low_speed).
    at_rest = recovery["vx0_mps"] < env.scenario.model.min_speed
    assert recovery["status"] in ("ok", "left_road", "low_speed"), recovery["status"]
    assert recovery["status"] == "ok" or env_id.startswith("parking") or (
        at_rest and recovery["status"] == "low_speed")
    assert env.takeover.t == pytest.approx(2.0) or recovery["status"] == "left_road"
    for key, value in recovery.items():
        if isinstance(value, float):
            assert math.isfinite(value), key
    substep = recovery["substep_s"]
    assert substep <= 0.001
    assert round(1.0 / (frequency * substep)) * substep == pytest.approx(1.0 / frequency,
                                                                         rel=1e-12)


def test_random_road_runs_an_impact_to_its_end_where_noise_is_installed():
    """highway-env's random-road-v0 generates its road with the optional package noise: with
    it, an impact runs to the recovery's end; without it, postcrash refuses it naming noise.
    (Its ego starts at rest, a goal to reach ahead: the kinematic model drives it.)"""
    try:
        base = making.make("random-road-v0", "test")
    except InputError as e:
        assert refused_for_a_missing_package("random-road-v0", e) == "noise"
        return
    env = CollisionInjection(base, duration=2.0, collision={"time": 1.0, "vy0": 1.0},
                             control={"kind": "feedback"})
    run = episode(env)
    recovery = run["info"]["recovery"]
    assert run["truncated"] and not run["terminated"]
    assert env.takeover.t == pytest.approx(2.0)
    assert recovery["vx0_mps"] == 0.0 and recovery["status"] == "low_speed"
    assert recovery["substep_s"] == 1.0 / 1200.0  # 15 Hz
    for name, column in env.takeover.trajectory().items():
        assert np.isfinite(column).all(), name
    assert env.takeover.trajectory()["vy"][0] == pytest.approx(1.0)  # the impact's


def test_without_noise_random_road_is_refused_naming_it(monkeypatch):
    """noise made unimportable (None in sys.modules): making the environment is refused with
    InputError naming it, and so is the wrapper's reset of one made while it was there."""
    made = None
    if importlib.util.find_spec("noise") is not None:
        made = gym.make("random-road-v0")
    monkeypatch.setitem(sys.modules, "noise", None)
    with pytest.raises(InputError) as e:
        making.make("random-road-v0", "test")
    assert refused_for_a_missing_package("random-road-v0", e.value) == "noise"
    assert 'pip install "highway-env[random-road]"' in str(e.value)  # highway-env's own word
    if made is not None:
        env = CollisionInjection(made, collision={"time": 1.0})
        with pytest.raises(InputError, match=r"random-road-v0: expected the package 'noise' "
                                             r"installed \(pip install noise\)") as e:
            env.reset(seed=1)
        assert str(e.value).startswith("postcrash.highway.CollisionInjection: ")


def test_an_impact_after_the_environments_own_episode_is_refused_naming_the_last_time():
    # roundabout-v0's episode is 11 s (15 Hz frames, a 1 Hz policy): with 20 s of recovery
    # the impact can be at 10 s at most, the recovery ending on a policy step.
    with pytest.raises(InputError, match=r"collision.time = 11: expected an impact inside "
                                         r"roundabout-v0's episode \(11 s, its config's "
                                         r"duration\): at most 10 s"):
        CollisionInjection(gym.make("roundabout-v0"), collision={"time": 11.0})
    assert CollisionInjection(gym.make("roundabout-v0"), collision={"time": 10.0})
    # two-way-v0 never ends its episode: any impact time is one it reaches.
    assert CollisionInjection(gym.make("two-way-v0"), collision={"time": 1000.0})


def test_an_ego_crashed_before_the_impact_is_not_scored():
    env = CollisionInjection(gym.make("highway-fast-v0"), collision={"time": 1.0, "vy0": 1.0},
                             control={"kind": "feedback"}, duration=2.0)
    env.reset(seed=1)
    env.unwrapped.vehicle.crashed = True  # as highway-env marks an ego its traffic ran into
    while True:
        _, _, terminated, truncated, info = env.step(env_idle_action(env.unwrapped))
        if terminated or truncated:
            break
    recovery = info["recovery"]
    assert recovery["env_crash_s"] == 0.0 and recovery["recovered"] is None
    assert "crashed into its traffic at 0.00 s, 1.00 s before it" in recovery["recovered_reason"]
    assert recovery["vx0_mps"] < env.unwrapped.config["reward_speed_range"][0]
