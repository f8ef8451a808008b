"""A recovery inside a SUMO simulation: a ``traci.StepListener`` that, at the impact, takes
the struck vehicle from SUMO, drives it with the model and writes its pose back every SUMO
step, so that the traffic around it reacts (DESIGN §7). ``attach`` (attached.py) adds one to a
simulation the user runs (libsumo, traci or a labelled TraCI connection); ``postcrash run``
uses the same. The vehicles it drives are ``EgoRun``s (vehicle.py) in a ``Crash`` (driven.py):
this module reads SUMO's vehicles around them into it, and places what it drives.

SUMO's clock (DESIGN §2, §6): after the ``simulationStep()`` that moves ``getTime()`` to
T + Δt, TraCI reports the state that SUMO's outputs label T; a ``moveToXY`` takes effect in the
next step. So an impact at T starts from the state read right after that step, and the pose the
model reaches k·Δt after the impact is what the outputs label T + k·Δt.
"""

from __future__ import annotations

import difflib
import math
import time
import xml.etree.ElementTree as ET

import numpy as np
import traci.constants as tc
from traci import StepListener

from postcrash import costs, impact
from postcrash.driven import Crash
from postcrash.errors import InputError
from postcrash.impact import Impact
from postcrash.scenario import CollisionSection, Scenario
from postcrash.scene import HostBody, Scene, primary_record
from postcrash.sumo.blocking import is_blocker
from postcrash.sumo.frames import from_sumo
from postcrash.sumo.vehicle import EgoRun, cg_to_front
from postcrash.sumo.window import step_label
from postcrash.takeover import EgoState

