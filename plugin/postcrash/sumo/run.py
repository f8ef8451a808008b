"""A scenario in SUMO: traffic runs under SUMO until an impact, then postcrash drives the struck
vehicle and writes its pose back every SUMO step, so that the traffic around it reacts.

SUMO's clock (DESIGN §2, §6): after the ``simulationStep()`` that moves ``getTime()`` to
T + Δt, TraCI reports the state that SUMO's outputs label T; a ``moveToXY`` takes effect in the
next step. So an impact at T starts from the state read right after that step, and the pose the
model reaches k·Δt after the impact is what the outputs label T + k·Δt.
"""

from __future__ import annotations

import difflib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import traci.constants as tc

from postcrash.contacts import ContactLog
from postcrash.errors import InputError
from postcrash.path import ReferencePath
from postcrash.scenario import CollisionSection, Scenario
from postcrash.sumo import host
from postcrash.sumo.frames import from_sumo, to_sumo
from postcrash.sumo.route_path import route_path
from postcrash.takeover import EgoState, Takeover

STATUS_LEFT_ROAD = "left_road"
STATUS_LEFT_NETWORK = "left_network"
_UNBOUNDED_SPEED = 1e3  # m/s
# The path reaches this far beyond where the ego would be at the end of the recovery at its
# speed at the impact (a recovery law may speed it up).
PATH_MARGIN_M = 200.0

_NEIGHBOUR_VARS = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_LENGTH, tc.VAR_WIDTH,
                   tc.VAR_ACCELERATION]


@dataclass
class Neighbourhood:
    """What the traffic around one ego does from the impact on."""

    contacts: ContactLog = field(default_factory=ContactLog)
    max_decel_mps2: float = 0.0

    def observe(self, label: float, ego: tuple[float, float, float, float, float],
                neighbours: dict, sumo_contacts: set[str]) -> None:
        """One step: ego = (x, y, ψ, length, width) of its CG; neighbours as SUMO reports them."""
        others = []
        for vid, v in neighbours.items():
            self.max_decel_mps2 = max(self.max_decel_mps2, -v[tc.VAR_ACCELERATION])
            length = v[tc.VAR_LENGTH]
            x, y, psi = from_sumo(*v[tc.VAR_POSITION], v[tc.VAR_ANGLE], 0.5 * length)
            others.append((vid, x, y, psi, length, v[tc.VAR_WIDTH]))
        self.contacts.observe(label, ego, others, sumo_contacts)


