"""Strikers in highway-env (DESIGN §3.7), real highway-env throughout: a virtual striker's impact
is the one ``impact.solve`` gives for the ego's motion; a striker vehicle of the road is placed in
contact, driven by its own takeover, brakes, conserves momentum with the ego, and the traffic
reacts; missing and receding strikers are refused."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

from postcrash import impact
from postcrash.errors import InputError
from postcrash.geometry import corners, penetration
from postcrash.highway import CollisionInjection
from postcrash.highway.frames import from_highway, to_highway
from postcrash.highway.injection import env_idle_action
from postcrash.scenario import StrikerSection
from postcrash.vehicle import PRESETS

from ..conftest import SCENARIOS, run_cli

# A small fast highway, a frame a policy step: every frame is seen. The ego drives in lane 1 at
# 25 m/s, faster than the traffic highway-env places ahead of it.
CONFIG = {"vehicles_count": 8, "simulation_frequency": 10, "policy_frequency": 10,
          "lanes_count": 3, "initial_lane_id": 1, "duration": 40}
SEED = 2
IMPACT_S = 2.0
# With seed 4 at 5 s the ego has passed some of the traffic: the nearest car on its left, and
# followers behind it that must react.
LEFT_SEED = 4
LEFT_S = 5.0
EGO = PRESETS["paper"]
LEFT = {"vehicle": "left", "heading_deg": -20.0, "face": "left", "offset_m": 1.0}


def wrap(collision, duration=2.0, config=None, **keywords):
    base = gym.make("highway-fast-v0", config={**CONFIG, **(config or {})})
    return CollisionInjection(base, duration=duration, collision=collision,
                              control={"kind": "feedback"}, **keywords)


def episode(env, seed=SEED, arrange=None):
    """Run with the idle action, a frame a step; every frame the highway-env poses of the ego
    and of the vehicles postcrash drives, and the takeovers' states."""
    np.random.seed(seed)
    env.reset(seed=seed)
    if arrange is not None:
        arrange(env.unwrapped)
    ego = env.unwrapped.vehicle
    others = [v for v in env.unwrapped.road.vehicles if v is not ego]
    action = env_idle_action(env.unwrapped)
    frames = []
    while True:
        before = {"ego": (*ego.position, ego.heading, ego.speed)}
        _, _, terminated, truncated, info = env.step(action)
        frame = {"before": before, "positions": [v.position.copy() for v in others],
                 "accelerations": [float(v.action.get("acceleration", 0.0)) for v in others]}
        for name, takeover, vehicle in driven(env):
            frame[name] = ((*vehicle.position, vehicle.heading, vehicle.speed),
                           takeover.state)
        frames.append(frame)
        if terminated or truncated:
            return {"info": info, "frames": frames, "env": env, "others": others}


def driven(env):
    """(name, takeover, vehicle) of what postcrash drives."""
    out = []
    if env.takeover is not None:
        out.append(("ego", env.takeover, env.unwrapped.vehicle))
    if env.striker is not None:
        out.append(("striker", env.striker.takeover, env.striker.vehicle))
    return out


def impact_frame(run):
    return next(i for i, f in enumerate(run["frames"]) if "ego" in f)


def finite(record):
    for key, value in record.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert math.isfinite(value), key


def place_behind(speed):
    """A vehicle of the road in the ego's lane 20 m behind it (highway-env places its traffic
    ahead of the ego)."""
    def arrange(base):
        ego, follower = base.vehicle, base.road.vehicles[1]
        lane = base.road.network.get_lane(ego.lane_index)
        s, _ = lane.local_coordinates(ego.position)
        follower.position = np.array(lane.position(s - 20.0, 0.0))
        follower.heading = lane.heading_at(s - 20.0)
        follower.speed = follower.target_speed = speed
        follower.on_state_update()
        follower.target_lane_index = follower.lane_index
        follower.enable_lane_change = False
    return arrange


def assert_momentum(recovery, heading_deg):
    """The ego's and the striker's linear momentum after the impact (the record) equals theirs
    before it, in the ego's frame at the impact."""
    rec, striker = recovery["impact"], recovery["striker"]
    m_a, m_b = EGO.m, striker["mass_kg"]
    h = math.radians(heading_deg)
    before = (m_a * np.array([recovery["speed_before_impact_mps"], 0.0])
              + m_b * striker["speed_before_impact_mps"] * np.array([math.cos(h), math.sin(h)]))
    after = (m_a * np.array([rec["vx0"], rec["vy0"]])
             + m_b * np.array([rec["striker_vx_mps"], rec["striker_vy_mps"]]))
    assert np.linalg.norm(after - before) <= 1e-9 * np.linalg.norm(before)


# --- a virtual striker ----------------------------------------------------------------------

