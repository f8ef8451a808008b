"""The SUMO host end to end, with real SUMO (libsumo): takeover, traffic reaction, faults."""

import json
import math

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from postcrash.scenario import load_scenario
from postcrash.sumo.frames import to_sumo

from ..conftest import SCENARIOS, run_cli
from .conftest import write_scenario

STEP = 0.1


def fcd(folder):
    return pq.read_table(folder / "fcd.parquet")


def until(table, t):
    return table.filter(pc.less_equal(table["timestep_time"], t + 1e-9))


def rows_after(table, t):
    d = table.filter(pc.greater(table["timestep_time"], t + 1e-9)).to_pydict()
    return {(round(tt, 3), v): (x, y, s) for tt, v, x, y, s in
            zip(d["timestep_time"], d["vehicle_id"], d["vehicle_x"], d["vehicle_y"],
                d["vehicle_speed"], strict=True)}


@pytest.fixture(scope="module", params=["sumo_case1", "sumo_case2"])
def impact_and_baseline(request, tmp_path_factory):
    """The scenario with the impact (A), the very same one without it (B), and with the impact
    but contacts not resolved (C: the ego passes through the car in the next lane)."""
    tmp = tmp_path_factory.mktemp(request.param)
    scenario = SCENARIOS / f"{request.param}.toml"
    a, b, c = tmp / "A", tmp / "B", tmp / "C"
    ra = run_cli("run", scenario, "-o", a)
    rb = run_cli("run", scenario, "-o", b, "--set", "collision.enabled=false")
    rc = run_cli("run", scenario, "-o", c, "--set", "contacts.enabled=false")
    for r, folder in ((ra, a), (rb, b), (rc, c)):
        assert r.returncode == 0, r.stderr
        (tmp / f"{folder.name}.stderr").write_text(r.stderr)
    return load_scenario(scenario), a, b, c


def test_the_ego_pushed_into_the_next_lane_hits_the_car_there(impact_and_baseline):
    """The paper's 20 m/s lateral impact throws the ego into the left lane, into car_l.61: an
    impact by impulse and momentum, the car taken over and driven by postcrash, its record in
    collisions.parquet; the ego, hit back, does not recover."""
    _, a, _, _ = impact_and_baseline
    metrics = json.loads((a / "metrics.json").read_text())
    assert metrics["secondary_impacts"] >= 1 and metrics["max_penetration_m"] <= 0.15
    hit = {c["vehicle_a"] for c in metrics["collisions"]} | {
        c["vehicle_b"] for c in metrics["collisions"]}
    assert "car_l.61" in hit and "ego" in hit
    assert [v["vehicle"] for v in metrics["vehicles"]][0] == "car_l.61"
    assert (a / "trajectory_car_l.61.parquet").exists()
    rows = pq.read_table(a / "collisions.parquet").to_pylist()
    assert len(rows) == metrics["impacts"] and rows[0]["closing_speed_mps"] > 0.0
    assert metrics["expected_mais3_occupants"] > 0.0
    assert metrics["recovered"] is False


def test_the_ego_is_pushed_off_and_recovers_without_contacts(impact_and_baseline):
    _, _, _, c = impact_and_baseline
    metrics = json.loads((c / "metrics.json").read_text())
    assert not (c / "collisions.parquet").exists()
    tr = pq.read_table(c / "trajectory.parquet").to_pydict()
    e_y = np.asarray(tr["lateral_error"])
    assert np.abs(e_y).max() >= 1.5
    assert abs(e_y[-1]) <= 0.5
    assert metrics["recovered"] is True
    assert metrics["back_in_original_lane"] is True
    for key in ("secondary_collisions", "min_gap_m", "max_neighbour_decel_mps2"):
        assert metrics[key] is not None
    assert metrics["max_neighbour_decel_mps2"] > 0.0
    for name in ("fcd.parquet", "collisions.xml", "ssm.xml", "run.png", "scenario.json"):
        assert (c / name).exists(), name


def marked(folder) -> list[str]:
    """The impacts run.png marks, as its PNG Description lists them."""
    from PIL import Image

    text = Image.open(folder / "run.png").text["Description"]
    assert text.startswith("impacts marked: ")
    return [m for m in text.removeprefix("impacts marked: ").split("; ") if m]