class EgoRun:
    """One struck vehicle: the shared Takeover object plus SUMO's view of the vehicle."""

    def __init__(self, sim: ModuleType, scenario: Scenario, event: CollisionSection,
                 label: float) -> None:
        self.sim, self.vid, self.event = sim, event.vehicle, event
        self.impact_time = label
        v = sim.vehicle
        self.length, self.width = v.getLength(self.vid), v.getWidth(self.vid)
        s = scenario.sumo
        self.cg_to_front = s.cg_to_front if s.cg_to_front is not None else 0.5 * self.length
        x, y, psi = from_sumo(*v.getPosition(self.vid), v.getAngle(self.vid), self.cg_to_front)
        self.lane_at_impact = v.getLaneID(self.vid)
        speed = v.getSpeed(self.vid)
        # The ego's lane along its route for the whole recovery, and the road's edges beside it.
        self.route = route_path(sim, self.vid, scenario.duration * speed + PATH_MARGIN_M)
        self.reference = self.route.path
        # The lanes of the edges the path runs along (what the run's plot draws).
        edges = dict.fromkeys(sim.lane.getEdgeID(lane) for lane in self.route.lanes
                              if not lane.startswith(":"))
        self.road = [(sim.lane.getShape(lane), sim.lane.getWidth(lane)) for edge in edges
                     for lane in (f"{edge}_{i}" for i in range(sim.edge.getLaneNumber(edge)))]
        self.takeover = Takeover(
            vehicle=scenario.vehicle.params(), model=scenario.model.name,
            control=scenario.control.spec(),
            start=EgoState(vx=speed, vy=event.vy0, wz=event.wz0, x=x, y=y, psi=psi),
            substep=scenario.substep, log_interval=scenario.log_interval,
            duration=scenario.duration, reference=self.reference,
            thresholds=scenario.metrics.thresholds(), min_speed=scenario.model.min_speed,
            tyres=scenario.model.tyres)
        self.speed_mode = v.getSpeedMode(self.vid)
        self.lane_change_mode = v.getLaneChangeMode(self.vid)
        self.max_speed = v.getMaxSpeed(self.vid)
        v.setSpeedMode(self.vid, 0)
        v.setLaneChangeMode(self.vid, 0)
        # SUMO caps the speed it reports at the vehicle's top speed; the model is not bound by it.
        v.setMaxSpeed(self.vid, _UNBOUNDED_SPEED)
        self.neighbour_radius = s.neighbour_radius
        v.subscribeContext(self.vid, tc.CMD_GET_VEHICLE_VARIABLE, s.neighbour_radius,
                           _NEIGHBOUR_VARS)
        self.step_length = s.step_length
        self.handback = event.handback
        self.driving = True  # postcrash drives it (until handback, or it leaves)
        self.present = True  # still in the simulation
        self.status: str | None = None
        self.final_lane: str | None = None
        self.neighbourhood = Neighbourhood()
        self._lanes: dict[str, tuple[ReferencePath | None, bool]] = {}

    def ego_pose(self) -> tuple[float, float, float]:
        """The CG pose: the model's while it drives, SUMO's after the handback."""
        if self.driving:
            st = self.takeover.state
            return st.x, st.y, st.psi
        return from_sumo(*self.sim.vehicle.getPosition(self.vid),
                         self.sim.vehicle.getAngle(self.vid), self.cg_to_front)

    def observe(self, label: float, sumo_contacts: set[str]) -> None:
        """After a SUMO step: the traffic around the ego, and whether it is still on the road."""
        if not self.present:
            return
        if self.vid not in self.sim.vehicle.getIDList():
            self._gone(STATUS_LEFT_NETWORK)
            return
        neighbours = dict(self.sim.vehicle.getContextSubscriptionResults(self.vid))
        neighbours.pop(self.vid, None)
        self.neighbourhood.observe(label, (*self.ego_pose(), self.length, self.width),
                                   neighbours, sumo_contacts)
        if self.driving:
            st = self.takeover.state
            if self.route.off_road(st.x, st.y, st.psi):
                self._gone(STATUS_LEFT_ROAD)
            elif self._past_a_dead_end(st.x, st.y):
                self._gone(STATUS_LEFT_NETWORK)

    def _past_a_dead_end(self, x: float, y: float) -> bool:
        """SUMO keeps a moved vehicle on its last lane wherever it is put, so the end of the
        network is ours to see: the CG past the end of a lane that leads nowhere."""
        lane = self.sim.vehicle.getLaneID(self.vid)
        if lane not in self._lanes:
            shape = ReferencePath(self.sim.lane.getShape(lane)) if lane else None
            leads_on = bool(lane) and bool(self.sim.lane.getLinks(lane))
            self._lanes[lane] = (shape, leads_on)
        shape, leads_on = self._lanes[lane]
        if shape is None:
            return True
        return not leads_on and shape.station(x, y) > shape.length

    def drive(self) -> None:
        """Advance the model by one SUMO step and place the ego for the next one."""
        if not self.driving:
            return
        if self.handback and self.takeover.finished:
            self._hand_back()
            return
        vx_before = self.takeover.state.vx
        st = self.takeover.advance(self.step_length)
        xf, yf, angle = to_sumo(st.x, st.y, st.psi, self.cg_to_front)
        try:
            # keepRoute=2: exactly here, off-lane too; the route is kept where possible.
            self.sim.vehicle.moveToXY(self.vid, "", -1, xf, yf, angle, keepRoute=2)
            # moveToXY leaves SUMO's speed of the vehicle as it was; its followers brake for
            # the speed SUMO reports, so report the model's (along the vehicle's heading).
            self.sim.vehicle.setPreviousSpeed(self.vid, max(0.0, st.vx),
                                              (st.vx - vx_before) / self.step_length)
        except self.sim.TraCIException:
            self._gone(STATUS_LEFT_NETWORK)

    def _hand_back(self) -> None:
        """SUMO drives again, in the lane the ego is in, from its speed."""
        v = self.sim.vehicle
        self.final_lane = v.getLaneID(self.vid)
        speed = max(0.0, self.takeover.state.vx)
        # The recovery law's force pulse may have taken it past its type's top speed; SUMO would
        # brake hard down to it in one step. It keeps the speed it has.
        v.setMaxSpeed(self.vid, max(self.max_speed, speed))
        v.setPreviousSpeed(self.vid, speed)
        v.setSpeedMode(self.vid, self.speed_mode)
        v.setLaneChangeMode(self.vid, self.lane_change_mode)
        v.setSpeed(self.vid, -1.0)
        self.driving = False

    def _gone(self, status: str) -> None:
        self.status = status
        self.driving = False
        self.present = False
        if self.vid in self.sim.vehicle.getIDList():
            # Off the road it is out of the traffic: take it out of SUMO (and its subscription,
            # which SUMO would otherwise fail to serve next step).
            self.final_lane = self.sim.vehicle.getLaneID(self.vid)
            self.sim.vehicle.unsubscribeContext(self.vid, tc.CMD_GET_VEHICLE_VARIABLE,
                                                self.neighbour_radius)
            self.sim.vehicle.remove(self.vid)

    def finish(self) -> None:
        """At the end of the simulation, before SUMO closes: the lane the ego ends in."""
        if self.final_lane is None and self.present:
            self.final_lane = self.sim.vehicle.getLaneID(self.vid)

    def metrics(self, ssm_min_ttc: float | None) -> dict[str, object]:
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        n = self.neighbourhood
        record.update({
            "vehicle": self.vid,
            "impact_time_s": self.impact_time,
            "vx0_mps": self.takeover.start.vx,
            "lane_at_impact": self.lane_at_impact,
            "lane_at_end": self.final_lane,
            # The lane at the impact, or where it leads along the route (DESIGN §2).
            "back_in_original_lane": self.final_lane in self.route.lanes,
            **n.contacts.record(),
            "min_ttc_s": ssm_min_ttc,
            "max_neighbour_decel_mps2": n.max_decel_mps2,
        })
        return record


