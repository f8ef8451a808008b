"""A recovery inside a SUMO simulation: a ``traci.StepListener`` that, at the impact, takes
the struck vehicle from SUMO, drives it with the model and writes its pose back every SUMO
step, so that the traffic around it reacts (DESIGN §7). ``attach`` adds one to a simulation
the user runs (libsumo, traci or a labelled TraCI connection); ``postcrash run`` uses the same.

SUMO's clock (DESIGN §2, §6): after the ``simulationStep()`` that moves ``getTime()`` to
T + Δt, TraCI reports the state that SUMO's outputs label T; a ``moveToXY`` takes effect in the
next step. So an impact at T starts from the state read right after that step, and the pose the
model reaches k·Δt after the impact is what the outputs label T + k·Δt.
"""

from __future__ import annotations

import difflib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import traci.constants as tc
from traci import StepListener
from traci.exceptions import TraCIException

from postcrash import impact
from postcrash.contacts import ContactLog
from postcrash.control import ControlSpec
from postcrash.errors import InputError
from postcrash.impact import Impact
from postcrash.path import ReferencePath
from postcrash.scenario import CollisionSection, Scenario, from_keywords
from postcrash.scene import (
    AT_REST_MPS,
    OUTCOME_DRIVING,
    OUTCOME_HANDED_BACK,
    OUTCOME_LEFT_ROAD,
    OUTCOME_STOPPED,
    Driven,
    HostBody,
    Scene,
    drivable_now,
    impacts_summary,
    primary_record,
)
from postcrash.sumo.frames import from_sumo, to_sumo
from postcrash.sumo.route_path import route_path
from postcrash.sumo.window import STATUS_TRUNCATED, attached_end, check_windows
from postcrash.takeover import EgoState, Takeover
from postcrash.vehicle import VehicleParams

STATUS_LEFT_ROAD = "left_road"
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
            self.max_decel_mps2 = max(self.max_decel_mps2, -v[tc.VAR_ACCELERATION])
            length = v[tc.VAR_LENGTH]
            x, y, psi = from_sumo(*v[tc.VAR_POSITION], v[tc.VAR_ANGLE], 0.5 * length)
            others.append((vid, x, y, psi, length, v[tc.VAR_WIDTH]))
        self.contacts.observe(label, ego, others)


