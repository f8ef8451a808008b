"""Every contact in SUMO is an impact (DESIGN §3.9), on scenarios/sumo_pileup.toml: a chain
reaction resolved impact by impact, the cars struck taken over, wrecks left on the road and the
traffic queueing behind and changing lanes around them."""

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from postcrash.geometry import corners, penetration
from postcrash.scene import check, momentum
from postcrash.sumo.frames import from_sumo, to_sumo

from ..conftest import SCENARIOS, run_cli

STEP = 0.1
SIZES = {"car": (4.5, 1.8), "ego_car": (4.5, 1.8), "truck": (12.0, 2.5)}  # the routes' vTypes
END = 200.0
IMPACT = 140.0


@pytest.fixture(scope="module")
def pileup(tmp_path_factory):
    out = tmp_path_factory.mktemp("pileup") / "out"
    r = run_cli("run", SCENARIOS / "sumo_pileup.toml", "-o", out)
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    fcd = pq.read_table(out / "fcd.parquet").to_pandas()
    return out, metrics, fcd, r.stdout


def postcrash_vehicles(metrics):
    """Every vehicle postcrash drove: (id, its record)."""
    runs = [(metrics["vehicle"], metrics), (metrics["striker"]["vehicle"], metrics["striker"])]
    return runs + [(v["vehicle"], v) for v in metrics["vehicles"]]


def test_a_chain_of_impacts_each_resolved_and_recorded(pileup):
    out, metrics, _, stdout = pileup
    rows = pq.read_table(out / "collisions.parquet").to_pylist()
    assert len(rows) == metrics["impacts"] >= 3 and metrics["vehicles_involved"] >= 3
    assert rows[0]["impact"] == "primary" and rows[0]["vehicle_b"] == "car_r.41"
    assert all(r["impact"] == "secondary" for r in rows[1:])
    # A chain: each secondary impact involves a vehicle struck before it.
    involved = {rows[0]["vehicle_a"], rows[0]["vehicle_b"]}
    for r in rows[1:]:
        assert involved & {r["vehicle_a"], r["vehicle_b"]}, r
        involved |= {r["vehicle_a"], r["vehicle_b"]}
    for r in rows:
        assert check(r) <= 1e-9  # impact.solve on the states the record gives
        ma, mb = r["a_mass_kg"], r["b_mass_kg"]
        for before, after in list(zip(momentum(r), momentum(r, after=True), strict=True))[:2]:
            assert abs(after - before) <= 1e-9 * (ma + mb) * (1.0 + abs(before) / (ma + mb))
        assert r["total_energy_loss_j"] >= 0.0
        for name in ("a", "b"):
            assert 0.0 < r[f"{name}_mais3_risk"] < 1.0 and 0.0 <= r[f"{name}_pdof_deg"] < 360.0
    assert metrics["max_delta_v_mps"] == max(
        max(r["a_delta_v_mps"], r["b_delta_v_mps"]) for r in rows)
    # The printed line counts the same list: the striker's impact, then the later ones.
    assert f"the striker's impact (delta-V {rows[0]['a_delta_v_mps']:.1f} m/s), then " \
           f"{len(rows) - 1} secondary impacts" in stdout


def test_no_ghosts_between_a_postcrash_vehicle_and_any_other(pileup):
    """SUMO's own poses, every step from the impact on: no vehicle postcrash drives or holds
    is more than 0.15 m inside another."""
    _, metrics, fcd, _ = pileup
    ours = {vid for vid, _ in postcrash_vehicles(metrics)}
    after = fcd[fcd.timestep_time >= IMPACT - 1e-9]
    deepest = 0.0
    for _, step in after.groupby("timestep_time"):
        boxes = {}
        for vid, x, y, angle, vtype in zip(step.vehicle_id, step.vehicle_x, step.vehicle_y,
                                           step.vehicle_angle, step.vehicle_type, strict=True):
            length, width = SIZES[vtype.split("@")[0]]  # "car@car_r.41": SUMO's copy
            cx, cy, psi = from_sumo(x, y, angle, 0.5 * length)
            boxes[vid] = (cx, cy, corners(cx, cy, psi, length, width))
        for vid in ours & set(boxes):
            cx, cy, box = boxes[vid]
            for other, (ox, oy, obox) in boxes.items():
                if other != vid and math.hypot(ox - cx, oy - cy) < 9.0:
                    found = penetration(box, obox)
                    deepest = max(deepest, found[0] if found else 0.0)
    assert deepest <= 0.15
    assert metrics["max_penetration_m"] <= 0.15