def test_a_virtual_striker_starts_the_ego_where_the_impact_solution_has_it():
    section = {"mass": 1500.0, "speed": 8.0, "heading_deg": -90.0, "face": "left",
               "offset_m": -1.0}
    run = episode(wrap({"time": IMPACT_S, "striker": section}, duration=3.0))
    env, recovery = run["env"], run["info"]["recovery"]
    first = run["frames"][impact_frame(run)]
    speed_before = first["before"]["ego"][3]
    ego = env.unwrapped.vehicle
    # The same inputs straight to the solver: the ego's speed just before the impact, no slip,
    # its mass and iz from the scenario's vehicle, its size from highway-env's.
    where = impact.contact("left", -1.0, ego.LENGTH, ego.WIDTH)
    s = StrikerSection(**section)
    expected = impact.solve(
        impact.Body(EGO.m, EGO.iz, 0.0, 0.0, speed_before, 0.0, 0.0),
        impact.striker_body(where, 1500.0, 1500.0 * (4.5**2 + 1.8**2) / 12.0, 4.5, 8.0,
                            -90.0, 0.0), where, s.restitution, s.contact_friction)
    start = env.takeover.start
    assert abs(start.vx - expected.ego.vx) < 1e-9
    assert abs(start.vy - expected.ego.vy) < 1e-9
    assert abs(start.wz - expected.ego.wz) < 1e-9
    # Pushed to the right, and (hit behind the CG) turned to the left.
    assert expected.ego.vy < -1.0 and expected.ego.wz > 0.1
    assert recovery["impact"] == expected.record()
    assert recovery["recovered"] and recovery["secondary_collisions"] == 0
    assert "striker" not in recovery
    finite(recovery)


# --- a striker vehicle on the left ----------------------------------------------------------

@pytest.fixture(scope="module")
def left():
    return episode(wrap({"time": LEFT_S, "striker": LEFT}), seed=LEFT_SEED)


@pytest.fixture(scope="module")
def baseline():
    return episode(wrap({"time": LEFT_S, "striker": LEFT, "enabled": False}), seed=LEFT_SEED)


def test_the_striker_is_placed_with_its_leading_corner_at_the_contact_point(left):
    env = left["env"]
    ego_row = {k: v[0] for k, v in env.takeover.trajectory().items()}
    striker_row = {k: v[0] for k, v in env.striker.takeover.trajectory().items()}
    # The ego's pose at the impact is its highway-env pose at the end of the frame before.
    x, y, psi = from_highway(*left["frames"][impact_frame(left)]["before"]["ego"][:3])
    assert np.allclose([ego_row["x"], ego_row["y"], ego_row["psi"]], [x, y, psi], atol=1e-9)
    length, width = env.striker.vehicle.LENGTH, env.striker.vehicle.WIDTH
    ego = env.unwrapped.vehicle
    p_body = np.array([1.0, 0.5 * ego.WIDTH])  # the left face, 1 m ahead of the CG
    rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    contact = np.array([x, y]) + rot @ p_body
    bpsi = striker_row["psi"]
    # Swerving into the ego's left side at 20°, its front right corner is the first to touch.
    corner = (np.array([striker_row["x"], striker_row["y"]])
              + 0.5 * length * np.array([math.cos(bpsi), math.sin(bpsi)])
              - 0.5 * width * np.array([-math.sin(bpsi), math.cos(bpsi)]))
    assert np.linalg.norm(corner - contact) < 1e-6
    assert abs(bpsi - (psi + math.radians(-20.0))) < 1e-12
    # The bodies touch, neither inside the other.
    found = penetration(corners(x, y, psi, ego.LENGTH, ego.WIDTH),
                        corners(striker_row["x"], striker_row["y"], bpsi, length, width))
    assert found is None or found[0] < 1e-6
    recovery = left["info"]["recovery"]
    # The impact is neither's secondary collision (the striker, deflected, may touch another).
    road = env.unwrapped.road
    striker_id = f"vehicle_{road.vehicles.index(env.striker.vehicle)}"
    ego_id = f"vehicle_{road.vehicles.index(env.unwrapped.vehicle)}"
    assert striker_id not in {e["vehicle"] for e in recovery["secondary_collision_events"]}
    assert ego_id not in {e["vehicle"] for e in recovery["striker"]["secondary_collision_events"]}


def test_both_vehicles_are_where_their_takeovers_put_them_every_frame(left):
    frames = left["frames"][impact_frame(left):]
    assert len(frames) == 20
    for frame in frames:
        for name in ("ego", "striker"):
            (hx, hy, heading, speed), st = frame[name]
            assert np.allclose((hx, hy, heading), to_highway(st.x, st.y, st.psi), atol=1e-12)
            assert speed == st.vx
    # And they move: neither is frozen by highway-env's crash handling.
    (x0, *_), _ = frames[0]["striker"]
    (x1, *_), _ = frames[-1]["striker"]
    assert x1 - x0 > 10.0