class EgoRun:
    """One struck vehicle: the shared Takeover object plus SUMO's view of the vehicle."""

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
        self.cg_to_front = _cg_to_front(scenario, self.length)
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
        self.takeover = Takeover(
            vehicle=vehicle or scenario.vehicle.params(), model=scenario.model.name,
            control=control or scenario.control.spec(), start=start,
            substep=scenario.substep, log_interval=scenario.log_interval,
            duration=scenario.duration, reference=self.reference,
            thresholds=scenario.metrics.thresholds(), min_speed=scenario.model.min_speed,
            tyres=scenario.model.tyres)
        self.speed_mode = v.getSpeedMode(self.vid)
        self.lane_change_mode = v.getLaneChangeMode(self.vid)
        self.max_speed = v.getMaxSpeed(self.vid)
        self.earlier: list[EgoRun] = []
        if restart is not None:  # SUMO's own settings are those before postcrash's first run
            self.speed_mode, self.lane_change_mode = restart.speed_mode, restart.lane_change_mode
            self.max_speed = restart.max_speed
            self.earlier = [*restart.earlier, restart]
        v.setSpeedMode(self.vid, 0)
        v.setLaneChangeMode(self.vid, 0)
        # SUMO caps the speed it reports at the vehicle's top speed; the model is not bound by it.
        v.setMaxSpeed(self.vid, _UNBOUNDED_SPEED)
        self.neighbour_radius = s.neighbour_radius
        v.subscribeContext(self.vid, tc.CMD_GET_VEHICLE_VARIABLE, s.neighbour_radius,
                           _NEIGHBOUR_VARS)
        self.step_length = step_length
        self._traci_error = getattr(sim, "TraCIException", TraCIException)
        self.handback = event.handback
        self.driving = True  # postcrash drives it (until handback, or it leaves)
        self.present = True  # still in the simulation
        self.status: str | None = None
        self.final_lane: str | None = None
        self.neighbourhood = Neighbourhood()
        for other in touching:
            self.neighbourhood.contacts.touching(other, label)
        self._lanes: dict[str, tuple[ReferencePath | None, bool]] = {}
        self.body = Driven(self.vid, self.takeover, self.length, self.width)
        self.neighbours: dict = {}
        self.held: tuple[float, float, float] | None = None  # a wreck's pose (SUMO's frame)
        self.outcome: str | None = None
        self.left_road_s: float | None = None  # s after its impact its CG left the road
        self._vx_before = start.vx  # the model's vx at the start of the step placed
        self._stop_pending = False
        self.active = True  # false once the vehicle, struck again, has a run of its own

    def ego_pose(self) -> tuple[float, float, float]:
        """The CG pose: the model's while it drives, SUMO's after the handback."""
        if self.driving:
            st = self.takeover.state
            return st.x, st.y, st.psi
        return from_sumo(*self.sim.vehicle.getPosition(self.vid),
                         self.sim.vehicle.getAngle(self.vid), self.cg_to_front)

    def observe(self, label: float) -> None:
        """After a SUMO step: the traffic around the ego, and whether it is still on the road."""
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
        """Before a step: whether postcrash drives the vehicle through it. At the end of its
        recovery a drivable vehicle (recovered) is handed back to SUMO; one that is not is
        driven on until it comes to rest, then held there as a wreck (DESIGN §3.9)."""
        if not self.driving:
            return False
        if self.handback and self.takeover.finished:
            if self._recovered() or drivable_now(self.takeover):
                self._hand_back()
                return False
            st = self.takeover.state
            if math.hypot(st.vx, st.vy) <= AT_REST_MPS:
                self._hold()
                return False
        self._vx_before = self.takeover.state.vx
        return True

    def _recovered(self) -> bool:
        if not hasattr(self, "_recovered_at_end"):
            self._recovered_at_end = bool(self.takeover.metrics()["recovered"])
        return self._recovered_at_end

    def _hold(self) -> None:
        """A wreck: held at its pose, at rest, for the rest of the simulation; SUMO's traffic
        sees a stopped vehicle."""
        st = self.takeover.state
        self.held = to_sumo(st.x, st.y, st.psi, self.cg_to_front)
        self.driving = False
        self.outcome = OUTCOME_LEFT_ROAD if self.route.off_road(st.x, st.y, st.psi) \
            else OUTCOME_STOPPED
        self.sim.vehicle.setSpeed(self.vid, 0.0)
        self._stop_pending = True

    def wreck(self) -> HostBody:
        """A wreck as the scene sees it: at rest where it is held."""
        st = self.takeover.state
        m, iz = self.takeover.vehicle.m, self.takeover.vehicle.iz
        return HostBody(self.vid, st.x, st.y, st.psi, 0.0, 0.0, 0.0, self.length, self.width,
                        m, iz)

    def release(self) -> None:
        """A wreck struck again: no longer held (postcrash drives it afresh)."""
        if self.held is None:
            return
        self.held = None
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
                    if lane and not lane.startswith(":"):
                        pos = v.getLanePosition(self.vid)
                        v.setStop(self.vid, v.getRoadID(self.vid), pos=pos,
                                  laneIndex=v.getLaneIndex(self.vid), duration=1e6,
                                  startPos=max(0.0, pos - 2.0))
                        v.setSpeed(self.vid, -1.0)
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
        self.outcome = OUTCOME_HANDED_BACK

    def _gone(self, status: str) -> None:
        self.status = status
        self.outcome = OUTCOME_LEFT_ROAD if status == STATUS_LEFT_ROAD else OUTCOME_LEFT_NETWORK
        self.driving = False
        self.held = None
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
        if self.outcome is None:
            self.outcome = OUTCOME_DRIVING

    def trajectory(self) -> dict[str, np.ndarray]:
        """The run's log, the columns of ``trajectory.parquet``."""
        from postcrash.runner import TRAJECTORY_COLUMNS

        tr = self.takeover.trajectory()
        return {name: tr[name] for name in TRAJECTORY_COLUMNS}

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


