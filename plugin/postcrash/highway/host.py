"""The vehicles postcrash drives on highway-env's road in one episode (``RoadHost``): the
impact at its frame, every frame of them through the scene (driven.py's ``Crash``), what the
road's traffic does round them, and the recovery's record. ``CollisionInjection`` makes one at
each reset; the road calls ``before_frame``, ``scene_frame`` and ``after_frame``
(``vehicles.recovering_road``).

A host as docs/development.md's "Writing a host" has it: it reads the road's vehicles near
those postcrash drives into the scene as ``HostBody``s, makes a vehicle struck a
``RoadVehicle``, and each driven vehicle's own ``step`` writes its pose back.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv

from postcrash import impact
from postcrash.contacts import ContactLog
from postcrash.control import ControlSpec
from postcrash.driven import STATUS_LEFT_ROAD, Crash, DrivenVehicle, takeover_for
from postcrash.errors import InputError
from postcrash.highway.frames import from_highway
from postcrash.highway.lanes import with_covering
from postcrash.highway.paths import lane_path, on_road, route_path
from postcrash.highway.striker import place_striker, striker_vehicle
from postcrash.highway.vehicles import TAKEOVER_COLOR, RoadVehicle, pose, recovering_vehicle
from postcrash.metrics import plain
from postcrash.path import ReferencePath
from postcrash.scenario import StrikerSection
from postcrash.scene import HostBody, Scene, primary_record
from postcrash.takeover import EgoState, Takeover
from postcrash.vehicle import VehicleParams


class RoadHost:
    """One episode's recovery on highway-env's road: the ego's takeover from the impact on, a
    striker vehicle and the road's vehicles struck (``crash``), and what it records."""

    def __init__(self, injection, base: AbstractEnv) -> None:
        """For ``injection``'s scenario and options, on ``base`` just reset."""
        self.base = base
        self.scenario, self.options = injection.scenario, injection.options
        self.frame_s, self.impact_frame = injection.frame_s, injection.impact_frame
        self._source = injection._source
        self._vehicle, self._control = injection._vehicle, injection._control
        self._thresholds = injection._thresholds
        self._lane_paths: dict[tuple, ReferencePath] = {}
        self.takeover: Takeover | None = None
        self.reference: ReferencePath | None = None
        self.impact_time: float | None = None
        self.impact_lane = None
        self.env_crash_s: float | None = None  # when the environment's own crash froze the ego
        self.speed_before_impact: float | None = None
        self.impact: impact.Impact | None = None
        self.contacts = ContactLog()
        # The ego, a striker vehicle and the road's vehicles taken over at a contact.
        self.crash = Crash.for_scenario(self.scenario)
        self._names = {id(v): f"vehicle_{i}" for i, v in enumerate(base.road.vehicles)}
        self.max_neighbour_decel_mps2 = 0.0
        self.status: str | None = None
        self._new_contacts = 0
        self._counted = 0
        self.agent_action = np.zeros(2)
        # (vehicle, wreck) names: since when the wreck has been the vehicle's leader in a lane
        # it covers (s, the episode's time), as the road's traffic sees it (lanes.py).
        self._sight: dict[tuple[str, str], float] = {}
        self._ego_record: dict[str, object] | None = None  # the ego's, at the end of its run
        self.ego_left_road = False  # its status then

    @property
    def striker(self) -> RoadVehicle | None:
        """A striker vehicle of the road, driven by postcrash from the impact on."""
        return self.crash.striker

    @property
    def struck(self) -> dict[str, RoadVehicle]:
        """The road's vehicles taken over at a contact, by name."""
        return self.crash.struck

    @property
    def scene(self) -> Scene:
        return self.crash.scene

    # --- one frame: the road calls these ----------------------------------------------------------

    def before_frame(self, base: AbstractEnv) -> None:
        c = self.scenario.collision
        if self.takeover is None and self.env_crash_s is None and base.vehicle.crashed:
            self.env_crash_s = base.steps * self.frame_s  # it crashed in the frame before
        if self.takeover is None and c.enabled and base.steps == self.impact_frame:
            self._impact(base)
        if self.takeover is not None:
            base.road.postcrash_covering = self._covering()

    def _covering(self) -> list:
        """The road's vehicles postcrash drives or holds as wrecks: seen in every lane their
        bodies cover (lanes.py)."""
        vehicles = (self._road_vehicle(d) for d in self.crash.vehicles())
        return [v for v in vehicles
                if v.postcrash_held or v.postcrash_takeover is not None]

    def after_frame(self, base: AbstractEnv) -> None:
        if self.takeover is None:
            return
        ego = base.vehicle
        striker = self.striker
        # highway-env marks a colliding vehicle crashed and freezes it: the model drives on,
        # and the collision is recorded below.
        for driven in [ego] + ([striker.vehicle] if striker is not None else []) + [
                s.vehicle for s in self.struck.values()]:
            driven.crashed = False
            driven.impact = None
        t = (base.steps + 1) * self.frame_s - self.impact_time
        ego_box = pose(ego)
        # The striker touches the ego by construction at the impact: not a secondary
        # collision of either while that contact lasts.
        in_impact_contact = striker is not None and striker.in_impact_contact(t, ego_box)
        for v in base.road.vehicles:
            if v is not ego and (striker is None or v is not striker.vehicle) and \
                    np.linalg.norm(v.position - ego.position) <= self.options.neighbour_radius:
                self.max_neighbour_decel_mps2 = max(
                    self.max_neighbour_decel_mps2, -float(v.action.get("acceleration", 0.0)))
        before = len(self.contacts.contacts)
        exclude = {id(striker.vehicle)} if in_impact_contact else set()
        self.contacts.observe(t, ego_box, self._others(base, ego, exclude))
        if self.scenario.contacts.enabled:
            count = self.secondary_count()
            self._new_contacts += count - self._counted
            self._counted = count
        else:
            self._new_contacts += len(self.contacts.contacts) - before
        if self.status is None and not on_road(base.road, ego):
            self.status = STATUS_LEFT_ROAD
        if striker is not None:
            exclude = {id(ego)} if in_impact_contact else set()
            striker.contacts.observe(t, pose(striker.vehicle),
                                     self._others(base, striker.vehicle, exclude))
            if striker.status is None and not on_road(base.road, striker.vehicle):
                striker.status = STATUS_LEFT_ROAD
        for run in self.struck.values():
            if run.driving and run.status is None and not on_road(base.road, run.vehicle):
                run.status = STATUS_LEFT_ROAD
        self._watch_wrecks(base, (base.steps + 1) * self.frame_s)

    def _wrecks(self) -> dict[str, object]:
        """The road's vehicles postcrash holds as wrecks now, by name."""
        return {d.vid: d.vehicle for d in self.crash.vehicles()
                if d is not self.crash.ego and d.vehicle.postcrash_held}

    def _watch_wrecks(self, base: AbstractEnv, now: float) -> None:
        """Which wreck each of the road's vehicles near one has ahead, in its lane or the lane
        it changes to, and since when (``wreck_in_sight_s`` of an impact on it)."""
        wrecks = self._wrecks()
        if not wrecks:
            self._sight = {}
            return
        held = {id(w): name for name, w in wrecks.items()}
        radius = self.options.neighbour_radius
        sight = {}
        for v in base.road.vehicles:
            if id(v) in held or not any(np.linalg.norm(v.position - w.position) <= radius
                                        for w in wrecks.values()):
                continue
            lanes = {tuple(v.lane_index), tuple(getattr(v, "target_lane_index", v.lane_index))}
            for lane_index in lanes:
                # Whether its driver has it ahead, whatever the traffic's model makes of it.
                lane = base.road.network.get_lane(lane_index)
                front, _ = with_covering(lane, v, base.road.neighbour_vehicles(v, lane_index),
                                         list(wrecks.values()))
                if id(front) in held:
                    key = (self._name(v), held[id(front)])
                    sight[key] = self._sight.get(key, now)
        self._sight = sight

    def _others(self, base: AbstractEnv, vehicle, exclude: set[int]) -> list[tuple]:
        """The vehicles within neighbour_radius of ``vehicle`` but those in ``exclude`` (ids),
        as ContactLog takes them."""
        radius = self.options.neighbour_radius
        return [(f"vehicle_{i}", *from_highway(*v.position, v.heading), v.LENGTH, v.WIDTH)
                for i, v in enumerate(base.road.vehicles)
                if v is not vehicle and id(v) not in exclude
                and np.linalg.norm(v.position - vehicle.position) <= radius]

    def _impact(self, base: AbstractEnv) -> None:
        ego = base.vehicle
        c = self.scenario.collision
        x, y, psi = from_highway(*ego.position, ego.heading)
        self.impact_time = base.steps * self.frame_s
        self.impact_lane = ego.lane_index
        self.reference, self.path_lanes = self._route_path(base, ego)
        self.speed_before_impact = float(ego.speed)
        vx, vy, wz = float(ego.speed), c.vy0, c.wz0
        if c.striker is not None:
            self.impact = self._strike(base, c.striker)
            vx, vy, wz = self.impact.ego.vx, self.impact.ego.vy, self.impact.ego.wz
        self.takeover = self._takeover(self._vehicle, self._control,
                                       EgoState(vx=vx, vy=vy, wz=wz, x=x, y=y, psi=psi),
                                       self.reference)
        ego.postcrash_takeover = self.takeover
        self.crash.ego = DrivenVehicle(self._name(ego), self.takeover, ego.LENGTH, ego.WIDTH,
                                       handback=False)
        if self.impact is not None:
            before = impact.Body(self._vehicle.m, self._vehicle.iz, 0.0, 0.0,
                                 self.speed_before_impact, 0.0, 0.0)
            other = self.striker.vehicle_id if self.striker is not None else "striker"
            self.scene.impact(primary_record(self.impact, c.striker, x, y, psi, before,
                                             self._name(ego), other, ego.LENGTH, ego.WIDTH),
                              self.impact_time, kind="primary")
        if self.options.action_mode == "agent":
            self.apply_agent_action()
        ego.color = TAKEOVER_COLOR

    def _takeover(self, vehicle: VehicleParams, control: ControlSpec, start: EgoState,
                  reference: ReferencePath) -> Takeover:
        return takeover_for(self.scenario, start, reference, vehicle=vehicle, control=control,
                            thresholds=self._thresholds)

    # --- every contact an impact (DESIGN §3.9) ----------------------------------------------

    def secondary_count(self) -> int:
        """The ego's secondary collisions so far: its impacts after the first where contacts
        are resolved, the overlaps counted otherwise."""
        if not self.scenario.contacts.enabled or self.takeover is None:
            return len(self.contacts.contacts)
        return len(self.crash.secondary(self._name(self.base.vehicle)))

    def _name(self, vehicle) -> str:
        return self._names.setdefault(id(vehicle), f"vehicle_{len(self._names)}")

    def _road_vehicle(self, driven: DrivenVehicle):
        """The road's vehicle that postcrash drives as ``driven``."""
        return self.base.vehicle if driven is self.crash.ego else driven.vehicle

    def scene_frame(self, base: AbstractEnv, dt: float) -> None:
        """Before the road moves its vehicles: everything postcrash drives through the frame
        together, every contact with the road's others an impact; each driven vehicle's own
        step then writes its pose."""
        if self.takeover is None or not self.scenario.contacts.enabled:
            return
        driving = self.crash.settle()  # the ego (never handed back), a striker, those struck
        # Wrecks are checked against the road's traffic too: a car that drives into one is an
        # impact, and taken over.
        wrecks = [d for d in self.crash.vehicles()
                  if d is not self.crash.ego and not d.driving and d.vehicle.postcrash_held]
        driven = [self._road_vehicle(d) for d in driving]
        ours = {id(v) for v in driven} | {id(d.vehicle) for d in wrecks}
        near = driven + [d.vehicle for d in wrecks]
        radius = self.options.neighbour_radius
        hosts = []
        for v in base.road.vehicles:
            if id(v) in ours or not any(np.linalg.norm(v.position - d.position) <= radius
                                        for d in near):
                continue
            x, y, psi = from_highway(*v.position, v.heading)
            speed = float(v.speed)
            name = self._name(v)
            if name in self.struck:  # a wreck, or a car handed back: its own mass
                params = self.struck[name].takeover.vehicle
                mass, iz = params.m, params.iz
            else:
                mass = StrikerSection.DEFAULT_MASS
                iz = mass * (v.LENGTH**2 + v.WIDTH**2) / 12.0
            hosts.append(HostBody(name, x, y, psi, speed * math.cos(psi),
                                  speed * math.sin(psi), 0.0, v.LENGTH, v.WIDTH, mass, iz))
        now = base.steps * self.frame_s
        self._frame_vehicles = {self._name(v): v for v in base.road.vehicles}
        self._frame_base = base
        before = len(self.scene.records)
        self.crash.step(now, dt, driving, hosts, self._take_over, wrecks=wrecks)
        self._mark_wreck_impacts(self.scene.records[before:], {d.vid for d in wrecks})
        for d in self.crash.vehicles():
            if d.driving:
                self._road_vehicle(d).postcrash_advanced = True

    def _mark_wreck_impacts(self, records: list[dict[str, object]], wrecks: set[str]) -> None:
        """An impact on a standing wreck: for how long its striker had had it ahead in a lane
        it covers (``wreck_in_sight_s``; 0 if never, None for an impact on no wreck)."""
        for record in records:
            a, b = record["vehicle_a"], record["vehicle_b"]
            wreck, striker = (a, b) if a in wrecks else (b, a) if b in wrecks else (None, None)
            if wreck is None:
                record["wreck_in_sight_s"] = None
                continue
            since = self._sight.get((striker, wreck))
            record["wreck_in_sight_s"] = 0.0 if since is None else record["time_s"] - since

    def _take_over(self, body: HostBody, t: float, state: EgoState) -> RoadVehicle:
        """A vehicle of the road struck at time t: postcrash's from now on, from its state after
        the impulse, under ``contacts.control``, along its own lane and route (highway-env's
        crash handling would freeze it); a wreck or a car handed back struck again is taken
        over afresh."""
        base, vehicle = self._frame_base, self._frame_vehicles[body.vid]
        reference, _ = self._route_path(base, vehicle)
        takeover = self._takeover(self._vehicle.with_overrides(m=body.mass, iz=body.iz),
                                  self.scenario.contacts.control.spec(), state, reference)
        old = self.struck.get(body.vid)
        if old is None and self.striker is not None and self.striker.vehicle is vehicle:
            old = self.striker
        run = RoadVehicle(vehicle=vehicle, takeover=takeover, where="struck", vehicle_id=body.vid,
                       lane_at_impact=tuple(vehicle.lane_index),
                       speed_before_mps=float(vehicle.speed))
        run.impact_time_s = t
        if old is not None:
            run.earlier = [*old.earlier, old.metrics()]
        vehicle.postcrash_held = False
        vehicle.__class__ = recovering_vehicle(type(vehicle))
        vehicle.postcrash_takeover = takeover
        vehicle.color = TAKEOVER_COLOR
        return run

    def lay_wreck(self, vehicle, x: float, y: float, heading: float) -> RoadVehicle:
        """A vehicle of the road made a wreck, at rest at (x, y, heading) in highway-env's
        frame, from now to the end of the episode (a scene's obstacle, as a car struck and
        held is): after the impact, when postcrash's scene runs."""
        if self.takeover is None:
            raise RuntimeError(f"{self._source}: a wreck is laid after the impact, at "
                               f"{self.impact_frame * self.frame_s:g} s")
        vehicle.position, vehicle.heading, vehicle.speed = np.array([x, y]), heading, 0.0
        vehicle.on_state_update()
        wx, wy, psi = from_highway(x, y, heading)
        reference, _ = self._route_path(self.base, vehicle)
        takeover = self._takeover(self._vehicle, self.scenario.contacts.control.spec(),
                                  EgoState(vx=0.0, vy=0.0, wz=0.0, x=wx, y=wy, psi=psi),
                                  reference)
        name = self._name(vehicle)
        run = RoadVehicle(vehicle=vehicle, takeover=takeover, where="struck", vehicle_id=name,
                          lane_at_impact=tuple(vehicle.lane_index), speed_before_mps=0.0)
        vehicle.__class__ = recovering_vehicle(type(vehicle))
        vehicle.postcrash_takeover = takeover
        self.struck[name] = run
        run.hold()
        return run

    # --- a striker (DESIGN §3.7) ------------------------------------------------------------------

    def _strike(self, base: AbstractEnv, section: StrikerSection) -> impact.Impact:
        """The impact on the ego from the striker, solved from the ego's motion just before it
        (highway-env's vehicles do not slip: vy = wz = 0); a striker vehicle of the road is
        placed in contact and taken over."""
        ego = base.vehicle
        ego_body = impact.Body(self._vehicle.m, self._vehicle.iz, 0.0, 0.0, float(ego.speed),
                               0.0, 0.0)
        vehicle = None
        host: dict[str, float] = {}
        if section.vehicle is not None:
            vehicle = striker_vehicle(base, section.vehicle, self._source, self.impact_time)
            host = {"length": vehicle.LENGTH, "width": vehicle.WIDTH,
                    "speed": float(vehicle.speed)}
        try:
            struck = section.strike(ego_body, ego.LENGTH, ego.WIDTH, **host)
        except impact.NoApproach as e:
            speed = section.speed if section.speed is not None else host["speed"]
            raise InputError(
                f"{self._source}: collision.striker: {speed:.3g} m/s at heading_deg "
                f"{section.heading:g} on the ego's {section.face} face, the ego at "
                f"{ego.speed:.3g} m/s at {self.impact_time:g} s: expected a striker that "
                f"approaches the ego ({e})") from None
        if vehicle is not None:
            self._take_striker(base, vehicle, section, struck)
        return struck

    def _take_striker(self, base: AbstractEnv, vehicle, section: StrikerSection,
                      struck: impact.Impact) -> None:
        """Place the striker in contact (its CG where the impact has it in the ego's frame,
        heading ψ + h) and start its takeover from its velocity after the impact, in its own
        body frame, along its own lane continued along its route."""
        start, speed_before, lane = place_striker(base.vehicle, vehicle, section, struck)
        b = struck.striker
        reference, _ = self._route_path(base, vehicle, lane)
        takeover = self._takeover(self._vehicle.with_overrides(m=b.mass, iz=b.iz),
                                  section.control.spec(), start, reference)
        index = next(i for i, v in enumerate(base.road.vehicles) if v is vehicle)
        self.crash.striker = RoadVehicle(
            vehicle=vehicle, takeover=takeover, where=section.vehicle,
            vehicle_id=f"vehicle_{index}", lane_at_impact=tuple(lane),
            speed_before_mps=speed_before)
        vehicle.__class__ = recovering_vehicle(type(vehicle))
        vehicle.postcrash_takeover = takeover
        vehicle.color = TAKEOVER_COLOR

    def apply_agent_action(self) -> None:
        """The agent's last action, as the ego's steering and extra force."""
        a = self.agent_action
        self.takeover.set_input(math.radians(a[0] * self.options.steer_limit_deg),
                                a[1] * self.options.force_limit_n)

    # --- the reference path -------------------------------------------------------------------

    def _lane_path(self, base: AbstractEnv, lane_index) -> ReferencePath:
        """A lane's centreline in the world frame, once an episode."""
        key = tuple(lane_index)
        if key not in self._lane_paths:
            self._lane_paths[key] = lane_path(base.road.network, lane_index)
        return self._lane_paths[key]

    def _route_path(self, base: AbstractEnv, vehicle,
                    lane_index=None) -> tuple[ReferencePath, list[tuple]]:
        """The vehicle's lane (or ``lane_index``) continued along its route, from a little
        behind it to beyond the recovery; and the lanes it takes (``paths.route_path``)."""
        return route_path(base.road.network, vehicle, self.scenario.duration, lane_index)


    # --- what an agent sees and gets ------------------------------------------------------------

    def recovery_state(self) -> np.ndarray:
        """[e_y, e_ψ, vy, wz] of the ego (RecoveryObservation's, its docstring says how)."""
        base = self.base
        ego = base.vehicle
        x, y, psi = from_highway(*ego.position, ego.heading)
        path = self.reference or self._lane_path(base, ego.lane_index)
        e_y, e_psi = path.errors(np.array([x]), np.array([y]), np.array([psi]))
        if self.takeover is None:
            return np.array([e_y[0], e_psi[0], 0.0, 0.0])
        st = self.takeover.state
        return np.array([e_y[0], e_psi[0], st.vy, st.wz])

    def recovery_reward(self) -> float:
        """Minus the errors in units of their thresholds (halved), minus 1 a new secondary
        collision."""
        e_y, e_psi, _, _ = self.recovery_state()
        th = self._thresholds
        penalty = abs(e_y) / th.lateral_error_m + abs(e_psi) / math.radians(th.heading_error_deg)
        collisions, self._new_contacts = self._new_contacts, 0
        return float(-0.5 * penalty - collisions)

    # --- the end of the run ----------------------------------------------------------------------

    def end_ego(self) -> None:
        """The ego's recovery is over (its window, or it left the road): its record is kept as
        it is now while the road steps on for the others (``windows_open``)."""
        if self._ego_record is None:
            self._ego_record = self._ego_metrics()
            self.ego_left_road = self.status == STATUS_LEFT_ROAD

    def windows_open(self, now: float, cap_s: float | None) -> bool:
        """Whether a vehicle postcrash drives besides the ego is still inside its recovery's
        window at the episode's time ``now``, and ``cap_s`` (the episode's own end) is ahead."""
        if cap_s is not None and now >= cap_s - 0.5 * self.frame_s:
            return False
        return any(d.driving and not d.takeover.finished for d in self.crash.vehicles()
                   if d is not self.crash.ego)

    def recovery_metrics(self) -> dict[str, object]:
        """The ego's record (DESIGN §4; as it was at the end of its recovery, once
        ``end_ego``), a striker's, and the run's impacts."""
        record = dict(self._ego_record) if self._ego_record is not None \
            else self._ego_metrics()
        if self.striker is not None:
            record["striker"] = self.striker.metrics()
        if self.scenario.contacts.enabled:
            name = self._name(self.base.vehicle)
            record["vehicle"] = name  # the ego's name in collisions.parquet
            record.update(self.crash.summary(name))
        return plain(record)

    def _ego_metrics(self) -> dict[str, object]:
        """The takeover's metrics and the host's (DESIGN §4), as they are now."""
        ego = self.base.vehicle
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        if self.status == STATUS_LEFT_ROAD:
            record["recovered"], record["time_to_recovery_s"] = False, None
            record["recovered_reason"] = "left the road"
        elif self.env_crash_s is not None:
            # The environment's episode ended there (highway-env terminates on its ego's
            # crash) and froze the ego: its speed decays to nothing, whatever the impact adds.
            record["recovered"], record["time_to_recovery_s"] = None, None
            record["recovered_reason"] = (
                f"the environment's episode ended before the impact: its ego crashed into its "
                f"traffic at {self.env_crash_s:.2f} s, {self.impact_time - self.env_crash_s:.2f}"
                " s before it")
        record["env_crash_s"] = self.env_crash_s
        record.update({
            "impact_time_s": self.impact_time,
            "vx0_mps": self.takeover.start.vx,
            "lane_at_impact": list(self.impact_lane),
            "lane_at_end": list(ego.lane_index),
            # In the lane of the impact or in one its path continues into.
            "back_in_original_lane": tuple(ego.lane_index) in self.path_lanes,
            **self.contacts.record(),
            "max_neighbour_decel_mps2": self.max_neighbour_decel_mps2,
            "speed_before_impact_mps": self.speed_before_impact,
            "substep_s": self.scenario.substep,
        })
        if self.impact is not None:
            record["impact"] = self.impact.record()
        return record

    def collisions(self) -> list[dict[str, object]] | None:
        """Every impact of the episode, the first included (DESIGN §3.9), each with its
        ``wreck_in_sight_s``."""
        if not self.scenario.contacts.enabled:
            return None
        return [{**r, "wreck_in_sight_s": r.get("wreck_in_sight_s")} for r in self.scene.records]