def run_sumo(scenario: Scenario, folder: Path, source: str) -> list[EgoRun]:
    """Run the whole simulation, writing SUMO's outputs into ``folder``."""
    events = scenario.collision if isinstance(scenario.collision, list) else [scenario.collision]
    watched = [e.vehicle for e in events]
    sim = host.start(scenario, folder, watched, source)
    try:
        runs = _loop(sim, scenario, source)
        for run in runs:
            run.finish()
        return runs
    finally:
        sim.close()


def _loop(sim: ModuleType, scenario: Scenario, source: str) -> list[EgoRun]:
    dt = scenario.sumo.step_length
    pending = sorted(scenario.collisions(), key=lambda e: e.time)
    watched = {e.vehicle for e in pending}
    arrived: dict[str, float] = {}
    runs: list[EgoRun] = []
    while True:
        sim.simulationStep()
        # The time SUMO's outputs give the state now reported, on the grid of steps.
        label = round(round((sim.simulation.getTime() - dt) / dt) * dt, 9)
        for vid in watched.intersection(sim.simulation.getArrivedIDList()):
            arrived.setdefault(vid, label)
        contacts = _sumo_contacts(sim, runs)
        for run in runs:
            run.observe(label, contacts.get(run.vid, set()))
        while pending and pending[0].time <= label + 0.5 * dt:
            event = pending.pop(0)
            if event.vehicle not in sim.vehicle.getIDList():
                raise InputError(_absent(source, event, scenario, arrived, sim))
            runs.append(EgoRun(sim, scenario, event, label))
        for run in runs:
            run.drive()
        if label + dt >= scenario.sumo.end - 0.5 * dt or sim.simulation.getMinExpectedNumber() == 0:
            break
    if pending:
        raise InputError(_absent(source, pending[0], scenario, arrived, sim))
    return runs


def _sumo_contacts(sim: ModuleType, runs: list[EgoRun]) -> dict[str, set[str]]:
    """SUMO's own collisions this step, as the partners of each ego."""
    contacts: dict[str, set[str]] = {}
    if not runs:
        return contacts
    egos = {r.vid for r in runs}
    for c in sim.simulation.getCollisions():
        if c.collider in egos:
            contacts.setdefault(c.collider, set()).add(c.victim)
        if c.victim in egos:
            contacts.setdefault(c.victim, set()).add(c.collider)
    return contacts


def _absent(source: str, event: CollisionSection, scenario: Scenario, arrived: dict,
            sim: ModuleType) -> str:
    """Why the vehicle to strike is not there at the impact time, for the error message."""
    vid, t = event.vehicle, event.time
    where = f"{source}: collision.vehicle = {vid!r}: expected a vehicle driving at {t:g} s"
    if vid in arrived:
        return f"{where}; it arrived at {arrived[vid]:g} s"
    departs = _route_vehicles(scenario)
    if vid in departs or vid in sim.simulation.getPendingVehicles():
        depart = departs.get(vid)
        return (f"{where}; it has not departed yet"
                + (f" (depart = {depart})" if depart is not None else " (insertion delayed)"))
    known = sorted(set(departs) | set(sim.vehicle.getIDList()))
    close = difflib.get_close_matches(vid, known, n=3)
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    return f"{where}; there is no such vehicle in the routes{hint}"


def _route_vehicles(scenario: Scenario) -> dict[str, str]:
    """Vehicles and trips in the route files, with their depart times."""
    routes = scenario.sumo.routes
    found: dict[str, str] = {}
    for path in [routes] if isinstance(routes, str) else routes:
        for element in ET.parse(path).getroot().iter():
            if element.tag in ("vehicle", "trip") and "id" in element.attrib:
                found[element.attrib["id"]] = element.attrib.get("depart", "?")
    return found


def ssm_min_ttc(path: Path, vehicle: str, since: float) -> float | None:
    """The least TTC of the vehicle's conflicts from ``since`` on, from SUMO's SSM output."""
    if not path.exists():
        return None
    best: float | None = None
    for conflict in ET.parse(path).getroot().iter("conflict"):
        if vehicle not in (conflict.get("ego"), conflict.get("foe")):
            continue
        for m in conflict.iter("minTTC"):
            value, time = m.get("value"), m.get("time")
            if value in (None, "NA") or time in (None, "NA") or float(time) < since - 1e-9:
                continue
            if best is None or float(value) < best:
                best = float(value)
    return best

