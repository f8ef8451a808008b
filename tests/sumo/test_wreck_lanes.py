"""A wreck is seen in every lane it covers (issue 28): a car turned 90° and held on the marking
between two lanes of the 3-lane motorway, in real SUMO with and without the sublane model. The
traffic of both lanes stops or changes lanes before it; a blind car that drives on into it
strikes it, and its impact says how long it had the wreck in sight."""

import math
from collections import defaultdict

import libsumo
import pyarrow.parquet as pq
import pytest

from postcrash.sumo import attach
from postcrash.sumo.blocking import is_blocker
from postcrash.sumo.host import binary

from ..conftest import REPO

NETWORK = REPO / "networks" / "highway_3lane.net.xml"
X = 500.0  # m, the wreck's CG along the motorway, on the marking between lanes 1 and 2
MARKING_Y = -3.2  # m, lanes 1 and 2 (3.2 m wide) meet here
BRAKED_MPS = 5.0  # m/s, from 25-36 m/s
STANDS = (4.1, 59.0)  # s, the wreck stands alone; the blind car departs at 60 s
END = 80.0
ROUTES = f"""<routes>
    <vType id="car" vClass="passenger" length="4.5" width="1.8" accel="2.6" decel="4.5"
           emergencyDecel="9.0" sigma="0.5" tau="1.2" speedFactor="normc(1.0,0.1,0.7,1.3)"
           latAlignment="center" maxSpeedLat="1.0"/>
    <vType id="blind" length="4.5" width="1.8" sigma="0" maxSpeed="25"/>
    <route id="through" edges="main"/>
    <vehicle id="ego" type="car" route="through" depart="0" departLane="1" departPos="{X}"
             departSpeed="0"/>
    <flow id="m" type="car" route="through" begin="0" end="30" vehsPerHour="1400"
          departLane="1" departSpeed="max"/>
    <flow id="l" type="car" route="through" begin="0" end="30" vehsPerHour="1400"
          departLane="2" departSpeed="max"/>
    <flow id="r" type="car" route="through" begin="0" end="30" vehsPerHour="400"
          departLane="0" departSpeed="max"/>
    <vehicle id="late" type="blind" route="through" depart="60" departLane="2"
             departPos="{X - 300}" departSpeed="25"/>
</routes>"""


def _run(folder, sublane: bool) -> dict:
    """The wreck's run: its recovery, SUMO's FCD, and what stood in SUMO each step."""
    (folder / "r.rou.xml").write_text(ROUTES)
    cmd = [binary("sumo"), "-n", str(NETWORK), "-r", str(folder / "r.rou.xml"),
           "--step-length", "0.1", "--seed", "1", "--collision.action", "warn",
           "--no-warnings", "true", "--no-step-log", "true",
           "--fcd-output", str(folder / "fcd.parquet")]
    if sublane:
        cmd += ["--lateral-resolution", "0.8"]
    libsumo.start(cmd)
    sim, v = libsumo, libsumo.vehicle
    # Facing north, its CG on the marking: 2.25 m of it in each lane, 1.8 m along the road.
    front = (X, MARKING_Y + 2.25, 0.0)
    # Driven at rest through its 3 s window (blockers moving with it from 2 s on: slower than
    # the traffic), then held: the moving blockers give way to stopped ones in one step.
    recovery = attach(sim, "ego", 1.0, duration=3.0, control={"kind": "brake"})
    recovery.last_label = round(END - 0.1, 9)
    blockers: dict[float, list[str]] = {}
    stopped_blockers: dict[float, list[str]] = {}
    try:
        while sim.simulation.getTime() < END - 1e-9:
            if not recovery.started:
                v.moveToXY("ego", "", -1, *front, keepRoute=2)
                v.setSpeed("ego", 0.0)
                v.setPreviousSpeed("ego", 0.0)
            if "late" in v.getIDList():  # it does not look: drives on at 25 m/s
                v.setSpeedMode("late", 0)
                v.setLaneChangeMode("late", 0)
                v.setSpeed("late", 25.0)
            sim.simulationStep()
            t = round(sim.simulation.getTime() - 0.1, 1)
            blockers[t] = sorted(b for b in v.getIDList() if is_blocker(b))
            stopped_blockers[t] = sorted(b for b in blockers[t] if v.isStopped(b))
    finally:
        recovery.close()
        sim.close()
    fcd = pq.read_table(folder / "fcd.parquet").to_pydict()
    rows = defaultdict(list)
    for i, vid in enumerate(fcd["vehicle_id"]):
        if vid is not None:
            rows[vid].append((fcd["timestep_time"][i], fcd["vehicle_x"][i],
                              fcd["vehicle_lane"][i], fcd["vehicle_speed"][i]))
    return {"recovery": recovery, "rows": rows, "blockers": blockers,
            "stopped_blockers": stopped_blockers}