class Recovery(StepListener):
    """One struck vehicle's recovery, driven by the simulation's own steps: a
    ``traci.StepListener``. Until the impact it waits; at the impact it takes the vehicle from
    SUMO; every step after it reads SUMO and writes the model's pose back; at the end of the
    recovery it hands the vehicle back to SUMO and leaves the simulation's listeners.
    ``finished``, ``metrics()`` (the record of ``metrics.json``) and ``trajectory()`` (the
    columns of ``trajectory.parquet``) give the results."""

    def __init__(self, sim, scenario: Scenario, event: CollisionSection, source: str,
                 route_files: list[str] = ()) -> None:
        self.sim, self.scenario, self.event, self.source = sim, scenario, event, source
        self.vehicle, self.time = event.vehicle, event.time
        self._dt = sim.simulation.getDeltaT()
        self._route_files = list(route_files)
        self._arrived: dict[str, float] = {}
        self._label: float | None = None
        self.run: EgoRun | None = None
        self.striker: EgoRun | None = None  # a striker vehicle postcrash drives too
        self.impact: Impact | None = None  # the impact from a striker (DESIGN §3.7)
        self.min_ttc_s: float | None = None  # from SUMO's SSM output, when the run has one
        self.end_time: float | None = None  # when the recovery finished
        # The simulation's last step, where one is known (``postcrash run``): nothing is placed
        # after it. libsumo keeps a vehicle moved by moveToXY for the next step past its
        # close, and the next simulation in the process dies of it (a segfault: libsumo 1.28).
        self.last_label: float | None = None
        self._listening = True
        c = scenario.contacts
        self.scene = Scene(restitution=c.restitution, friction=c.friction,
                           substep=scenario.substep,
                           check_steps=max(1, round(0.01 / scenario.substep)))
        self.struck: dict[str, EgoRun] = {}  # host vehicles taken over at a contact
        self._headings: dict[str, tuple[float, float]] = {}  # a host vehicle's last (t, ψ)
        self._inertia: dict[str, tuple[float, float]] = {}

    @property
    def started(self) -> bool:
        return self.run is not None

    @property
    def finished(self) -> bool:
        """The recovery is over: handed back to SUMO, or the vehicle left the road or the
        network (without a handback: the recovery's duration is over, postcrash drives on)."""
        return self.run is not None and all(
            not run.driving or (not run.handback and run.takeover.finished)
            for run in self._runs())

    def _runs(self) -> list[EgoRun]:
        """The runs that drive or hold a vehicle now."""
        return [r for r in (self.run, self.striker, *self.struck.values())
                if r is not None and r.active]

    def step(self, t: float = 0.0) -> bool:
        """After each ``simulationStep()``: whether to stay among the simulation's listeners."""
        label = _label(self.sim, self._dt)
        if self._label is not None and label > self._label + 1.5 * self._dt and (
                self.run is not None or label > self.time + 0.5 * self._dt):
            raise RuntimeError(
                f"{self.source}: the simulation went from {self._label:g} s to {label:g} s in "
                f"one simulationStep() call, past the recovery of {self.vehicle!r} (impact at "
                f"{self.time:g} s): call simulationStep() without a target time while a "
                "recovery runs, so that postcrash places the vehicle every step")
        self._label = label
        if self.run is None:
            if self.vehicle in self.sim.simulation.getArrivedIDList():
                self._arrived.setdefault(self.vehicle, label)
            if label < self.time - 0.5 * self._dt:
                return True
            if self.vehicle not in self.sim.vehicle.getIDList():
                raise InputError(self.absent())
            if self.event.striker is None:
                self.run = EgoRun(self.sim, self.scenario, self.event, label, self._dt)
            else:
                self._strike(label)
        else:
            for run in self._runs():
                run.observe(label)
        self._drive(label)
        if self.finished and not any(run.driving for run in self._runs()):
            if self.end_time is None:
                self.end_time = label
            if any(run.held is not None for run in self._runs()):
                return True  # the wrecks stay where they are, to the end
            for run in self._runs():
                run.finish()
            self._listening = False  # the simulation drops the listener on this answer
            return False
        return True

    def _drive(self, label: float) -> None:
        """One SUMO step of every vehicle postcrash drives: through the scene, where every
        contact is an impact (DESIGN §3.9), or each on its own with ``contacts.enabled``
        false; then each placed for SUMO's next step."""
        driving = [run for run in self._runs() if run.prepare()]
        if not self.scenario.contacts.enabled:
            for run in driving:
                run.takeover.advance(self._dt)
        else:
            self.scene.driven = {run.vid: run.body for run in driving}
            held = [run for run in self._runs() if run.held is not None and run.present]
            n = round(self._dt / self.scenario.substep)
            self.scene.step(label, n, self._hosts(label, driving + held), self._take_over,
                            watched=[run.wreck() for run in held])
        if self.last_label is not None and label >= self.last_label - 0.5 * self._dt:
            return
        for run in self._runs():
            run.place()

    def _hosts(self, label: float, driving: list[EgoRun]) -> list[HostBody]:
        """SUMO's vehicles around those postcrash drives, at their poses now, moving on at
        their speed along their heading and sideways (the sublane model's) and at the yaw
        rate of their last step."""
        seen: dict[str, HostBody] = {}
        ours = {run.vid for run in self._runs() if run.driving or run.held is not None}
        # The neighbours are SUMO's report of its step; a vehicle may have left since (one
        # postcrash drove, taken off the road by its run's observe, or by another recovery's).
        present = set(self.sim.vehicle.getIDList())
        for run in driving:
            for vid, v in run.neighbours.items():
                if vid in ours or vid in seen or vid not in present:
                    continue
                length, width = v[tc.VAR_LENGTH], v[tc.VAR_WIDTH]
                x, y, psi = from_sumo(*v[tc.VAR_POSITION], v[tc.VAR_ANGLE], 0.5 * length)
                last = self._headings.get(vid)
                wz = 0.0
                if last is not None and label - last[0] <= 1.5 * self._dt:
                    wz = math.remainder(psi - last[1], 2.0 * math.pi) / (label - last[0])
                self._headings[vid] = (label, psi)
                speed, lateral = v[tc.VAR_SPEED], v[tc.VAR_SPEED_LAT]
                c, sn = math.cos(psi), math.sin(psi)
                if vid not in self._inertia:
                    mass = self.sim.vehicle.getMass(vid)
                    self._inertia[vid] = (mass, mass * (length**2 + width**2) / 12.0)
                mass, iz = self._inertia[vid]
                seen[vid] = HostBody(vid, x, y, psi, speed * c - lateral * sn,
                                     speed * sn + lateral * c, wz, length, width, mass, iz)
        return list(seen.values())

    def _take_over(self, body: HostBody, t: float, state: EgoState) -> Driven:
        """A SUMO vehicle struck at time t: postcrash's from now on, from its state after the
        impulse, under ``contacts.control`` (a wreck or a car handed back struck again is
        taken over afresh)."""
        params = self.scenario.vehicle.params().with_overrides(m=body.mass, iz=body.iz)
        old = next((r for r in self._runs() if r.vid == body.vid), None)
        if old is not None:
            old.release()
            old.active = False  # its record stays; the new run drives the vehicle
        run = EgoRun(self.sim, self.scenario, self.event, round(t, 9), self._dt, vid=body.vid,
                     start=state, vehicle=params, control=self.scenario.contacts.control.spec(),
                     restart=old)
        self.struck[body.vid] = run
        return run.body

    def _strike(self, label: float) -> None:
        """The impact from the striker (DESIGN §3.7): from the ego's motion in SUMO and the
        striker's (a vehicle of the simulation's, or a virtual one), both vehicles' motion
        after it; a striker vehicle placed in contact, and driven by postcrash too."""
        striker, v, vid = self.event.striker, self.sim.vehicle, self.vehicle
        where = f"{self.source}: collision.striker"
        host: dict[str, float] = {}
        if striker.vehicle is not None:
            if striker.vehicle not in v.getIDList():
                raise InputError(f"{where}.vehicle = {striker.vehicle!r}: expected a vehicle "
                                 f"driving at {self.time:g} s; it is not in the simulation")
            host = {"mass": v.getMass(striker.vehicle), "length": v.getLength(striker.vehicle),
                    "width": v.getWidth(striker.vehicle), "speed": v.getSpeed(striker.vehicle)}
        params = self.scenario.vehicle.params()
        length, width = v.getLength(vid), v.getWidth(vid)
        # SUMO's vehicles have no yaw rate to speak of; their lateral speed is the sublane's.
        ego = impact.Body(params.m, params.iz, 0.0, 0.0, v.getSpeed(vid), v.getLateralSpeed(vid),
                          0.0)
        half = 0.5 * (length if striker.face in ("left", "right") else width)
        if abs(striker.offset_m) > half:
            raise InputError(f"{where}.offset_m = {striker.offset_m}: expected a point on the "
                             f"ego's {striker.face} face, within ±{half:g} m of its centre")
        try:
            self.impact = striker.strike(ego, length, width, **host)
        except impact.NoApproach as e:
            raise InputError(f"{where}: {e} (at {self.time:g} s)") from None
        after = self.impact.ego
        x, y, psi = from_sumo(*v.getPosition(vid), v.getAngle(vid), _cg_to_front(
            self.scenario, length))
        self._record_primary(label, x, y, psi, ego, striker.vehicle or "striker", length,
                             width)
        touching = (striker.vehicle,) if striker.vehicle is not None else ()
        self.run = EgoRun(self.sim, self.scenario, self.event, label, self._dt,
                          start=EgoState(after.vx, after.vy, after.wz, x, y, psi),
                          touching=touching)
        if striker.vehicle is None:
            return
        # The striker in contact: its leading front corner at P (impact.striker_body).
        self.striker = EgoRun(
            self.sim, self.scenario, self.event, label, self._dt, vid=striker.vehicle,
            start=EgoState(*self.impact.striker_in_world(x, y, psi, striker.heading_deg)),
            vehicle=params.with_overrides(m=self.impact.striker_before.mass,
                                          iz=self.impact.striker_before.iz),
            control=striker.control.spec(), touching=(vid,))

    def _record_primary(self, label: float, x: float, y: float, psi: float,
                        ego: impact.Body, striker: str, length: float, width: float) -> None:
        self.scene.impact(primary_record(self.impact, self.event.striker, x, y, psi, ego,
                                         self.vehicle, striker, length, width), label,
                          kind="primary")

    def close(self) -> None:
        """At the end of the simulation, before SUMO closes: the lane the vehicle ends in, and
        out of the simulation's listeners."""
        if self.run is not None:
            # Every run, those taken over after the others had ended too (a wreck struck
            # again, a car it pushes into): each ends as it is (``finish`` is idempotent).
            for run in self._runs():
                run.finish()
            if self.end_time is None:
                self.end_time = self._label
        if self._listening:
            self._listening = False
            self.sim.removeStepListener(self.getID())

    def metrics(self) -> dict[str, object]:
        """The recovery's record, as ``metrics.json`` has it."""
        if self.run is None:
            raise RuntimeError(f"{self.source}: the recovery of {self.vehicle!r} has not "
                               f"started: its impact is at {self.time:g} s")
        record = self.run.metrics(self.min_ttc_s)
        record["substep_s"] = self.scenario.substep  # the scenario's, or the step's default
        if self.impact is not None:
            record["impact"] = self.impact.record()
        if self.striker is not None:
            record["striker"] = self.striker.metrics()
        if self.scenario.contacts.enabled:
            record.update(impacts_summary(self.scene, self.vehicle))
            record["vehicles"] = [run.metrics() for run in self.struck.values()]
            secondary = [r for r in self.scene.records if r["impact"] == "secondary"
                         and self.vehicle in (r["vehicle_a"], r["vehicle_b"])]
            record["secondary_collisions"] = len(secondary)
            record["secondary_collision_events"] = [
                {"vehicle": r["vehicle_b"] if r["vehicle_a"] == self.vehicle
                 else r["vehicle_a"], "time_s": r["time_s"], "x": r["contact_x"],
                 "y": r["contact_y"]} for r in secondary]
        return record

    def collisions(self) -> list[dict[str, object]]:
        """Every impact of the run, the first included (the rows of ``collisions.parquet``)."""
        return list(self.scene.records)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The recovery's log, the columns of ``trajectory.parquet``."""
        if self.run is None:
            raise RuntimeError(f"{self.source}: the recovery of {self.vehicle!r} has not "
                               f"started: its impact is at {self.time:g} s")
        from postcrash.runner import TRAJECTORY_COLUMNS

        tr = self.run.takeover.trajectory()
        return {name: tr[name] for name in TRAJECTORY_COLUMNS}

    def striker_trajectory(self) -> dict[str, np.ndarray] | None:
        """A striker vehicle's log, the columns of ``trajectory.parquet``."""
        if self.striker is None:
            return None
        from postcrash.runner import TRAJECTORY_COLUMNS

        tr = self.striker.takeover.trajectory()
        return {name: tr[name] for name in TRAJECTORY_COLUMNS}

    def absent(self) -> str:
        """Why the vehicle to strike is not there at the impact time, for the error message."""
        vid, t = self.vehicle, self.time
        where = f"{self.source}: collision.vehicle = {vid!r}: expected a vehicle driving at {t:g} s"
        if vid in self._arrived:
            return f"{where}; it arrived at {self._arrived[vid]:g} s"
        departs = _route_vehicles(self._route_files)
        if vid in departs or vid in self.sim.simulation.getPendingVehicles():
            depart = departs.get(vid)
            return (f"{where}; it has not departed yet"
                    + (f" (depart = {depart})" if depart is not None
                       else " (insertion delayed)"))
        known = sorted(set(departs) | set(self.sim.vehicle.getIDList()))
        close = difflib.get_close_matches(vid, known, n=3)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        among = "the routes" if self._route_files else "the simulation"
        return f"{where}; there is no such vehicle in {among}{hint}"