def test_sumo_shows_every_postcrash_vehicle_where_its_model_put_it(pileup):
    out, metrics, fcd, _ = pileup
    checked = {}
    for vid, record in postcrash_vehicles(metrics):
        name = "trajectory.parquet" if vid == "ego" else f"trajectory_{vid}.parquet"
        tr = pq.read_table(out / name).to_pydict()
        t, start = np.asarray(tr["t"]), record["impact_time_s"]
        rows = fcd[fcd.vehicle_id == vid].set_index("timestep_time")
        # SUMO's row labelled L shows the pose the model reached at L (placed after the step
        # before), from the step after its takeover, while postcrash drives it.
        # A car struck between SUMO's steps logs every 10 ms from its contact, off SUMO's grid:
        # its pose there is interpolated between its two log rows (10 ms apart: within a
        # millimetre); on the grid it is exact.
        for label in rows.index[(rows.index > start + 1e-6) & (rows.index <= start + t[-1])]:
            since = label - start
            i = int(np.argmin(np.abs(t - since)))
            exact = abs(t[i] - since) < 1e-6
            x, y, psi = (np.interp(since, t, tr[k]) for k in ("x", "y", "psi"))
            xf, yf, angle = to_sumo(x, y, psi, record["cg_to_front_m"])
            row = rows.loc[label]
            error = math.hypot(row.vehicle_x - xf, row.vehicle_y - yf)
            assert error < (1e-6 if exact else 1e-3), (vid, label, error)
            checked[vid] = checked.get(vid, 0) + 1
    assert len(checked) == len(postcrash_vehicles(metrics)) and min(checked.values()) >= 5


def test_a_wreck_stays_on_the_road_and_the_traffic_queues_and_changes_lanes(pileup):
    out, metrics, fcd, _ = pileup
    wrecks = [(vid, r) for vid, r in postcrash_vehicles(metrics)
              if r["outcome"] == "stopped_on_road"]
    assert wrecks
    vid, _ = wrecks[0]
    rows = fcd[fcd.vehicle_id == vid]
    assert rows.timestep_time.max() == pytest.approx(END - STEP)  # there to the end
    held = rows[rows.vehicle_speed == 0.0]
    assert len(held) >= 50
    last = held.iloc[-1]
    assert np.ptp(held.vehicle_x.to_numpy()[-50:]) == 0.0  # not moving
    tr = pq.read_table(out / f"trajectory_{vid}.parquet").to_pydict()
    xf, yf, angle = to_sumo(tr["x"][-1], tr["y"][-1], tr["psi"][-1],
                            dict(postcrash_vehicles(metrics))[vid]["cg_to_front_m"])
    # Where it came to rest: the log ends with its window, and a car slower than 10 km/h then is
    # held at once, or after creeping on a little: within what it covers between two rows of
    # its log (0.01 s; at 2.5 m/s, 25 mm: it is held 15 mm on).
    creep = math.hypot(tr["vx"][-1], tr["vy"][-1]) * 0.01 + 1e-3
    assert math.hypot(last.vehicle_x - xf, last.vehicle_y - yf) < creep
    assert abs((last.vehicle_angle - angle + 180.0) % 360.0 - 180.0) < 0.01
    lane, x = last.vehicle_lane, last.vehicle_x
    late = fcd[(fcd.timestep_time > held.timestep_time.min()) & (fcd.vehicle_id != vid)]
    # Queueing behind it in its lane ...
    behind = late[(late.vehicle_lane == lane) & (late.vehicle_x < x) & (late.vehicle_x > x - 300)
                  & (late.vehicle_speed < 1.0)]
    assert behind.vehicle_id.nunique() >= 3
    # ... and leaving its lane before reaching it.
    changed = set()
    for other, track in late.sort_values("timestep_time").groupby("vehicle_id"):
        lanes = track.vehicle_lane.to_numpy()
        xs = track.vehicle_x.to_numpy()
        for j in range(1, len(lanes)):
            if lanes[j - 1] == lane and lanes[j] != lane and xs[j] < x:
                changed.add(other)
    assert changed


def test_nothing_on_the_road_disappears(pileup):
    _, metrics, fcd, _ = pileup
    for vid, record in postcrash_vehicles(metrics):
        last = fcd[fcd.vehicle_id == vid].timestep_time.max()
        if last < END - STEP - 1e-6:
            assert record["outcome"] in ("left_road", "left_network"), (vid, record["outcome"])


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("contacts.restitution", "1.5", "contacts.restitution = 1.5"),
    ("contacts.friction", "-0.2", "contacts.friction = -0.2"),
    ("contacts.control.kind", "fly", "contacts.control.kind = 'fly'"),
])
def test_bad_contacts_keys_exit_2_naming_the_key(tmp_path, key, value, needle):
    r = run_cli("run", SCENARIOS / "sumo_pileup.toml", "-o", tmp_path / "out",
                "--set", f"{key}={value}")
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()
