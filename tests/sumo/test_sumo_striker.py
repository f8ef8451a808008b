"""A striker from the next lane in SUMO (DESIGN §3.7): placed in contact, both vehicles driven
by the model, the traffic reacting to both, the impact the model backend's."""

import json
import math

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from postcrash.runner import model_start
from postcrash.scenario import load_scenario, validate
from postcrash.sumo.frames import to_sumo

from ..conftest import SCENARIOS, run_cli

SCENARIO = SCENARIOS / "sumo_side_impact.toml"
IMPACT, STEP, STRIKER = 140.0, 0.1, "car_r.41"


@pytest.fixture(scope="module")
def side_impact(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("side")
    for name, sets in (("A", []), ("B", ["--set", "collision.enabled=false"])):
        r = run_cli("run", SCENARIO, "-o", tmp / name, *sets)
        assert r.returncode == 0, r.stderr
    return tmp / "A", tmp / "B"


def by_time(folder, vid):
    table = pq.read_table(folder / "fcd.parquet")
    rows = table.filter(pc.equal(table["vehicle_id"], vid)).to_pydict()
    return {round(t, 3): (x, y, a, s) for t, x, y, a, s in zip(
        rows["timestep_time"], rows["vehicle_x"], rows["vehicle_y"], rows["vehicle_angle"],
        rows["vehicle_speed"], strict=True)}


def test_the_impact_record_and_both_vehicles_metrics_are_written(side_impact):
    a, _ = side_impact
    m = json.loads((a / "metrics.json").read_text())
    record, striker = m["impact"], m["striker"]
    # The striker's front left corner hits the ego's right side at its CG, at 20°: the ego
    # is thrown to the left, spinning, and leaves the road (feedback without wheel brakes).
    assert m["status"] in ("ok", "left_road")
    assert 45.0 < record["pdof_deg"] < 90.0  # from the right and ahead
    assert record["delta_v_mps"] > 1.0 and record["energy_loss_j"] > 0.0
    assert record["vy0"] > 0.0  # pushed to the left
    assert striker["vehicle"] == STRIKER and striker["impact_time_s"] == IMPACT
    # The striker's model starts from its velocity after the impact, in its own frame.
    h = math.radians(20.0)
    vx, vy = record["striker_vx_mps"], record["striker_vy_mps"]
    assert striker["vx0_mps"] == pytest.approx(vx * math.cos(h) + vy * math.sin(h))
    for value in [*record.values(), *m.values(), *striker.values()]:
        if isinstance(value, float):
            assert math.isfinite(value)
    assert (a / f"trajectory_{STRIKER}.parquet").exists()


def test_both_vehicles_move_as_the_model_says(side_impact):
    a, _ = side_impact
    for vid, trajectory, first in (("ego", "trajectory.parquet", 0),
                                   (STRIKER, f"trajectory_{STRIKER}.parquet", 1)):
        tr = pq.read_table(a / trajectory).to_pydict()
        t = np.asarray(tr["t"])
        fcd = by_time(a, vid)
        checked = 0
        # The striker is placed in contact at the impact: SUMO shows it there from the next
        # step (the pose at 0 is the model's start, SUMO's row at the impact its own).
        for k in range(first, round(t[-1] / STEP) + 1):
            label = round(IMPACT + k * STEP, 3)
            if label not in fcd:
                break  # it left the network
            i = int(np.argmin(np.abs(t - k * STEP)))
            xf, yf, angle = to_sumo(tr["x"][i], tr["y"][i], tr["psi"][i], 2.25)
            x, y, ang, _ = fcd[label]
            assert math.hypot(x - xf, y - yf) < 1e-6, (vid, k)
            assert abs((ang - angle + 180.0) % 360.0 - 180.0) < 1e-3, (vid, k)
            checked += 1
        assert checked >= 10, vid


def test_the_striker_is_placed_in_contact_with_the_ego_s_face(side_impact):
    a, _ = side_impact
    ego = pq.read_table(a / "trajectory.parquet").to_pydict()
    striker = pq.read_table(a / f"trajectory_{STRIKER}.parquet").to_pydict()
    x, y, psi = ego["x"][0], ego["y"][0], ego["psi"][0]
    sx, sy, spsi = striker["x"][0], striker["y"][0], striker["psi"][0]
    # Its leading (front left) corner at the middle of the ego's right side, heading 20° left
    # of the ego's: the bodies touch, neither inside the other.
    front = np.array([sx + 2.25 * math.cos(spsi) - 0.9 * math.sin(spsi),
                      sy + 2.25 * math.sin(spsi) + 0.9 * math.cos(spsi)])
    right_middle = np.array([x + 0.9 * math.sin(psi), y - 0.9 * math.cos(psi)])
    assert np.linalg.norm(front - right_middle) < 1e-9
    assert spsi - psi == pytest.approx(math.radians(20.0))


def test_the_traffic_reacts_to_both(side_impact):
    a, b = side_impact
    m = json.loads((a / "metrics.json").read_text())
    # Behind the striker a car brakes hard (SUMO's emergency braking).
    assert m["striker"]["max_neighbour_decel_mps2"] > 4.5
    changed = set()
    for vid in ("car_r.42", "car_m.52", "car_l.61"):
        hit, calm = by_time(a, vid), by_time(b, vid)
        after = [t for t in hit if t > IMPACT + 1e-9 and t in calm]
        if any(hit[t] != calm[t] for t in after):
            changed.add(vid)
    assert "car_r.42" in changed, changed  # the striker's follower


def test_the_same_impact_gives_the_model_backend_s_start(side_impact):
    a, _ = side_impact
    m = json.loads((a / "metrics.json").read_text())
    record = m["impact"]
    ego_speed = by_time(a, "ego")[IMPACT][3]  # SUMO's, just before the impact
    scenario = load_scenario(SCENARIO)
    striker = scenario.collision.striker.model_dump(exclude={"vehicle", "control"})
    model = validate({"collision": {"vx0": ego_speed, "striker": {
        **striker, "mass": record["striker_mass_kg"], "speed": record["striker_speed_mps"]}},
        "model": {"tyres": "fiala"}}, "model")
    start = model_start(model)
    assert start.vx == pytest.approx(record["vx0"], rel=1e-9)
    assert start.vy == pytest.approx(record["vy0"], rel=1e-9)
    assert start.wz == pytest.approx(record["wz0"], rel=1e-9)


@pytest.mark.parametrize(("sets", "needle"), [
    (["collision.striker.vehicle=nobody"],
     "collision.striker.vehicle = 'nobody': expected a vehicle driving at 140 s"),
    (["collision.striker.heading_deg=-20.0"], "collision.striker: the striker does not "
                                              "approach the ego at the contact point"),
    (["collision.vy0=2.0"], "collision.vy0 = 2.0 beside collision.striker: expected either"),
])
def test_a_bad_striker_exits_2(tmp_path, sets, needle):
    args = [a for s in sets for a in ("--set", s)]
    # Up to 1 s after the impact, where the checks are made: a window cut short, asked for.
    r = run_cli("run", SCENARIO, "-o", tmp_path / "out", "--set", "sumo.end=141",
                "--set", "metrics.allow_truncated=true", *args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()