def _approaches(rows: dict) -> dict[str, dict[str, list[str]]]:
    """The vehicles that came up behind the standing wreck in lane 1 or 2, by what they did:
    braked (to a stop, or queueing behind those that did), changed lanes, or drove into it
    (their front past its rear face in that lane)."""
    rear = X - 0.9
    found = {lane: defaultdict(list) for lane in ("main_1", "main_2")}
    for vid, r in rows.items():
        if vid in ("ego", "late"):
            continue
        standing = [p for p in r if STANDS[0] <= p[0] <= STANDS[1]]
        near = [p for p in standing if p[2] in found and rear - 150.0 < p[1] < rear]
        if not near:
            continue
        lane = near[0][2]
        if any(p[2] == lane and rear < p[1] < X + 5.0 for p in standing):
            what = "drove_into"
        elif min(p[3] for p in near) < BRAKED_MPS:
            what = "braked"
        elif any(p[2] != lane for p in standing if p[0] > near[0][0]):
            what = "changed_lanes"
        else:
            what = "other"
        found[lane][what].append(vid)
    return found


@pytest.fixture(scope="module", params=[False, True], ids=["no-sublane", "sublane"])
def wreck_run(request, tmp_path_factory):
    return _run(tmp_path_factory.mktemp("wreck"), request.param)


def test_both_lanes_stop_or_change_lanes_before_the_wreck(wreck_run):
    found = _approaches(wreck_run["rows"])
    for lane, what in found.items():
        assert what["drove_into"] == [], (lane, dict(what))
        assert what["other"] == [], (lane, dict(what))
        # The traffic of each lane came up behind it, and braked or went round.
        assert len(what["braked"]) + len(what["changed_lanes"]) >= 8, (lane, dict(what))
    recovery = wreck_run["recovery"]
    # Nothing struck it while it stood: the first impact on it is the blind car's.
    assert recovery.collisions()[0]["vehicle_b"] == "late"
    # Blockers are no traffic: not in SUMO's FCD.
    assert not any(is_blocker(vid) for vid in wreck_run["rows"])


def test_the_blockers_moving_with_it_give_way_to_stopped_ones_when_it_is_held(wreck_run):
    moving, stopped = wreck_run["blockers"][3.5], wreck_run["stopped_blockers"][5.0]
    assert moving and not set(moving) & set(wreck_run["stopped_blockers"][3.5])
    # New ids: one added under the id of a blocker SUMO is removing crashes libsumo 1.28.
    assert stopped and not set(stopped) & set(moving)


def test_a_car_that_drives_into_it_says_how_long_it_saw_it(wreck_run):
    recovery = wreck_run["recovery"]
    hit, *later = recovery.collisions()
    assert hit["vehicle_a"] == "ego" and hit["vehicle_b"] == "late"
    # Pushed on, the wreck may strike the queue beside it: no standing wreck in those.
    assert all(r["wreck_in_sight_s"] is None for r in later)
    # It came within the wreck's 100 m at 68 s (25 m/s from 200 m); whatever stood between
    # hides the wreck till it is passed.
    assert 0.0 < hit["wreck_in_sight_s"] <= hit["time_s"] - 68.0 + 0.2
    assert math.isclose(hit["time_s"], 71.96, abs_tol=0.1)
    # The wreck struck again is driven afresh: its stopped blockers go with the strike, and
    # come back where it comes to rest again.
    before, after = recovery.run, recovery.struck["ego"]
    assert not before.active and before.blockers.placed == {}
    stood = wreck_run["stopped_blockers"]
    # (the strike is in the step from 71.9 s: what stands after the steps before and after)
    assert any(b.startswith("postcrash.blocker.ego.main_1.") for b in stood[71.8])
    assert stood[71.9] == []
    assert after.held is not None and after.blockers.ids
    assert [b for b in stood[END - 0.1] if b.startswith("postcrash.blocker.ego.")] == sorted(
        after.blockers.ids)