def test_the_striker_brakes_under_its_own_control(left):
    recovery = left["info"]["recovery"]
    striker = recovery["striker"]
    tr = left["env"].striker.takeover.trajectory()
    vx = tr["vx"]
    speed = np.hypot(vx, tr["vy"])
    assert striker["vehicle"] == "left" and striker["lane_at_impact"][2] == 0
    assert left["env"].striker.takeover.control.kind == "brake"
    assert vx[-1] < vx[0] - 8.0  # 6 m/s² for 2 s
    # It slows throughout (ESC's yaw moment may turn some of its sideways speed into vx).
    assert np.all(np.diff(speed) <= 1e-9)
    assert striker["speed_before_impact_mps"] > 10.0
    finite(striker)
    finite(recovery)


def test_the_traffic_reacts_to_the_striker_impact(left, baseline):
    """The striker, postcrash's from the impact, drives elsewhere than without it; and with
    contacts off (the impact's bodies passing through each other as they swing round, as
    before contacts were resolved) the ego's wider excursion makes a car behind brake.
    Resolved, the two slide on each other through the crash pulse, the ego keeps its lane,
    and in these 2 s no other car comes near enough to react."""
    assert "recovery" not in baseline["info"]
    striker = left["env"].striker.vehicle
    index = next(i for i, v in enumerate(left["others"]) if v is striker)
    pairs = list(zip(left["frames"], baseline["frames"], strict=True))
    moved = max(np.linalg.norm(a["positions"][index] - b["positions"][index]) for a, b in pairs)
    assert moved > 10.0
    ghosts = episode(wrap({"time": LEFT_S, "striker": LEFT}, contacts={"enabled": False}),
                     seed=LEFT_SEED)
    keep = [i for i, v in enumerate(ghosts["others"]) if v is not ghosts["env"].striker.vehicle]
    pairs = list(zip(ghosts["frames"], baseline["frames"], strict=True))
    braked = max(b["accelerations"][i] - a["accelerations"][i] for a, b in pairs for i in keep)
    assert braked > 2.0, braked


def test_the_impact_conserves_linear_momentum(left):
    assert_momentum(left["info"]["recovery"], LEFT["heading_deg"])


# --- behind ---------------------------------------------------------------------------------

def test_a_striker_behind_hits_the_ego_s_rear():
    section = {"vehicle": "behind", "face": "rear", "heading_deg": 0.0, "speed": 35.0}
    run = episode(wrap({"time": 1.0, "striker": section}, duration=1.0),
                  arrange=place_behind(30.0))
    recovery, env = run["info"]["recovery"], run["env"]
    rec = recovery["impact"]
    assert rec["vx0"] > recovery["speed_before_impact_mps"]  # pushed forward
    assert rec["striker_vx_mps"] < 35.0
    assert abs(rec["vy0"]) < 1e-9 and abs(rec["wz0"]) < 1e-9  # central: straight on
    assert recovery["striker"]["vehicle"] == "behind"
    ego_row = {k: v[0] for k, v in env.takeover.trajectory().items()}
    striker_row = {k: v[0] for k, v in env.striker.takeover.trajectory().items()}
    # Bumper to bumper: the striker's CG a length behind the ego's.
    gap = ego_row["x"] - striker_row["x"]
    assert abs(gap - 0.5 * (env.unwrapped.vehicle.LENGTH + env.striker.vehicle.LENGTH)) < 1e-6
    assert_momentum(recovery, 0.0)
    finite(recovery["striker"])


# --- refused --------------------------------------------------------------------------------

@pytest.mark.parametrize("where, config, needle", [
    ("behind", {}, "collision.striker.vehicle = 'behind': no vehicle behind the ego at 1 s"),
    ("left", {"initial_lane_id": 0},
     "collision.striker.vehicle = 'left': no vehicle on the ego's left at 1 s"),
])
def test_no_vehicle_in_the_striker_position_is_refused(where, config, needle):
    env = wrap({"time": 1.0, "striker": {"vehicle": where}}, config=config)
    with pytest.raises(InputError, match=needle):
        episode(env)


@pytest.mark.parametrize("striker", [
    # Moving away from the ego's left side, virtual and a vehicle of the road.
    {"speed": 10.0, "heading_deg": 90.0, "face": "left"},
    {"vehicle": "left", "heading_deg": 20.0, "face": "left"},
])
def test_a_striker_that_does_not_approach_is_refused(striker):
    env = wrap({"time": 1.0, "striker": striker})
    with pytest.raises(InputError, match=r"collision\.striker: .*approaches the ego"):
        episode(env)


def test_an_unknown_striker_position_is_refused():
    with pytest.raises(InputError, match=r"collision\.striker\.vehicle = 'front'"):
        wrap({"time": 1.0, "striker": {"vehicle": "front"}})


def test_the_striker_scenario_runs_from_the_command_line(tmp_path):
    r = run_cli("run", SCENARIOS / "highway_striker.toml", "-o", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["secondary_collisions"] == 0
    assert metrics["impact"]["vy0"] < -0.5  # pushed to the right
    assert metrics["speed_before_impact_mps"] == pytest.approx(30.0, abs=0.05)
    striker = metrics["striker"]
    assert striker["vehicle"] == "left" and striker["secondary_collisions"] == 0
    assert striker["min_speed_mps"] < 0.2 * striker["speed_before_impact_mps"]  # it braked