def test_the_plot_marks_postcrash_s_impacts_and_sumo_s_stay_in_its_files(impact_and_baseline):
    """One count: run.png marks the injected impact and collisions.parquet's rows, never SUMO's
    lane-based collision warnings (sumo_case1: 1 row, car_l.61 at 140.112 s; SUMO warned of
    car_l.61 at 140.3 s and car_r.41 at 141.2 s, which run.png marked); SUMO's messages go to
    sumo.log, not the console; its outputs name the run's files, not the temporary folder."""
    scenario, a, _, c = impact_and_baseline
    metrics = json.loads((a / "metrics.json").read_text())
    rows = pq.read_table(a / "collisions.parquet").to_pylist()
    t0 = scenario.collisions()[0].time
    assert marked(a) == [f"primary ego - {t0:.3f} s"] + [
        f"{r['impact']} {r['vehicle_a']} {r['vehicle_b']} {r['time_s']:.3f} s" for r in rows]
    assert len(rows) == metrics["impacts"]
    # Without contacts resolved, the contacts the record counts.
    mc = json.loads((c / "metrics.json").read_text())
    assert marked(c) == [f"primary ego - {t0:.3f} s"] + [
        f"secondary ego {e['vehicle']} {e['time_s']:.3f} s"
        for e in mc["secondary_collision_events"]]
    assert len(marked(c)) == 1 + mc["secondary_collisions"]
    sumo_own = (a / "collisions.xml").read_text().count("<collision ")
    assert sumo_own >= 1
    for folder in (a, c):
        stderr = (folder.parent / f"{folder.name}.stderr").read_text()
        assert "Warning" not in stderr and "collision with vehicle" not in stderr, stderr
        for name in ("collisions.xml", "ssm.xml", "sumo.log", "metrics.json", "scenario.json"):
            assert ".partial-" not in (folder / name).read_text(), name
    assert "collision with vehicle" in (a / "sumo.log").read_text()
    assert '<fcd-output value="fcd.parquet"/>' in (a / "collisions.xml").read_text()
    # The video marks the same secondary collisions of the ego.
    from pathlib import Path

    from postcrash.sumo import footage

    table = footage.read_fcd(a / "fcd.parquet")
    rotation = footage.Rotation(footage.ego_heading(table, a / "fcd.parquet", "ego", t0))
    frames = footage.Fcd(table, t0 - 1.0, t0 + scenario.duration, rotation,
                         footage.vtype_sizes([Path(p) for p in scenario.sumo.route_files]))
    shown = [(round(k.time, 3), k.partner)
             for k in footage.secondary_contacts(a, frames, "ego", t0)]
    assert shown == [(round(r["time_s"], 3), r["vehicle_b"] if r["vehicle_a"] == "ego"
                      else r["vehicle_a"]) for r in rows
                     if "ego" in (r["vehicle_a"], r["vehicle_b"]) and r["impact"] == "secondary"]


def test_traffic_is_the_same_until_the_impact_and_reacts_after(impact_and_baseline):
    scenario, a, b, _ = impact_and_baseline
    t_impact = scenario.collisions()[0].time
    fa, fb = fcd(a), fcd(b)
    assert until(fa, t_impact).equals(until(fb, t_impact))
    after_a, after_b = rows_after(fa, t_impact), rows_after(fb, t_impact)
    changed = {v for key, value in after_a.items() if (v := key[1]) != "ego"
               and after_b.get(key) != value}
    assert changed, "no vehicle other than the ego drove differently after the impact"


@pytest.mark.parametrize("run", ["A", "C"])
def test_sumo_shows_the_ego_where_the_model_put_it(impact_and_baseline, run):
    scenario, *_ = impact_and_baseline
    a = impact_and_baseline[1 if run == "A" else 3]
    t_impact = scenario.collisions()[0].time
    tr = pq.read_table(a / "trajectory.parquet").to_pydict()
    t = np.asarray(tr["t"])
    ego = fcd(a).filter(pc.equal(fcd(a)["vehicle_id"], "ego")).to_pydict()
    by_time = {round(tt, 3): (x, y, ang, s) for tt, x, y, ang, s in zip(
        ego["timestep_time"], ego["vehicle_x"], ego["vehicle_y"], ego["vehicle_angle"],
        ego["vehicle_speed"], strict=True)}
    half_length = 2.25
    # Every step postcrash drove it (A: until it left the road, wholly off it).
    for k in range(0, min(round(scenario.duration / STEP), round(t[-1] / STEP)) + 1):
        i = int(np.argmin(np.abs(t - k * STEP)))
        assert abs(t[i] - k * STEP) < 1e-9
        xf, yf, angle = to_sumo(tr["x"][i], tr["y"][i], tr["psi"][i], half_length)
        x, y, ang, _ = by_time[round(t_impact + k * STEP, 3)]
        assert math.hypot(x - xf, y - yf) < 1e-6, k
        assert abs((ang - angle + 180.0) % 360.0 - 180.0) < 1e-3, k
    # No stall or speed glitch at the takeover or the handback: SUMO's speed is continuous.
    metrics = json.loads((a / "metrics.json").read_text())
    if run == "A":
        return  # it hits car_l.61 0.1 s after the impact: its speed jumps there
    handback = [t_impact + scenario.duration] if metrics["outcome"] == "handed_back" else []
    for t_switch in (t_impact, *handback):
        speeds = [by_time[round(t_switch + k * STEP, 3)][3] for k in range(-5, 6)]
        assert max(abs(np.diff(speeds))) < 0.5, (t_switch, speeds)
        assert min(speeds) > 25.0


