"""The reference path along a vehicle's route, with real SUMO (libsumo) on the curved motorway:
vehicles that SUMO drives stay on the path built for them, through junctions and kinks; on the
straight motorway it is the lane's straight line; leaving the road is seen along the curves."""

from dataclasses import dataclass, field

import numpy as np
import pytest

from postcrash.scenario import read_toml, validate
from postcrash.sumo import host
from postcrash.sumo.frames import from_sumo
from postcrash.sumo.route_path import BEHIND_M, RoutePath, route_path
from postcrash.sumo.run import run_sumo
from postcrash.sumo.vehicle import PATH_MARGIN_M, STATUS_LEFT_ROAD

from ..conftest import SCENARIOS

DURATION = 20.0  # s, the curved scenarios' recovery
# SUMO's vehicles are points on the lane shapes joined by a chord; the path is the shapes
# smoothed. This is how far a vehicle SUMO drives along them may be from it.
ON_PATH_M = 0.05
THROUGH = ["s_right_b", "kinks", "before_exit", "bend_right", "bend_left_tight", "east_straight"]
LEAVING = ["kinks", "before_exit", "exit_ramp"]


def curved_scenario(**changes):
    """sumo_curve_case1 with ``changes`` ({section: {key: value}}) applied."""
    source = SCENARIOS / "sumo_curve_case1.toml"
    data = read_toml(source)
    for section, values in changes.items():
        if isinstance(values, dict):
            data.setdefault(section, {}).update(values)
        else:
            data[section] = values
    return validate(data, str(source), base=source.parent), str(source)


@dataclass
class Drive:
    """A vehicle's path, built at ``time`` as SUMO drove it, and (station, e_y) of its CG at
    every step from then on while it was along the path."""

    vid: str
    time: float
    ahead_m: float
    route: RoutePath | None = None
    speed: float = 0.0
    samples: list[tuple[float, float]] = field(default_factory=list)
    done: bool = False


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """One SUMO run of the curved motorway, no impact: the ego's path at the two scenarios'
    impact times (through the S-bend; a 995 m right and a 405 m left bend), and the paths of
    two probes that SUMO drives in the right lane across all the kinks, one on through past
    the exit, one leaving by it."""
    tmp = tmp_path_factory.mktemp("route_path")
    scenario, source = curved_scenario(sumo={"end": 245.0}, control={"kind": "none"},
                                       collision={"enabled": False})
    sim = host.start(scenario, tmp, ["ego"], source)
    try:
        sim.route.add("probe_through", THROUGH)
        sim.route.add("probe_leaving", LEAVING)
        for vid in ("probe_through", "probe_leaving"):
            sim.vehicle.add(vid, vid, typeID="ego_car", depart="0", departLane="0",
                            departSpeed="30")
        drives = [Drive("ego", 140.0, DURATION * 30.0 + PATH_MARGIN_M),
                  Drive("ego", 205.0, DURATION * 30.0 + PATH_MARGIN_M),
                  Drive("probe_through", 12.0, 800.0), Drive("probe_leaving", 4.0, 1200.0)]
        while not all(d.done for d in drives):
            sim.simulationStep()
            now = round(sim.simulation.getTime() - scenario.sumo.step, 3)
            present = set(sim.vehicle.getIDList())
            for vid in present & {"ego", "probe_through", "probe_leaving"}:
                # Straight down their lanes: no lane changes, no sublane manoeuvres (which
                # move a vehicle by some cm within its lane).
                sim.vehicle.setLaneChangeMode(vid, 0)
            for d in drives:
                if d.done:
                    continue
                if d.route is None:
                    if abs(now - d.time) < 1e-6:
                        d.route = route_path(sim, d.vid, d.ahead_m)
                        d.speed = sim.vehicle.getSpeed(d.vid)
                    else:
                        continue
                if d.vid not in present:
                    d.done = True
                    continue
                x, y, psi = from_sumo(*sim.vehicle.getPosition(d.vid),
                                      sim.vehicle.getAngle(d.vid),
                                      0.5 * sim.vehicle.getLength(d.vid))
                s = d.route.path.station(x, y)
                if s > d.route.path.length:
                    d.done = True
                    continue
                d.samples.append((s, float(d.route.path.errors([x], [y], [psi])[0][0])))
        ramp_end = np.asarray(sim.lane.getShape("exit_ramp_0")[-1])
    finally:
        sim.close()
    return {"ramp_end": ramp_end, **{(d.vid, d.time): d for d in drives}}


@pytest.mark.parametrize("key", [("ego", 140.0), ("ego", 205.0), ("probe_through", 12.0),
                                 ("probe_leaving", 4.0)])
def test_a_vehicle_sumo_drives_stays_on_its_path(drives, key):
    d = drives[key]
    s, e_y = np.asarray(d.samples).T
    # From its CG at the build to the path's end (or its route's end), every step.
    assert s[0] == pytest.approx(BEHIND_M - 2.25, abs=0.5)
    assert s[-1] > d.route.path.length - 8.0
    assert np.all(np.diff(s) > 0.0) and np.diff(s).max() < 3.5
    assert np.abs(e_y).max() <= ON_PATH_M, (key, np.abs(e_y).max(), s[np.argmax(np.abs(e_y))])


