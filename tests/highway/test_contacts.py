"""Every contact in highway-env is an impact too (DESIGN §3.9): the ego of highway_case1,
left without control after the paper's Case 1 impact, runs into a car of the traffic; the car
is taken over at the contact and driven by postcrash (highway-env would freeze it)."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.geometry import corners, penetration
from postcrash.highway.run import idle_action, make_env
from postcrash.highway.vehicles import pose
from postcrash.scenario import load_scenario
from postcrash.scene import check, momentum

from ..conftest import SCENARIOS, run_cli


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "out"
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", out, "--set", "control.kind=none")
    assert r.returncode == 0, r.stderr
    return out, json.loads((out / "metrics.json").read_text())


def test_the_contact_is_an_impact_and_the_car_struck_is_taken_over(case1):
    out, m = case1
    assert m["secondary_impacts"] >= 1 and m["secondary_collisions"] >= 1
    rows = pq.read_table(out / "collisions.parquet").to_pylist()
    assert len(rows) == m["impacts"]
    first = rows[0]
    other = first["vehicle_b"] if first["vehicle_a"] == "vehicle_0" else first["vehicle_a"]
    assert "vehicle_0" in (first["vehicle_a"], first["vehicle_b"])
    assert first["closing_speed_mps"] > 1.0 and check(first) <= 1e-9
    total = first["a_mass_kg"] + first["b_mass_kg"]
    for before, after in list(zip(momentum(first), momentum(first, after=True), strict=True))[:2]:
        assert abs(after - before) <= 1e-9 * total * max(1.0, abs(before) / total)
    # The struck car is postcrash's from its contact: it moves on, it is not frozen.
    (struck,) = m["vehicles"]
    assert struck["vehicle_id"] == other and struck["impact_time_s"] == pytest.approx(
        first["time_s"])
    tr = pq.read_table(out / f"trajectory_{other}.parquet").to_pydict()
    moved = np.hypot(tr["x"][-1] - tr["x"][0], tr["y"][-1] - tr["y"][0])
    assert moved > 10.0 and tr["vx"][0] > 0.0
    assert m["max_penetration_m"] <= 0.15


def test_without_contacts_the_vehicles_pass_through_as_before(tmp_path):
    r = run_cli("run", SCENARIOS / "highway_case1.toml", "-o", tmp_path / "out", "--set",
                "control.kind=none", "--set", "contacts.enabled=false")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "impacts" not in m and m["secondary_collisions"] >= 1
    assert not (tmp_path / "out" / "collisions.parquet").exists()


def test_a_wreck_is_held_as_a_static_obstacle_the_traffic_queues_behind():
    """A car struck, not drivable at the end of its recovery, is held where it came to rest
    (DESIGN §3.9): highway-env's traffic behind it in its lane stops or changes lanes round it;
    nobody drives through it. The episode is stepped on past its end, as a user's loop may."""
    # Seed 11, 30 policy steps: a car is left on the road with traffic behind it in its lane,
    # some of which queues and some changes lanes. Which seed does both moves with the
    # feedback: seed 5 did in 20 steps until its wheel brakes turned the sliding tyres
    # against the slide, seed 8 until they slowed a spin for its next time round, seed 15
    # until its ESC followed the steering (of seeds 1-20 at 30 steps, only 11 and 18 now have
    # both; on 15 a car behind the wreck in its lane is still moving at the end).
    scenario = load_scenario(SCENARIOS / "highway_multi_event.toml",
                             ["duration=3.0", "highway.seed=11"])
    env = make_env(scenario)
    np.random.seed(11)
    env.reset(seed=11)
    road = env.unwrapped.road
    held, behind, deepest = None, {}, 0.0
    for _ in range(30):
        env.step(idle_action(env))
        wrecks = [s.vehicle for s in env.struck.values() if s.outcome == "stopped_on_road"]
        if not wrecks:
            continue
        wreck = wrecks[0]
        if held is None:
            held = (wreck.position.copy(), wreck.heading, wreck.lane_index)
        assert np.array_equal(wreck.position, held[0]) and wreck.heading == held[1]
        assert wreck.speed == 0.0
        for v in road.vehicles:
            if v is wreck:
                continue
            touch = penetration(corners(*pose(v)), corners(*pose(wreck)))
            deepest = max(deepest, touch[0] if touch else 0.0)
            gap = held[0][0] - v.position[0]
            if 0.0 < gap < 60.0 and v.lane_index == held[2]:
                behind.setdefault(id(v), v)
    assert held is not None, "no car struck came to rest on the road"
    assert behind, "no traffic came up behind the wreck in its lane"
    for v in behind.values():  # stopped behind it in its lane, or gone past in another
        queued = v.lane_index == held[2] and v.position[0] < held[0][0] and abs(v.speed) < 0.5
        passed = v.lane_index != held[2]
        assert queued or passed, (v.lane_index, v.position, v.speed)
    assert any(v.lane_index == held[2] for v in behind.values())  # a queue
    assert any(v.lane_index != held[2] for v in behind.values())  # a lane change round it
    assert deepest <= 0.15