ATTACH = "postcrash.sumo.attach"


def attach(sim, ego: str, time: float, **scenario: Any) -> Recovery:
    """Recover SUMO vehicle ``ego`` from an impact at simulation time ``time``, inside the
    caller's own simulation loop: a ``traci.StepListener`` added to ``sim``, driven by the
    caller's ``simulationStep()`` calls.

    Every other scenario key is a keyword with the names, defaults and validation of a
    scenario file: top-level keys as they are (``duration=20.0``; ``substep`` by default the
    longest of at most 1 ms that divides the simulation's step, the log interval and the
    control period: 1 ms at a step of whole milliseconds with their defaults), sections as dicts
    (``collision={"vy0": 2.0, "wz0": 0.1}``, ``control={"kind": "feedback"}``,
    ``vehicle={...}``, ``model={...}``, ``metrics={...}``, ``sumo={"cg_to_front": ...}``).
    While a recovery runs, step one step at a time (``simulationStep()`` without a target
    time); several recoveries may run in one simulation, one ``attach`` each.

    Args:
        sim (module): The ``libsumo`` module, the ``traci`` module or a labelled TraCI connection
            (``traci.getConnection(label)``), its simulation started with
            ``--collision.action warn``.
        ego: The SUMO id of the vehicle struck.
        time: The impact's simulation time, s: a whole number of steps, not in the past.
        **scenario: The scenario's keys (see the scenario key reference), but ``backend``,
            ``name`` and ``collision``'s ``vehicle`` and ``time``.

    Returns:
        The recovery, already added to ``sim``'s step listeners: ``finished`` says when it
        is over (handed back to SUMO, or the vehicle left the road), ``metrics()`` is the
        record of ``metrics.json`` and ``trajectory()`` the columns of
        ``trajectory.parquet``.

    Raises:
        postcrash.errors.InputError: A bad keyword (naming the key), or an impact time in the
            past or off the simulation's steps; from that step's ``simulationStep()``, a
            vehicle that is not there at ``time``.
    """
    recovery = _recovery(sim, ego, time, scenario)
    if sim.addStepListener(recovery) is None:
        raise RuntimeError(f"{ATTACH}: {sim!r} did not take the recovery as a step listener")
    return recovery