def test_the_path_goes_on_through_junctions_for_the_whole_recovery(drives):
    for key in (("ego", 140.0), ("ego", 205.0)):
        d = drives[key]
        edges = [lane.rsplit("_", 1)[0] for lane in d.route.lanes if not lane.startswith(":")]
        junctions = [lane for lane in d.route.lanes if lane.startswith(":")]
        assert len(edges) >= 2 and len(junctions) >= 1, d.route.lanes
        assert d.route.path.length >= DURATION * d.speed
        assert d.route.path.length == pytest.approx(BEHIND_M + d.ahead_m, abs=0.5)
    # 140 s: in the left bend, on through the S-bend (a junction in its right arc).
    assert drives[("ego", 140.0)].route.lanes[:5] == (
        "bend_left_1", ":n2_0_1", "s_right_a_1", ":n3_0_1", "s_right_b_1")


def test_the_path_takes_the_lanes_of_the_route(drives):
    # At the exit the right lane leads both on and off: the through probe's path keeps to the
    # motorway (SUMO's best lanes), the leaving probe's takes the exit and ends where it ends.
    through = drives[("probe_through", 12.0)].route.lanes
    assert through == ("kinks_0", ":n5_0_0", "before_exit_0", ":diverge_1_0", "bend_right_0")
    leaving = drives[("probe_leaving", 4.0)].route
    assert leaving.lanes == ("kinks_0", ":n5_0_0", "before_exit_0", ":diverge_0_0",
                             "exit_ramp_0")
    assert leaving.path.length < BEHIND_M + 1200.0
    assert np.hypot(*(leaving.path.points[-1] - drives["ramp_end"])) < 0.01


def test_the_road_edges_are_those_of_the_lanes_edge(drives):
    # Three lanes of 3.2 m: from the middle lane 1.5 lanes either side, from the right lane
    # half a lane to the right and 2.5 lanes to the left.
    for key in (("ego", 140.0), ("ego", 205.0)):
        route = drives[key].route
        for s in np.linspace(0.0, route.path.length, 7):
            assert route.road_edges(s) == pytest.approx((-4.8, 4.8))
    through = drives[("probe_through", 12.0)].route
    assert through.road_edges(300.0) == pytest.approx((-1.6, 8.0))


def test_on_the_straight_motorway_the_path_is_the_lane(tmp_path):
    source = SCENARIOS / "sumo_case1.toml"
    scenario = validate(read_toml(source), str(source), base=source.parent)
    sim = host.start(scenario, tmp_path, ["ego"], str(source))
    try:
        for _ in range(round(140.0 / scenario.sumo.step) + 1):
            sim.simulationStep()
        route = route_path(sim, "ego", 800.0)
        lane = np.asarray(sim.lane.getShape(sim.vehicle.getLaneID("ego")))
    finally:
        sim.close()
    assert route.lanes == ("main_1",)
    assert len(route.path.points) == 2 and route.path.length == pytest.approx(850.0)
    xs = np.linspace(lane[0, 0], lane[-1, 0], 1001)
    e_y, e_psi = route.path.errors(xs, np.full_like(xs, lane[0, 1]), np.zeros_like(xs))
    assert np.all(e_y == 0.0) and np.all(e_psi == 0.0)
    assert np.all(route.path.curvature == 0.0)
    assert route.road_edges(100.0) == pytest.approx((-4.8, 4.8))


@pytest.mark.parametrize(("vy0", "duration", "left_road"), [(2.0, 8.0, True),
                                                            (0.5, 3.0, False)])
def test_leaving_the_road_in_a_curve(tmp_path, vy0, duration, left_road):
    """Struck some 50 m before the end of the left bend and not steered, the ego goes on
    straight into the S-bend's right-hand arc: pushed to the left, it leaves the road by the
    arc's outer (left) edge, past the edge it was struck on; pushed less, it stays on the road
    for 3 s."""
    scenario, source = curved_scenario(
        duration=duration, sumo={"end": 147.0 + duration + 1.0},
        collision={"time": 147.0, "vy0": vy0, "wz0": 0.0}, control={"kind": "none"})
    (recovery,) = run_sumo(scenario, tmp_path, source)
    run = recovery.run
    assert run.lane_at_impact == "bend_left_1"
    tr = run.takeover.trajectory()
    e_y = tr["lateral_error"]
    if left_road:
        assert run.status == STATUS_LEFT_ROAD
        # Seen the step it crossed the left edge, 4.8 m left of the middle lane, in the arc;
        # it stays in SUMO, driven on off the road.
        seen = int(np.searchsorted(tr["t"], run.left_road_s - 1e-9))
        assert 4.8 < e_y[seen] < 4.8 + 0.5
        assert np.all(e_y[:seen - 10] < 4.8)
        assert e_y[-1] >= e_y[seen] and run.outcome == "left_road"
        arc = run.route.stretch_start_m[run.route.lanes.index("s_right_a_1")]
        assert run.route.path.station(tr["x"][seen], tr["y"][seen]) > arc
    else:
        assert run.status is None
        window = tr["t"] <= duration + 1e-9
        assert np.abs(e_y[window]).max() < 4.8 and tr["t"][window][-1] == pytest.approx(duration)
