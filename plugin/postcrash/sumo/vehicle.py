"""A vehicle postcrash drives in SUMO: a ``DrivenVehicle`` (driven.py) with SUMO's view of it,
read from TraCI at the impact and placed back with ``moveToXY`` every step; handed back to
SUMO's own driver, held as a stopped wreck, or taken out of the simulation when it leaves the
road or the network (DESIGN §3.9, §7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import traci.constants as tc
from traci.exceptions import TraCIException

from postcrash.contacts import ContactLog
from postcrash.control import ControlSpec
from postcrash.driven import (
    OUTCOME_DRIVING,
    OUTCOME_LEFT_ROAD,
    STATUS_LEFT_ROAD,
    DrivenVehicle,
    takeover_for,
)
from postcrash.geometry import corners
from postcrash.path import ReferencePath
from postcrash.scenario import CollisionSection, Scenario
from postcrash.sumo.blocking import Blockers, Lane, Own, Sight, is_blocker
from postcrash.sumo.frames import from_sumo, to_sumo
from postcrash.sumo.route_path import route_path
from postcrash.sumo.window import STATUS_TRUNCATED
from postcrash.takeover import EgoState
from postcrash.vehicle import VehicleParams

STATUS_LEFT_NETWORK = "left_network"
OUTCOME_LEFT_NETWORK = "left_network"
_UNBOUNDED_SPEED = 1e3  # m/s
# The path reaches this far beyond where the ego would be at the end of the recovery at its
# speed at the impact (a recovery law may speed it up).
PATH_MARGIN_M = 200.0

_NEIGHBOUR_VARS = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_LENGTH, tc.VAR_WIDTH,
                   tc.VAR_ACCELERATION, tc.VAR_SPEED, tc.VAR_SPEED_LAT]


@dataclass
class Neighbourhood:
    """What the traffic around one ego does from the impact on."""

    contacts: ContactLog = field(default_factory=ContactLog)
    max_decel_mps2: float = 0.0

    def observe(self, label: float, ego: tuple[float, float, float, float, float],
                neighbours: dict) -> None:
        """One step: ego = (x, y, ψ, length, width) of its CG; neighbours as SUMO reports them.
        The contacts are postcrash's, of the rectangles: SUMO's own collision warnings
        (lane-based: a car off its lane touches the one it is beside) stay in its
        collisions.xml."""
        others = []
        for vid, v in neighbours.items():
            if is_blocker(vid):
                continue  # a wreck's stand-in on a lane it covers: no traffic (blocking.py)
            self.max_decel_mps2 = max(self.max_decel_mps2, -v[tc.VAR_ACCELERATION])
            length = v[tc.VAR_LENGTH]
            x, y, psi = from_sumo(*v[tc.VAR_POSITION], v[tc.VAR_ANGLE], 0.5 * length)
            others.append((vid, x, y, psi, length, v[tc.VAR_WIDTH]))
        self.contacts.observe(label, ego, others)


class EgoRun(DrivenVehicle):
    """One vehicle postcrash drives in SUMO: the shared DrivenVehicle plus SUMO's view of it."""

    def __init__(self, sim, scenario: Scenario, event: CollisionSection, label: float,
                 step_length: float, *, vid: str | None = None,
                 start: EgoState | None = None, vehicle: VehicleParams | None = None,
                 control: ControlSpec | None = None, touching: tuple[str, ...] = (),
                 restart: EgoRun | None = None) -> None:
        """The struck vehicle ``event.vehicle`` from its state in SUMO (``vid`` another one;
        ``start`` the state postcrash starts it from, a striker's after its impact;
        ``vehicle`` and ``control`` its model's and controller, the scenario's by default;
        ``touching`` the vehicles it is in contact with at the start: not a secondary
        collision while they stay so; ``restart`` the vehicle's earlier run, if postcrash
        drove it before: a wreck or a car handed back, struck again)."""
        self.sim, self.vid, self.event = sim, vid or event.vehicle, event
        self.impact_time = label
        v = sim.vehicle
        self.length, self.width = v.getLength(self.vid), v.getWidth(self.vid)
        s = scenario.sumo
        self.cg_to_front = cg_to_front(scenario, self.length)
        x, y, psi = from_sumo(*v.getPosition(self.vid), v.getAngle(self.vid), self.cg_to_front)
        self.lane_at_impact = v.getLaneID(self.vid)
        speed = v.getSpeed(self.vid)
        start = start or EgoState(vx=speed, vy=event.vy0, wz=event.wz0, x=x, y=y, psi=psi)
        # The vehicle's lane along its route for the whole recovery, and the road's edges
        # beside it.
        reach = scenario.duration * max(speed, abs(start.vx)) + PATH_MARGIN_M
        self.route = route_path(sim, self.vid, reach)
        self.reference = self.route.path
        # The lanes of the edges the path runs along (what the run's plot draws).
        edges = dict.fromkeys(sim.lane.getEdgeID(lane) for lane in self.route.lanes
                              if not lane.startswith(":"))
        self.road = [(sim.lane.getShape(lane), sim.lane.getWidth(lane)) for edge in edges
                     for lane in (f"{edge}_{i}" for i in range(sim.edge.getLaneNumber(edge)))]
        takeover = takeover_for(scenario, start, self.reference, vehicle=vehicle,
                                control=control)
        super().__init__(self.vid, takeover, self.length, self.width, handback=event.handback)
        self.speed_mode = v.getSpeedMode(self.vid)
        self.lane_change_mode = v.getLaneChangeMode(self.vid)
        self.max_speed = v.getMaxSpeed(self.vid)
        if restart is not None:  # SUMO's own settings are those before postcrash's first run
            self.speed_mode, self.lane_change_mode = restart.speed_mode, restart.lane_change_mode
            self.max_speed = restart.max_speed
        v.setSpeedMode(self.vid, 0)
        v.setLaneChangeMode(self.vid, 0)
        # SUMO caps the speed it reports at the vehicle's top speed; the model is not bound by it.
        v.setMaxSpeed(self.vid, _UNBOUNDED_SPEED)
        self.neighbour_radius = s.neighbour_radius
        v.subscribeContext(self.vid, tc.CMD_GET_VEHICLE_VARIABLE, s.neighbour_radius,
                           _NEIGHBOUR_VARS)
        self.step_length = step_length
        self._traci_error = getattr(sim, "TraCIException", TraCIException)
        self.present = True  # still in the simulation
        self.final_lane: str | None = None
        self.neighbourhood = Neighbourhood()
        for other in touching:
            self.neighbourhood.contacts.touching(other, label)
        self._lanes: dict[str, tuple[ReferencePath | None, bool]] = {}
        self.neighbours: dict = {}
        self.held: tuple[float, float, float] | None = None  # a wreck's pose (SUMO's frame)
        self.left_road_s: float | None = None  # s after its impact its CG left the road
        self._vx_before = start.vx  # the model's vx at the start of the step placed
        self._stop_pending = False
        self._blockers: Blockers | None = None  # on the other lanes its body covers
        self.sight = Sight(s.neighbour_radius)  # who has it ahead, while a wreck

    def ego_pose(self) -> tuple[float, float, float]:
        """The CG pose: the model's while it drives, SUMO's after the handback."""
        if self.driving:
            st = self.takeover.state
            return st.x, st.y, st.psi
        return from_sumo(*self.sim.vehicle.getPosition(self.vid),
                         self.sim.vehicle.getAngle(self.vid), self.cg_to_front)

    def observe(self, label: float, driven: set[str] = frozenset()) -> None:
        """After a SUMO step: the traffic around the ego, and whether it is still on the road
        (``driven``: the vehicles postcrash drives now)."""
        if not self.present or not self.active:
            return
        if self.vid not in self.sim.vehicle.getIDList():
            if self.driving or self.held is not None:
                self._gone(STATUS_LEFT_NETWORK)
            else:  # handed back, SUMO drove it to its route's end: its record stands
                self.present = False
            return
        neighbours = dict(self.sim.vehicle.getContextSubscriptionResults(self.vid))
        neighbours.pop(self.vid, None)
        self.neighbours = neighbours
        self.neighbourhood.observe(label, (*self.ego_pose(), self.length, self.width),
                                   neighbours)
        if self.held is not None:
            self.sight.observe(self.sim, label, list(neighbours),
                               {self.vid, *self.blockers.ids}, driven)
        if self.driving:
            st = self.takeover.state
            if self._past_a_dead_end(st.x, st.y):
                self._gone(STATUS_LEFT_NETWORK)
            elif self.route.off_road(st.x, st.y, st.psi):
                if self.status is None:
                    self.status = STATUS_LEFT_ROAD
                    self.left_road_s = self.takeover.t
                # Its body wholly off the road, it is out of the traffic (SUMO cannot place a
                # vehicle far from its lanes); until then it stays, driven on: it may come
                # back, or come to rest beside the road.
                if self.route.off_road(st.x, st.y, st.psi, 0.5 * math.hypot(self.length,
                                                                             self.width)):
                    self._gone(STATUS_LEFT_ROAD)

    def _past_a_dead_end(self, x: float, y: float) -> bool:
        """SUMO keeps a moved vehicle on its last lane wherever it is put, so the end of the
        network is ours to see: the CG past the end of a lane that leads nowhere."""
        lane = self.sim.vehicle.getLaneID(self.vid)
        if not lane:
            # SUMO maps a car turned across the road to no lane: the end of the network is
            # past the end of its route's lanes, where they lead nowhere.
            lane = self.route.lanes[-1]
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
        if self.prepare():
            self.takeover.advance(self.step_length)
        self.place()

    def prepare(self) -> bool:
        """Before a step: whether postcrash drives the vehicle through it (``settle``: at the
        end of its recovery it may be handed back to SUMO, or held as a wreck)."""
        self.settle()
        if not self.driving:
            return False
        self._vx_before = self.takeover.state.vx
        return True

    def off_road(self) -> bool:
        st = self.takeover.state
        return self.route.off_road(st.x, st.y, st.psi)

    @property
    def blockers(self) -> Blockers:
        """Its blockers (blocking.py), on the lanes of the edges its path runs along."""
        if self._blockers is None:
            edges = dict.fromkeys(self.sim.lane.getEdgeID(lane) for lane in self.route.lanes
                                  if not lane.startswith(":"))
            lanes = [Lane.read(self.sim, f"{edge}_{i}") for edge in edges
                     for i in range(self.sim.edge.getLaneNumber(edge))]
            self._blockers = Blockers(self.sim, self.vid, lanes, self._traci_error)
        return self._blockers

    def _clear_blockers(self) -> None:
        if self._blockers is not None:
            self._blockers.clear()

    def outline(self) -> list[tuple[float, float]]:
        """Its rectangle where the model has it (world frame)."""
        st = self.takeover.state
        return corners(st.x, st.y, st.psi, self.length, self.width)

    def hold(self) -> None:
        """A wreck: held at its pose, at rest, for the rest of the simulation; SUMO's traffic
        sees a stopped vehicle."""
        st = self.takeover.state
        self.held = to_sumo(st.x, st.y, st.psi, self.cg_to_front)
        super().hold()
        self.sim.vehicle.setSpeed(self.vid, 0.0)
        self._stop_pending = True

    def release(self) -> None:
        """A wreck struck again: no longer held (postcrash drives it afresh)."""
        if self.held is None:
            return
        self.held = None
        self._clear_blockers()
        try:
            if self.sim.vehicle.isStopped(self.vid):
                self.sim.vehicle.resume(self.vid)
        except self._traci_error:
            pass

    def place(self) -> None:
        """After the model's step: the vehicle where the model has it, for SUMO's next step
        (a wreck where it is held)."""
        if self.held is not None and self.present:
            xf, yf, angle = self.held
            v = self.sim.vehicle
            try:
                if self._stop_pending:
                    # A stopped vehicle, not one at speed 0: SUMO's traffic changes lanes
                    # around a stop strategically, well before it (SUMO issue 18031).
                    self._stop_pending = False
                    lane = v.getLaneID(self.vid)
                    own = None  # on no lane SUMO's traffic sees: blockers on every one
                    if lane and not lane.startswith(":"):
                        pos = v.getLanePosition(self.vid)
                        v.setStop(self.vid, v.getRoadID(self.vid), pos=pos,
                                  laneIndex=v.getLaneIndex(self.vid), duration=1e6,
                                  startPos=max(0.0, pos - 2.0))
                        v.setSpeed(self.vid, -1.0)
                        own = Own(lane, pos, v.getLateralLanePosition(self.vid), self.length,
                                  self.width)
                    # The other lanes its body covers see it by its blockers.
                    self.blockers.stop(self.outline(), own)
                # Every step at its pose: a stop alone lets SUMO turn it along its lane.
                v.moveToXY(self.vid, "", -1, xf, yf, angle, keepRoute=2)
                v.setPreviousSpeed(self.vid, 0.0)
            except self._traci_error:
                self._gone(STATUS_LEFT_NETWORK)
            return
        if not self.driving:
            return
        vx_before = self._vx_before
        st = self.takeover.state
        xf, yf, angle = to_sumo(st.x, st.y, st.psi, self.cg_to_front)
        try:
            # keepRoute=2: exactly here, off-lane too; the route is kept where possible.
            self.sim.vehicle.moveToXY(self.vid, "", -1, xf, yf, angle, keepRoute=2)
            # moveToXY leaves SUMO's speed of the vehicle as it was; its followers brake for
            # the speed SUMO reports, so report the model's (along the vehicle's heading).
            self.sim.vehicle.setPreviousSpeed(self.vid, max(0.0, st.vx),
                                              (st.vx - vx_before) / self.step_length)
        except self._traci_error:
            self._gone(STATUS_LEFT_NETWORK)
            return
        # Slower than the traffic of another lane its body covers: seen there too.
        c, sn = math.cos(st.psi), math.sin(st.psi)
        self.blockers.follow(self.impact_time + self.takeover.t, self.outline(),
                             (st.vx * c - st.vy * sn, st.vx * sn + st.vy * c),
                             self.sim.vehicle.getLaneID(self.vid))

    def hand_back(self) -> None:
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
        self._clear_blockers()
        super().hand_back()

    def _gone(self, status: str) -> None:
        self.status = status
        self.outcome = OUTCOME_LEFT_ROAD if status == STATUS_LEFT_ROAD else OUTCOME_LEFT_NETWORK
        self.driving = False
        self.held = None
        self.present = False
        self._clear_blockers()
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
        if self._blockers is not None and not self._blockers.stopped:
            self._blockers.clear()  # no longer moved with it: they would drive on alone
        if self.outcome is None:
            self.outcome = OUTCOME_DRIVING

    def trajectory(self) -> dict[str, np.ndarray]:
        """The run's log, the columns of ``trajectory.parquet``."""
        return self.takeover.columns()

    def metrics(self, ssm_min_ttc: float | None = None) -> dict[str, object]:
        record = self.takeover.metrics()
        tk = self.takeover
        window = min(tk.t, tk.duration)
        if self.active and self.present and self.driving and \
                window < tk.duration - 0.5 * self.step_length:
            # The simulation ended inside its window (metrics.allow_truncated, or a vehicle
            # struck late): what ran is no verdict.
            record["status"], record["recovered"] = STATUS_TRUNCATED, None
            record["time_to_recovery_s"] = None
            record["recovered_reason"] = (f"the simulation ended {window:g} s into the "
                                          f"{tk.duration:g} s window")
        if self.status is not None:
            record["status"] = self.status
        n = self.neighbourhood
        record.update({
            "vehicle": self.vid,
            "length_m": self.length, "width_m": self.width, "cg_to_front_m": self.cg_to_front,
            "outcome": self.outcome,
            "left_road_s": self.left_road_s,
            "impact_time_s": self.impact_time,
            "duration_s": tk.duration,
            "window_s": round(window, 9),  # what ran of it: less where the vehicle left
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



def cg_to_front(scenario: Scenario, length: float) -> float:
    s = scenario.sumo
    return s.cg_to_front if s is not None and s.cg_to_front is not None else 0.5 * length