# An impact record's key: how long the striking vehicle had the standing wreck it struck in
# sight before (s), None where the struck body is no standing wreck.
WRECK_IN_SIGHT = "wreck_in_sight_s"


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
        self.impact: Impact | None = None  # the impact from a striker (DESIGN §3.7)
        self.min_ttc_s: float | None = None  # from SUMO's SSM output, when the run has one
        self.end_time: float | None = None  # when the recovery finished
        # The simulation's last step, where one is known (``postcrash run``): nothing is placed
        # after it. libsumo keeps a vehicle moved by moveToXY for the next step past its
        # close, and the next simulation in the process dies of it (a segfault: libsumo 1.28).
        self.last_label: float | None = None
        self._listening = True
        # The ego's run, a striker vehicle's and those of the vehicles taken over at a contact.
        self.crash = Crash.for_scenario(scenario)
        self._headings: dict[str, tuple[float, float]] = {}  # a host vehicle's last (t, ψ)
        self._inertia: dict[str, tuple[float, float]] = {}

    def note_arrival(self, label: float) -> None:
        """The struck vehicle arrived at ``label``, before its impact (a run forked from a warm
        process learns it from there: sumo/forked.py)."""
        self._arrived.setdefault(self.vehicle, label)

    @property
    def run(self) -> EgoRun | None:
        """The struck vehicle's run, from its impact on."""
        return self.crash.ego

    @property
    def striker(self) -> EgoRun | None:
        """A striker vehicle's run: postcrash drives it too."""
        return self.crash.striker

    @property
    def struck(self) -> dict[str, EgoRun]:
        """The runs of SUMO's vehicles taken over at a contact, by id."""
        return self.crash.struck

    @property
    def scene(self) -> Scene:
        return self.crash.scene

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
        return self.crash.vehicles()

    def step(self, t: float = 0.0) -> bool:
        """After each ``simulationStep()``: whether to stay among the simulation's listeners."""
        clock = costs.active
        if clock is None:
            return self._step()
        start = time.perf_counter()
        try:
            return self._step()
        finally:
            clock.listeners_s += time.perf_counter() - start

    def _step(self) -> bool:
        label = step_label(self.sim, self._dt)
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
                self.crash.ego = EgoRun(self.sim, self.scenario, self.event, label, self._dt)
            else:
                self._strike(label)
        else:
            driven = {run.vid for run in self._runs() if run.driving}
            for run in self._runs():
                run.observe(label, driven)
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
            held = [run for run in self._runs() if run.held is not None and run.present]
            first = len(self.scene.records)
            self.crash.step(label, self._dt, driving, self._hosts(label, driving + held),
                            self._take_over, wrecks=held)
            _in_sight(self.scene.records[first:], {run.vid: run for run in held})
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
                if vid in ours or vid in seen or vid not in present or is_blocker(vid):
                    continue  # a blocker stands in for a body postcrash has (blocking.py)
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

    def _take_over(self, body: HostBody, t: float, state: EgoState) -> EgoRun:
        """A SUMO vehicle struck at time t: postcrash's from now on, from its state after the
        impulse, under ``contacts.control`` (a wreck or a car handed back struck again is
        taken over afresh)."""
        params = self.scenario.vehicle.params().with_overrides(m=body.mass, iz=body.iz)
        old = next((r for r in self._runs() if r.vid == body.vid), None)
        if old is not None:
            old.release()
            old.active = False  # its record stays; the new run drives the vehicle
        return EgoRun(self.sim, self.scenario, self.event, round(t, 9), self._dt, vid=body.vid,
                      start=state, vehicle=params, control=self.scenario.contacts.control.spec(),
                      restart=old)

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
        x, y, psi = from_sumo(*v.getPosition(vid), v.getAngle(vid), cg_to_front(
            self.scenario, length))
        self._record_primary(label, x, y, psi, ego, striker.vehicle or "striker", length,
                             width)
        touching = (striker.vehicle,) if striker.vehicle is not None else ()
        self.crash.ego = EgoRun(self.sim, self.scenario, self.event, label, self._dt,
                                start=EgoState(after.vx, after.vy, after.wz, x, y, psi),
                                touching=touching)
        if striker.vehicle is None:
            return
        # The striker in contact: its leading front corner at P (impact.striker_body).
        self.crash.striker = EgoRun(
            self.sim, self.scenario, self.event, label, self._dt, vid=striker.vehicle,
            start=EgoState(*self.impact.striker_in_world(x, y, psi, striker.heading)),
            vehicle=params.with_overrides(m=self.impact.striker_before.mass,
                                          iz=self.impact.striker_before.iz),
            control=striker.control.spec(), touching=(vid,))

    def _record_primary(self, label: float, x: float, y: float, psi: float,
                        ego: impact.Body, striker: str, length: float, width: float) -> None:
        record = primary_record(self.impact, self.event.striker, x, y, psi, ego,
                                self.vehicle, striker, length, width)
        record[WRECK_IN_SIGHT] = None
        self.scene.impact(record, label, kind="primary")

    @property
    def listening(self) -> bool:
        """Among the simulation's listeners still: before its impact, while it drives or
        holds a vehicle."""
        return self._listening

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
            record.update(self.crash.summary(self.vehicle))
            secondary = self.crash.secondary(self.vehicle)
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
        return self.run.takeover.columns()

    def striker_trajectory(self) -> dict[str, np.ndarray] | None:
        """A striker vehicle's log, the columns of ``trajectory.parquet``."""
        if self.striker is None:
            return None
        return self.striker.takeover.columns()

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




def _in_sight(records: list[dict[str, object]], wrecks: dict[str, EgoRun]) -> None:
    """Each new impact's ``wreck_in_sight_s``: on a standing wreck, how long the vehicle
    striking it had it ahead in a lane it covers (blocking.Sight); None on any other body."""
    for r in records:
        a, b = r["vehicle_a"], r["vehicle_b"]
        wreck, striker = (a, b) if a in wrecks else (b, a) if b in wrecks else (None, None)
        r[WRECK_IN_SIGHT] = None if wreck is None else wrecks[wreck].sight.seconds(
            striker, r["time_s"])


def _route_vehicles(route_files: list[str]) -> dict[str, str]:
    """Vehicles and trips in the route files, with their depart times."""
    found: dict[str, str] = {}
    for path in route_files:
        for element in ET.parse(path).getroot().iter():
            if element.tag in ("vehicle", "trip") and "id" in element.attrib:
                found[element.attrib["id"]] = element.attrib.get("depart", "?")
    return found

