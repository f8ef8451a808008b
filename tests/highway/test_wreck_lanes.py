"""A wreck is seen in every lane it covers (DESIGN §3.9): a car at rest turned across the road
blocks each lane its body reaches, and highway-env's traffic in each brakes for it or changes
lanes; and ``postcrash run`` steps on until every driven vehicle's window has ended."""

import math

import gymnasium
import numpy as np
import pytest
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle

from postcrash.highway import vehicles
from postcrash.highway.lanes import covers
from postcrash.highway.run import idle_action, make_env, run_episode
from postcrash.scenario import load_scenario

from ..conftest import SCENARIOS

# highway_case1's road (three 4 m lanes at y = 0, 4, 8), the ego in the right lane at 15 m/s
# with no impact to speak of; a car of the middle lane laid at rest at 90°, its centre 0.7 m
# from the marking with the left lane: its body reaches 1.2 m into the left lane, and
# highway-env's own test (its centre within the half-width plus 1 m) does not see it there.
SCENE = ["collision.time=0.1", "collision.vy0=0.0", "highway.initial_lane_id=2",
         "highway.ego_speed=15.0", "duration=19.9", "control.kind=brake"]
WRECK_Y, WRECK_HEADING = 3.3, math.pi / 2


@pytest.fixture(autouse=True)
def highway_idm(monkeypatch):
    """IDM as highway-env defines it: intersection-v0's reset sets IDMVehicle's jam distance
    and comfort accelerations for the whole process (highway-env 1.12), and an earlier test
    may have run one."""
    monkeypatch.setattr(IDMVehicle, "DISTANCE_WANTED", 5.0 + ControlledVehicle.LENGTH)
    monkeypatch.setattr(IDMVehicle, "COMFORT_ACC_MAX", 3.0)
    monkeypatch.setattr(IDMVehicle, "COMFORT_ACC_MIN", -5.0)


def test_a_turned_car_covers_the_lanes_its_body_reaches():
    env = gymnasium.make("highway-fast-v0", config={"lanes_count": 3})
    env.reset(seed=1)
    road = env.unwrapped.road
    car = road.vehicles[1]
    lanes = [road.network.get_lane(("0", "1", i)) for i in range(3)]
    car.position, car.heading = np.array([car.position[0], WRECK_Y]), WRECK_HEADING
    assert [covers(lane, car.polygon()[:-1]) for lane in lanes] == [True, True, False]
    assert not lanes[0].on_lane(car.position, margin=1)  # highway-env's own answer
    # An upright car covers the lanes highway-env's own test puts it on.
    car.heading = 0.0
    for y in np.linspace(-5.95, 11.95, 241):
        car.position = np.array([car.position[0], y])
        for lane in lanes:
            assert covers(lane, car.polygon()[:-1]) == lane.on_lane(car.position, margin=1), y
    env.close()


def _wreck_scene():
    """The scene: the wreck laid after the first policy step, 18 s of traffic; the wreck's x,
    the vehicles behind it in the lanes it covers (their lane, x, speed at the end) and the
    run's impacts."""
    env = make_env(load_scenario(SCENARIOS / "highway_case1.toml", SCENE))
    env.reset(seed=7)
    env.step(idle_action(env))
    road = env.unwrapped.road
    wreck = road.vehicles[16]  # the middle lane's, with traffic behind it in both lanes
    x = float(wreck.position[0])
    env.host.lay_wreck(wreck, x, WRECK_Y, WRECK_HEADING)
    behind = [v for v in road.vehicles if v is not wreck and v.lane_index[2] in (0, 1)
              and v.position[0] < x]
    for _ in range(18):
        env.step(idle_action(env))
    ends = [(v.lane_index[2], float(v.position[0]), float(v.speed)) for v in behind]
    collisions, name = env.collisions(), env.host._name(wreck)
    env.close()
    return x, ends, collisions, name


def test_the_traffic_of_both_lanes_stops_or_changes_lanes_before_the_wreck():
    x, ends, collisions, name = _wreck_scene()
    assert not [r for r in collisions if name in (r["vehicle_a"], r["vehicle_b"])]
    queued = {lane for lane, xv, speed in ends if lane in (0, 1) and xv < x - 3.0
              and abs(speed) < 0.5}
    assert queued == {0, 1}  # a queue in each lane it covers
    for lane, xv, speed in ends:  # stopped behind it, or gone round it in the free lane
        assert (lane in (0, 1) and xv < x - 3.0 and abs(speed) < 0.5) or lane == 2, \
            (lane, xv - x, speed)
    assert all("wreck_in_sight_s" in r and r["wreck_in_sight_s"] is None for r in collisions)


def test_without_the_lanes_it_covers_the_left_lane_drives_into_it(monkeypatch):
    """highway-env's own lane test alone: a car of the left lane, the wreck ahead of it in
    its lane for seconds, strikes it (what the covering prevents)."""
    monkeypatch.setattr(vehicles, "with_covering", lambda lane, vehicle, found, covering: found)
    x, ends, collisions, name = _wreck_scene()
    on_wreck = [r for r in collisions if r["wreck_in_sight_s"] is not None]
    assert on_wreck and all(name in (r["vehicle_a"], r["vehicle_b"]) for r in on_wreck)
    assert max(r["wreck_in_sight_s"] for r in on_wreck) >= 2.0
    assert all(r["wreck_in_sight_s"] is None for r in collisions if r not in on_wreck)


def test_postcrash_run_steps_on_until_every_window_has_ended():
    """highway_multi_event: cars struck after the ego's impact are driven to the end of their
    windows; the ego's own record is the one its episode ended with before."""
    scenario = load_scenario(SCENARIOS / "highway_multi_event.toml")
    env = make_env(scenario)
    info = run_episode(env, scenario.highway.seed)
    end_s = env.unwrapped.time
    windows = [v["impact_time_s"] + scenario.duration for v in info["recovery"]["vehicles"]]
    env.close()
    assert max(windows) > scenario.collision.time + scenario.duration  # beyond the ego's
    assert max(windows) <= end_s < max(windows) + 1.0  # to the policy step after the last
    # The ego's episode alone: the same wrapper, not stepping on.
    alone = make_env(scenario)
    alone.step_on = False
    own = run_episode(alone, scenario.highway.seed)["recovery"]
    assert alone.unwrapped.time == scenario.collision.time + scenario.duration
    alone.close()
    run_level = {"striker", "vehicle", "impacts", "secondary_impacts", "impulses",
                 "vehicles_involved", "max_delta_v_mps", "secondary_max_delta_v_mps",
                 "expected_mais3_occupants", "peak_impact_accel_g", "max_penetration_m",
                 "collisions", "vehicles", "secondary_collisions"}
    ego = {k: v for k, v in info["recovery"].items() if k not in run_level}
    assert ego == {k: v for k, v in own.items() if k not in run_level}


def test_the_environments_duration_caps_the_stepping_on():
    cap_s = 15.0
    scenario = load_scenario(SCENARIOS / "highway_multi_event.toml",
                             [f"highway.config={{duration={cap_s}}}"])
    env = make_env(scenario)
    info = run_episode(env, scenario.highway.seed)
    assert env.unwrapped.time == cap_s
    assert any(v["impact_time_s"] + scenario.duration > cap_s
               for v in info["recovery"]["vehicles"])
    env.close()