def _recovery(sim, ego: str, time: float, keywords: dict[str, Any]) -> Recovery:
    for key in ("backend", "name"):
        if key in keywords:
            raise InputError(f"{ATTACH}: {key} = {keywords[key]!r}: not a keyword of attach "
                             "(it runs in the SUMO simulation it is given)")
    collision = keywords.get("collision", {})
    if not isinstance(collision, dict):
        raise InputError(f"{ATTACH}: collision = {collision!r}: expected a dict of the "
                         "[collision] keys (one vehicle; attach once for each)")
    for key in ("vehicle", "time"):
        if key in collision:
            raise InputError(f"{ATTACH}: collision.{key} = {collision[key]!r}: given as "
                             f"attach's {'ego' if key == 'vehicle' else 'time'} argument")
    if not isinstance(ego, str):
        raise InputError(f"{ATTACH}: ego = {ego!r}: expected a SUMO vehicle id (a string)")
    if isinstance(time, bool) or not isinstance(time, int | float) or not math.isfinite(time):
        raise InputError(f"{ATTACH}: time = {time!r}: expected the impact's simulation time "
                         "in seconds")
    dt = sim.simulation.getDeltaT()
    now = sim.simulation.getTime()  # the next step's state is labelled with it
    if time < now - 0.5 * dt:
        raise InputError(f"{ATTACH}: time = {time:g}: expected a time not in the past (the "
                         f"simulation is at {now:g} s)")
    n = (time - now) / dt
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"{ATTACH}: time = {time:g}: expected a time on the simulation's "
                         f"steps ({now:g} s + a whole number of {dt:g} s)")
    data = {**keywords, "backend": "sumo", "name": f"attach-{ego}",
            "sumo": keywords.get("sumo", {}),
            "collision": {**collision, "vehicle": ego, "time": float(time)}}
    scenario = from_keywords(data, ATTACH, attached=True, step_length=dt)
    check_windows(scenario, attached_end(sim), dt, "the simulation's --end", ATTACH, "time")
    return Recovery(sim, scenario, scenario.collision, ATTACH)


def _cg_to_front(scenario: Scenario, length: float) -> float:
    s = scenario.sumo
    return s.cg_to_front if s is not None and s.cg_to_front is not None else 0.5 * length


def _label(sim, dt: float) -> float:
    """The time SUMO's outputs give the state now reported, on the grid of steps."""
    return round(round((sim.simulation.getTime() - dt) / dt) * dt, 9)


def _route_vehicles(route_files: list[str]) -> dict[str, str]:
    """Vehicles and trips in the route files, with their depart times."""
    found: dict[str, str] = {}
    for path in route_files:
        for element in ET.parse(path).getroot().iter():
            if element.tag in ("vehicle", "trip") and "id" in element.attrib:
                found[element.attrib["id"]] = element.attrib.get("depart", "?")
    return found