def test_a_staged_secondary_collision_is_counted(tmp_path, side_by_side):
    into = write_scenario(tmp_path, side_by_side, vy0=15.0, name="into")
    away = write_scenario(tmp_path, side_by_side, vy0=-15.0, name="away")
    r_into = run_cli("run", into, "-o", tmp_path / "into")
    r_away = run_cli("run", away, "-o", tmp_path / "away")
    assert r_into.returncode == 0, r_into.stderr
    assert r_away.returncode == 0, r_away.stderr
    hit = json.loads((tmp_path / "into" / "metrics.json").read_text())
    missed = json.loads((tmp_path / "away" / "metrics.json").read_text())
    assert hit["secondary_collisions"] >= 1 and hit["min_gap_m"] == 0.0
    assert missed["secondary_collisions"] == 0 and missed["min_gap_m"] > 0.5


def test_leaving_the_road_completes_with_that_status(tmp_path, side_by_side):
    scenario = write_scenario(tmp_path, side_by_side, vy0=-10.0, wz0=-0.35, kind="none",
                              name="ditch")
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == "left_road" and metrics["recovered"] is False
    table = pq.read_table(tmp_path / "out" / "trajectory.parquet")
    for name in table.column_names:
        assert np.all(np.isfinite(table.column(name).to_numpy())), name


def test_leaving_the_network_completes_with_that_status(tmp_path, side_by_side):
    # The ego is struck 60 m before the network's end and drives on past it.
    scenario = write_scenario(tmp_path, side_by_side, vy0=1.0, time=30.0, kind="none",
                              name="off_the_end")
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == "left_network"


@pytest.mark.parametrize(("vehicle", "time", "needle"), [
    ("ego", 0.5, "has not departed yet (depart = 2.0)"),
    ("early", 20.0, "it arrived at"),
    ("eg0", 10.0, "no such vehicle in the routes; did you mean 'ego'"),
])
def test_an_absent_vehicle_exits_2_and_writes_nothing(tmp_path, side_by_side, vehicle, time,
                                                       needle):
    scenario = write_scenario(tmp_path, side_by_side, vehicle=vehicle, time=time, name="absent")
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    message = r.stderr.strip().splitlines()[-1]
    assert str(scenario) in message and f"collision.vehicle = {vehicle!r}" in message
    assert needle in message, message
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_bad_sumo_input_exits_2(tmp_path, side_by_side):
    late = write_scenario(tmp_path, side_by_side, time=500.0, name="late")
    r = run_cli("run", late, "-o", tmp_path / "out")
    assert r.returncode == 2 and ("collision.time = 500.0: expected an impact before SUMO's "
                                  "end (40 s): at most 30 s") in r.stderr
    missing = write_scenario(tmp_path, side_by_side, network="nowhere.net.xml", name="missing")
    r = run_cli("run", missing, "-o", tmp_path / "out")
    assert r.returncode == 2
    assert "sumo.network = 'nowhere.net.xml': expected an existing file" in r.stderr
    assert not (tmp_path / "out").exists()


def test_gui_without_a_display_says_so(tmp_path, side_by_side, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    scenario = write_scenario(tmp_path, side_by_side, gui=True, name="gui")
    r = run_cli("run", scenario, "-o", tmp_path / "out")
    assert r.returncode == 2
    assert "sumo.gui = true: expected a display" in r.stderr
    assert not (tmp_path / "out").exists()


def test_several_impacts_in_one_run(tmp_path, side_by_side):
    single = write_scenario(tmp_path, side_by_side, vy0=-5.0, name="two")
    text = single.read_text().replace("[collision]\n", "[[collision]]\n")
    text = text.replace("[control]", '[[collision]]\nvehicle = "buddy"\ntime = 12.0\nvy0 = 4.0\n'
                        "wz0 = 0.1\n[control]")
    single.write_text(text)
    r = run_cli("run", single, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    events = {e["vehicle"]: e for e in metrics["events"]}
    assert set(events) == {"ego", "buddy"}
    assert events["ego"]["impact_time_s"] == 10.0 and events["buddy"]["impact_time_s"] == 12.0
    assert metrics["vehicle"] == "ego"
    buddy = pq.read_table(tmp_path / "out" / "trajectory_buddy.parquet").to_pydict()
    assert buddy["vy"][0] == 4.0 and buddy["wz"][0] == 0.1
    assert max(buddy["lateral_error"]) > 0.2  # pushed left, off its lane centre
    ego = pq.read_table(tmp_path / "out" / "trajectory.parquet").to_pydict()
    assert min(ego["lateral_error"]) < -0.2  # pushed right
