"""``CollisionInjection``: post-collision recovery in any highway-env environment.

A ``gymnasium.Wrapper`` around a highway-env environment with one controlled vehicle. Until the
impact the environment and its ego run exactly as without it. At the first frame at or after
``collision.time`` (frame-accurate, inside a policy step: highway-env runs
simulation_frequency / policy_frequency frames a step) the shared Takeover object drives the
ego, with RK4 sub-steps inside every frame, along the ego's lane continued along its route;
the environment's traffic reacts to where it is. With ``collision.striker`` (DESIGN §3.7) the
impact is solved from the ego's motion just before it: a virtual striker moves only the ego; a
vehicle of the road (``striker.vehicle``: "left", "right", "behind", the nearest one there) is
placed in contact with the ego and driven by a Takeover of its own from then on (under
``striker.control``). The episode ends ``duration`` seconds after
the impact (truncated) or when the ego leaves the road (terminated, status "left_road"),
whatever the environment's own ``duration`` or its ego's crashes say; a secondary collision is
recorded and the ego drives on. ``info["recovery"]`` at the end holds the recovery metrics;
``info["env_terminated"]``, ``info["env_truncated"]`` say what the environment itself said (with
``collision.enabled = False`` the episode is a baseline of the same length); with a striker,
``info["recovery"]["impact"]`` is the impact's record and ``["striker"]`` a striker vehicle's
own metrics.

How: at reset the ego's class is swapped for a subclass of its own (MDPVehicle, Vehicle,
BicycleVehicle, ...) whose ``act``/``step`` hand over to the Takeover once it exists, and the
road's class for a subclass of its own whose ``act`` starts the takeover at the impact frame
and whose ``step`` watches the traffic after every frame. Nothing changes before the impact.

Actions: ``highway.action_mode = "heuristic"`` (any ``control.kind`` but an agent's): the
environment's own action space, passed on unchanged (after the impact the ego ignores it).
``"agent"``: Box(2) a = (steering, force) in [-1, 1]² after the impact, steering =
a0·steer_limit_deg (left positive), tractive force = F_i + a1·force_limit_n, so a zero action
is "no control"; before it the ego drives under its environment's own behaviour (the
environment gets its idle action: IDLE for meta-actions, zeros for continuous ones).

Observation: the environment's own, space and values (an agent trained on the environment
runs in the wrapped one). ``RecoveryObservation`` (highway/observation.py) adds the recovery's
errors beside it, as a Dict; ``postcrash/CollisionRecovery-v0`` has it on.

Reward: the environment's own before the impact; after it, minus the lateral and heading
errors in units of their recovery thresholds (halved) and minus 1 a new secondary collision.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.error import DependencyNotInstalled
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import (
    ContinuousAction,
    DiscreteMetaAction,
    MultiAgentAction,
)
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road

from postcrash import impact
from postcrash.contacts import CONTACT_MERGE_S, ContactLog
from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.driven import STATUS_LEFT_ROAD, Crash, DrivenVehicle, takeover_for
from postcrash.errors import InputError
from postcrash.geometry import corners, overlap
from postcrash.highway.frames import from_highway, to_highway
from postcrash.highway.making import missing_package_error
from postcrash.highway.road import FastRoad
from postcrash.metrics import plain
from postcrash.path import ReferencePath
from postcrash.scenario import (
    HIGHWAY_ENV_KEYS,
    Scenario,
    StrikerSection,
    from_keywords,
    validate,
)
from postcrash.scene import HostBody, Scene, primary_record
from postcrash.takeover import EgoState, Takeover
from postcrash.vehicle import VehicleParams

SOURCE = "postcrash.highway.CollisionInjection"
TAKEOVER_COLOR = (230, 120, 0)  # the ego while postcrash drives it
_LANE_SAMPLE_M = 1.0  # spacing of the points of a curved lane's reference polyline
_PATH_BEHIND_M = 30.0  # the reference path starts this far behind the ego
_PATH_MARGIN_M = 200.0  # and reaches this far beyond the recovery's duration at its speed
_JOIN_M = 1.0  # lanes of a route that end and start this close are one continuous lane
_LANE_CHANGE_M = 10.0  # the length of a lane change on the route, beyond the gap
# A next lane that starts farther than this from where a lane ends (a lane and a half of
# highway-env's 4 m), or back the other way, does not continue it: the road ends there
# (lane-keeping-v0's approach lane "continues" 135 m back at its sine lane's start;
# intersection-v0's roads out of the junction turn into the lane back in).
_LANE_GAP_M = 6.0
# highway-env's roads step their curvature (no transition curves): the reference path is the
# lane's centreline as a car drives it, its curvature changing over a few metres (path.py).
TRANSITION_M = 3.0
_BRIDGE_M = 1.0  # the route's path leaves out this much of each lane at a join
# The ego has left the road when its centre is this far outside every lane: half a lane (4 m
# in highway-env) beyond the edge, the whole vehicle is off the road's surface.
_OFF_ROAD_M = 2.0
# collision.striker.vehicle: where the striker is at the impact, relative to the ego.
STRIKER_POSITIONS = ("left", "right", "behind")
# [highway] keys that make the environment, not the wrapper.
_ENV_MAKING_KEYS = ("env", "seed", "config", *HIGHWAY_ENV_KEYS)


class CollisionInjection(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """A collision injected into a highway-env environment, and the ego's recovery after it.

    ``CollisionInjection(env, **scenario)``: the scenario file's keys as keywords, with the
    same names, defaults and validation (``duration=20.0`` of recovery after the impact,
    ``substep`` (default: the longest of at most 1 ms that divides the environment's frame,
    the log interval and the control period: 1 ms at 5 or 10 Hz, 1/1200 s at 15 Hz),
    ``log_interval``; sections as dicts: ``collision={"time": 5.0, "vy0": 2.0,
    "wz0": 0.1, "enabled": True}``, ``control={"kind": "feedback"}``, ``vehicle``, ``model``,
    ``metrics``, ``highway`` for the wrapper's options: action_mode, steer_limit_deg,
    force_limit_n, neighbour_radius, ego_speed, ego_clearance_m).

    Until the impact the environment and its ego run exactly as without the wrapper; at the
    frame of ``collision["time"]`` postcrash's model takes the ego over and drives it along
    its lane and route while the environment's traffic reacts; the episode ends ``duration``
    seconds later (truncated), or when the ego leaves the road (terminated). The observation
    and its space are the environment's own (``RecoveryObservation`` adds [e_y, e_psi, vy,
    wz]); at the end of the episode ``info["recovery"]`` holds the run's metrics.

    Args:
        env: A highway-env environment with one controlled vehicle (``gymnasium.make(id)``).
        **scenario: The scenario's keys (see the scenario key reference); ``highway`` holds
            the wrapper's options, not the keys that make the environment.

    Raises:
        postcrash.errors.InputError: A bad keyword, naming the key.
    """

    def __init__(self, env: gymnasium.Env, **scenario: Any) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self, **scenario)
        gymnasium.Wrapper.__init__(self, env)
        base = _highway_env(env)
        highway = dict(scenario.get("highway") or {})
        for key in _ENV_MAKING_KEYS:
            if key in highway and key not in ("simulation_frequency", "policy_frequency"):
                where = {"seed": "env.reset(seed=...)",
                         "env": "the environment wrapped (gymnasium.make(id))"}.get(
                             key, "gymnasium.make's config")
                raise InputError(f"{SOURCE}: highway.{key}: makes the environment; expected "
                                 f"it in {where}, not in the wrapper's keywords")
        if scenario.get("backend", "highway") != "highway":
            raise InputError(f"{SOURCE}: backend = {scenario['backend']!r}: expected "
                             "'highway'")
        keywords = {**scenario, "backend": "highway", "highway": highway}
        self._setup(from_keywords(keywords, SOURCE, **_frequencies(base)))

    @classmethod
    def for_scenario(cls, env: gymnasium.Env, scenario: Scenario,
                     source: str = "scenario") -> CollisionInjection:
        """The wrapper for a loaded scenario (``postcrash run``), checked again against the
        environment it wraps (its frequencies); errors name ``source``."""
        # What the scenario sets (a default collision.vy0 beside a striker is not "both").
        data = scenario.model_dump(exclude_unset=True)
        data["highway"] = {k: v for k, v in (data.get("highway") or {}).items()
                           if v is not None and (k not in _ENV_MAKING_KEYS or k in (
                               "simulation_frequency", "policy_frequency"))}
        checked = validate(data, source, context=_frequencies(_highway_env(env)))
        self = cls.__new__(cls)
        gymnasium.utils.RecordConstructorArgs.__init__(self, **data)
        gymnasium.Wrapper.__init__(self, env)
        self._setup(checked, source)
        return self

    def _setup(self, scenario: Scenario, source: str = SOURCE) -> None:
        base = _highway_env(self.env)
        self.scenario = scenario
        self._source = source
        hw = scenario.highway
        self.options = hw
        collision = scenario.collision
        frequency = base.config["simulation_frequency"]
        self.frame_s = 1.0 / frequency
        self.impact_frame = round(collision.time * frequency)
        self.end_frame = self.impact_frame + round(scenario.duration * frequency)
        end = episode_end_s(base)
        if end is not None and collision.time > end - self.frame_s + 1e-9:
            # After its end highway-env's episode is over: an impact then would strike what
            # is left of it (an ego its traffic crashed into and froze, at 2e-323 m/s).
            env_id = base.spec.id if base.spec is not None else type(base).__name__
            # The last frame before the end from which the recovery ends on a policy step.
            period = 1.0 / base.config["policy_frequency"]
            last = math.floor((end - self.frame_s + scenario.duration) / period + 1e-9) \
                * period - scenario.duration
            raise InputError(
                f"{source}: collision.time = {collision.time:g}: expected an impact inside "
                f"{env_id}'s episode ({end:g} s, its config's duration): at most {last:g} s "
                "(the recovery then runs its duration to its end)")
        striker = collision.striker
        if striker is not None and striker.vehicle not in (None, *STRIKER_POSITIONS):
            raise InputError(f"{source}: collision.striker.vehicle = {striker.vehicle!r}: "
                             "expected one of 'left', 'right', 'behind' (the nearest vehicle "
                             "there at the impact), or none for a virtual striker")
        self._vehicle = scenario.vehicle.params()
        self._control = scenario.control.spec()
        if hw.action_mode == "agent":
            self._control = ControlSpec(
                kind="external", law=RecoveryLaw(kind="external", f_i=self._control.law.f_i))
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._thresholds = scenario.metrics.thresholds()
        self._lane_paths: dict[tuple, ReferencePath] = {}
        self.takeover: Takeover | None = None

    @property
    def striker(self) -> _Striker | None:
        """A striker vehicle of the road, driven by postcrash from the impact on."""
        return self.crash.striker

    @property
    def struck(self) -> dict[str, _Striker]:
        """The road's vehicles taken over at a contact, by name."""
        return self.crash.struck

    @property
    def scene(self) -> Scene:
        return self.crash.scene

    # --- the episode ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        base = _highway_env(self.env)
        try:
            obs, info = self.env.reset(seed=seed, options=options)
        except (ImportError, DependencyNotInstalled) as e:
            # An environment that imports an optional package of its own at reset
            # (random-road-v0's road generator imports noise at every reset).
            env_id = base.spec.id if base.spec is not None else type(base).__name__
            refusal = missing_package_error(f"{self._source}: {env_id}", env_id, e)
            if refusal is None:
                raise
            raise refusal from e
        if len(base.controlled_vehicles) != 1:
            raise ValueError(f"{SOURCE}: the environment has {len(base.controlled_vehicles)} "
                             "controlled vehicles; the wrapper takes over one ego")
        self._lane_paths = {}
        self.takeover = None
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
        self._agent_action = np.zeros(2)
        ego, road = base.vehicle, base.road
        ego.__class__ = _recovering_vehicle(type(ego))
        ego.postcrash_takeover = None
        road.__class__ = _recovering_road(type(road))
        road.postcrash = self
        if self._arrange_scene(base):
            obs = base.observation_type.observe()
        return obs, info

    def step(self, action):
        base = _highway_env(self.env)
        if self.options.action_mode == "agent":
            self._agent_action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            if self.takeover is not None:
                self._apply_agent_action()
            action = env_idle_action(base)
        obs, reward, env_terminated, env_truncated, info = self.env.step(action)
        if self.takeover is not None:
            reward = self._recovery_reward()
        # Neither the environment's own duration nor its ego's crash ends the episode (a
        # baseline without the impact runs as long): the recovery's end does.
        terminated = self.status == STATUS_LEFT_ROAD
        truncated = base.steps >= self.end_frame and not terminated
        info = {**info, "takeover": self.takeover is not None,
                "secondary_collisions": self._secondary_count(),
                "env_terminated": bool(env_terminated), "env_truncated": bool(env_truncated)}
        if self.takeover is not None:
            if "crashed" in info:
                info["crashed"] = False
            if terminated or truncated:
                info["recovery"] = self.recovery_metrics()
        return obs, reward, terminated, truncated, info

    # --- the scene at reset ---------------------------------------------------------------------

    def _arrange_scene(self, base: AbstractEnv) -> bool:
        """The wrapper's scene options (highway.ego_speed, ego_clearance_m); True if it moved
        anything."""
        ego = base.vehicle
        changed = False
        if self.options.ego_speed is not None:
            speed = self.options.ego_speed
            ego.speed = speed
            if hasattr(ego, "speed_to_index"):  # MDPVehicle: a target speed is an index
                ego.target_speeds = np.unique(np.append(ego.target_speeds, speed))
                ego.speed_index = ego.speed_to_index(speed)
                ego.target_speed = ego.index_to_speed(ego.speed_index)
            elif hasattr(ego, "target_speed"):
                ego.target_speed = speed
            changed = True
        if self.options.ego_clearance_m is not None:
            changed |= self._clear_ahead(base, self.options.ego_clearance_m)
        return changed

    def _clear_ahead(self, base: AbstractEnv, clearance: float) -> bool:
        """Vehicles ahead in the ego's lane start at least ``clearance`` ahead and aim at least
        3 m/s faster than the ego: it holds its speed up to the impact (the paper's presets
        are made for 30 m/s), it must not close on a slower leader before it."""
        ego = base.vehicle
        lane = base.road.network.get_lane(ego.lane_index)
        s_ego = lane.local_coordinates(ego.position)[0]
        ahead = [v for v in base.road.vehicles if v is not ego and v.lane_index == ego.lane_index
                 and lane.local_coordinates(v.position)[0] > s_ego]
        if not ahead:
            return False
        nearest = min(lane.local_coordinates(v.position)[0] for v in ahead) - s_ego
        shift = max(0.0, clearance - nearest)
        for v in ahead:
            s, r = lane.local_coordinates(v.position)
            v.position = np.array(lane.position(s + shift, r))
            if hasattr(v, "target_speed"):
                v.target_speed = max(v.target_speed, ego.speed + 3.0)
            v.on_state_update()
        return True

    # --- one frame: the road calls these ----------------------------------------------------------

    def _before_frame(self, base: AbstractEnv) -> None:
        c = self.scenario.collision
        if self.takeover is None and self.env_crash_s is None and base.vehicle.crashed:
            self.env_crash_s = base.steps * self.frame_s  # it crashed in the frame before
        if self.takeover is None and c.enabled and base.steps == self.impact_frame:
            self._impact(base)

    def _after_frame(self, base: AbstractEnv) -> None:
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
        ego_box = _pose(ego)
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
            count = self._secondary_count()
            self._new_contacts += count - self._counted
            self._counted = count
        else:
            self._new_contacts += len(self.contacts.contacts) - before
        if self.status is None and not _on_road(base.road, ego):
            self.status = STATUS_LEFT_ROAD
        if striker is not None:
            exclude = {id(ego)} if in_impact_contact else set()
            striker.contacts.observe(t, _pose(striker.vehicle),
                                     self._others(base, striker.vehicle, exclude))
            if striker.status is None and not _on_road(base.road, striker.vehicle):
                striker.status = STATUS_LEFT_ROAD
        for run in self.struck.values():
            if run.driving and run.status is None and not _on_road(base.road, run.vehicle):
                run.status = STATUS_LEFT_ROAD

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
            self._apply_agent_action()
        ego.color = TAKEOVER_COLOR

    def _takeover(self, vehicle: VehicleParams, control: ControlSpec, start: EgoState,
                  reference: ReferencePath) -> Takeover:
        return takeover_for(self.scenario, start, reference, vehicle=vehicle, control=control,
                            thresholds=self._thresholds)

    # --- every contact an impact (DESIGN §3.9) ----------------------------------------------

    def _secondary_count(self) -> int:
        """The ego's secondary collisions so far: its impacts after the first where contacts
        are resolved, the overlaps counted otherwise."""
        if not self.scenario.contacts.enabled or self.takeover is None:
            return len(self.contacts.contacts)
        return len(self.crash.secondary(self._name(_highway_env(self.env).vehicle)))

    def _name(self, vehicle) -> str:
        return self._names.setdefault(id(vehicle), f"vehicle_{len(self._names)}")

    def _road_vehicle(self, driven: DrivenVehicle):
        """The road's vehicle that postcrash drives as ``driven``."""
        return _highway_env(self.env).vehicle if driven is self.crash.ego else driven.vehicle

    def _scene_frame(self, base: AbstractEnv, dt: float) -> None:
        """Before the road moves its vehicles: everything postcrash drives through the frame
        together, every contact with the road's others an impact; each driven vehicle's own
        step then writes its pose."""
        if self.takeover is None or not self.scenario.contacts.enabled:
            return
        driving = self.crash.settle()  # the ego (never handed back), a striker, those struck
        driven = [self._road_vehicle(d) for d in driving]
        ours = {id(v) for v in driven}
        radius = self.options.neighbour_radius
        hosts = []
        for v in base.road.vehicles:
            if id(v) in ours or not any(np.linalg.norm(v.position - d.position) <= radius
                                        for d in driven):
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
        self.crash.step(now, dt, driving, hosts, self._take_over)
        for d in self.crash.vehicles():
            if d.driving:
                self._road_vehicle(d).postcrash_advanced = True

    def _take_over(self, body: HostBody, t: float, state: EgoState) -> _Striker:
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
        run = _Striker(vehicle=vehicle, takeover=takeover, where="struck", vehicle_id=body.vid,
                       lane_at_impact=tuple(vehicle.lane_index),
                       speed_before_mps=float(vehicle.speed))
        run.impact_time_s = t
        if old is not None:
            run.earlier = [*old.earlier, old.metrics()]
        vehicle.postcrash_held = False
        vehicle.__class__ = _recovering_vehicle(type(vehicle))
        vehicle.postcrash_takeover = takeover
        vehicle.color = TAKEOVER_COLOR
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
            vehicle = self._striker_vehicle(base, section.vehicle)
            host = {"length": vehicle.LENGTH, "width": vehicle.WIDTH,
                    "speed": float(vehicle.speed)}
        try:
            struck = section.strike(ego_body, ego.LENGTH, ego.WIDTH, **host)
        except impact.NoApproach as e:
            speed = section.speed if section.speed is not None else host["speed"]
            raise InputError(
                f"{self._source}: collision.striker: {speed:.3g} m/s at heading_deg "
                f"{section.heading_deg:g} on the ego's {section.face} face, the ego at "
                f"{ego.speed:.3g} m/s at {self.impact_time:g} s: expected a striker that "
                f"approaches the ego ({e})") from None
        if vehicle is not None:
            self._take_striker(base, vehicle, section, struck)
        return struck

    def _striker_vehicle(self, base: AbstractEnv, where: str):
        """The nearest vehicle of the road on the ego's left or right (in the adjacent lane on
        that side) or behind it (in its lane)."""
        ego, network = base.vehicle, base.road.network
        lane = network.get_lane(ego.lane_index)
        s_ego = lane.local_coordinates(ego.position)[0]
        if where == "behind":
            lanes = [tuple(ego.lane_index)]
        else:
            # highway-env's y axis points right: the side is told in the world frame.
            x, y, psi = from_highway(*ego.position, ego.heading)
            lanes = []
            for index in network.side_lanes(ego.lane_index):
                side = network.get_lane(index)
                cx, cy, _ = from_highway(*side.position(
                    side.local_coordinates(ego.position)[0], 0.0), 0.0)
                left = -math.sin(psi) * (cx - x) + math.cos(psi) * (cy - y) > 0.0
                if left == (where == "left"):
                    lanes.append(tuple(index))
        candidates = [v for v in base.road.vehicles if v is not ego
                      and tuple(v.lane_index) in lanes
                      and (where != "behind" or lane.local_coordinates(v.position)[0] < s_ego)]
        if not candidates:
            side = "behind the ego" if where == "behind" else f"on the ego's {where}"
            raise InputError(f"{self._source}: collision.striker.vehicle = {where!r}: no "
                             f"vehicle {side} at {self.impact_time:g} s")
        return min(candidates, key=lambda v: float(np.linalg.norm(v.position - ego.position)))

    def _take_striker(self, base: AbstractEnv, vehicle, section: StrikerSection,
                      struck: impact.Impact) -> None:
        """Place the striker in contact (its CG where the impact has it in the ego's frame,
        heading ψ + h) and start its takeover from its velocity after the impact, in its own
        body frame, along its own lane continued along its route."""
        ego = base.vehicle
        x, y, psi = from_highway(*ego.position, ego.heading)
        b = struck.striker
        start = EgoState(*struck.striker_in_world(x, y, psi, section.heading_deg))
        bx, by, bpsi = start.x, start.y, start.psi
        lane = vehicle.lane_index
        speed_before = section.speed if section.speed is not None else float(vehicle.speed)
        hx, hy, heading = to_highway(bx, by, bpsi)
        vehicle.position = np.array([hx, hy])
        vehicle.heading = heading
        vehicle.speed = speed_before
        vehicle.on_state_update()
        reference, _ = self._route_path(base, vehicle, lane)
        takeover = self._takeover(self._vehicle.with_overrides(m=b.mass, iz=b.iz),
                                  section.control.spec(), start, reference)
        index = next(i for i, v in enumerate(base.road.vehicles) if v is vehicle)
        self.crash.striker = _Striker(vehicle=vehicle, takeover=takeover, where=section.vehicle,
                                      vehicle_id=f"vehicle_{index}",
                                      lane_at_impact=tuple(lane), speed_before_mps=speed_before)
        vehicle.__class__ = _recovering_vehicle(type(vehicle))
        vehicle.postcrash_takeover = takeover
        vehicle.color = TAKEOVER_COLOR

    def _apply_agent_action(self) -> None:
        a = self._agent_action
        self.takeover.set_input(math.radians(a[0] * self.options.steer_limit_deg),
                                a[1] * self.options.force_limit_n)

    # --- the reference path -------------------------------------------------------------------

    def _lane_path(self, base: AbstractEnv, lane_index) -> ReferencePath:
        """A lane's centreline in the world frame (sampled, unless it is straight)."""
        key = tuple(lane_index)
        if key not in self._lane_paths:
            lane = base.road.network.get_lane(lane_index)
            self._lane_paths[key] = ReferencePath.smoothed(_centreline(lane, 0.0, lane.length),
                                                           transition_m=TRANSITION_M)
        return self._lane_paths[key]

    def _route_path(self, base: AbstractEnv, vehicle,
                    lane_index=None) -> tuple[ReferencePath, list[tuple]]:
        """The vehicle's lane (or ``lane_index``) continued along its route (or, without one,
        the lanes highway-env would take next: the closest), from a little behind it to beyond
        the recovery; and the lanes it takes."""
        network = base.road.network
        index = lane_index or vehicle.lane_index
        lane = network.get_lane(index)
        start = max(0.0, lane.local_coordinates(vehicle.position)[0] - _PATH_BEHIND_M)
        need = (_PATH_BEHIND_M + _PATH_MARGIN_M
                + self.scenario.duration * max(float(vehicle.speed), 1.0))
        route = list(getattr(vehicle, "route", None) or [])
        spans, length = [[tuple(index), lane, start, lane.length]], lane.length - start
        while length < need:
            following = tuple(network.next_lane(index, route=route,
                                                position=lane.position(lane.length, 0.0)))
            # The end of the road (highway-env gives the lane itself); a closed track (a ring,
            # a racetrack) goes round again: a path that stopped short of its start left a car
            # 20 s round a 380 m racetrack past its end, on its straight extension.
            if following == tuple(index):
                break
            ahead = network.get_lane(following)
            end = lane.position(lane.length, 0.0)
            gap = np.linalg.norm(end - ahead.position(0.0, 0.0))
            if gap > _LANE_GAP_M or math.cos(ahead.heading_at(0.0)
                                             - lane.heading_at(lane.length)) < 0.0:
                break
            # highway-env's arcs overrun their end angle (the racetrack's by 1°, 0.35 m into
            # the next lane): the next lane from where this one ends, not back over it (a
            # polyline that doubles back is a cusp to the spline, κ of 1/m); the spline bridges
            # _BRIDGE_M either side of the join, where the lanes' headings and offsets differ.
            start = float(np.clip(ahead.local_coordinates(end)[0], 0.0, ahead.length))
            spans[-1][3] = max(spans[-1][2], lane.length - _BRIDGE_M)
            start = min(ahead.length, start + _BRIDGE_M)
            if gap > _JOIN_M:
                # The route changes lane here (a roundabout's exit from its inner lane): the
                # path changes lane over _LANE_CHANGE_M, as a driver would.
                spans[-1][3] = max(spans[-1][2], lane.length - 0.5 * _LANE_CHANGE_M)
                start = min(ahead.length, 0.5 * _LANE_CHANGE_M)
            index, lane = following, ahead
            spans.append([index, lane, start, lane.length])
            length += lane.length - start
        pieces = [_centreline(lane, start, end) for _, lane, start, end in spans]
        return (ReferencePath.smoothed(_drop_repeats(np.concatenate(pieces)),
                                       transition_m=TRANSITION_M),
                [span[0] for span in spans])

    # --- what an agent sees and gets ------------------------------------------------------------

    def recovery_state(self) -> np.ndarray:
        """[e_y, e_ψ, vy, wz] of the ego (RecoveryObservation's, its docstring says how)."""
        base = _highway_env(self.env)
        ego = base.vehicle
        x, y, psi = from_highway(*ego.position, ego.heading)
        path = self.reference or self._lane_path(base, ego.lane_index)
        e_y, e_psi = path.errors(np.array([x]), np.array([y]), np.array([psi]))
        if self.takeover is None:
            return np.array([e_y[0], e_psi[0], 0.0, 0.0])
        st = self.takeover.state
        return np.array([e_y[0], e_psi[0], st.vy, st.wz])

    def _recovery_reward(self) -> float:
        e_y, e_psi, _, _ = self.recovery_state()
        th = self._thresholds
        penalty = abs(e_y) / th.lateral_error_m + abs(e_psi) / math.radians(th.heading_error_deg)
        collisions, self._new_contacts = self._new_contacts, 0
        return float(-0.5 * penalty - collisions)

    def recovery_metrics(self) -> dict[str, object]:
        """The takeover's metrics and the host's (DESIGN §4)."""
        ego = _highway_env(self.env).vehicle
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
        if self.striker is not None:
            record["striker"] = self.striker.metrics()
        if self.scenario.contacts.enabled:
            name = self._name(ego)
            record["vehicle"] = name  # the ego's name in collisions.parquet
            record.update(self.crash.summary(name))
        return plain(record)

    def collisions(self) -> list[dict[str, object]] | None:
        """Every impact of the episode, the first included (DESIGN §3.9)."""
        return list(self.scene.records) if self.scenario.contacts.enabled else None


class _Striker(DrivenVehicle):
    """A vehicle of the road postcrash drives (a striker, or one struck), by its own takeover
    from its impact on."""

    def __init__(self, *, vehicle, takeover: Takeover, where: str, vehicle_id: str,
                 lane_at_impact: tuple, speed_before_mps: float) -> None:
        super().__init__(vehicle_id, takeover, vehicle.LENGTH, vehicle.WIDTH)
        self.vehicle = vehicle
        self.where = where
        self.vehicle_id = vehicle_id
        self.lane_at_impact = lane_at_impact
        self.speed_before_mps = speed_before_mps
        self.contacts = ContactLog()
        self.impact_time_s: float | None = None  # when the scene took it over
        self.earlier: list[dict[str, object]] = []  # its metrics before it was struck again
        self._impact_contact = True
        self._last_touch_s = 0.0

    def hand_back(self) -> None:
        """highway-env drives it again: its own behaviour."""
        super().hand_back()
        v = self.vehicle
        v.postcrash_takeover = None
        if hasattr(v, "target_lane_index"):  # a ControlledVehicle steers to this lane
            v.target_lane_index = v.lane_index

    def hold(self) -> None:
        """A static obstacle where it came to rest, the road's traffic queueing behind it and
        changing lanes round it (DESIGN §3.9)."""
        super().hold()
        self.vehicle.postcrash_held = True
        self.vehicle.speed = 0.0

    def in_impact_contact(self, t: float, ego_pose: tuple) -> bool:
        """Whether the impact's own contact with the ego lasts at t: until the two have not
        overlapped for CONTACT_MERGE_S (ContactLog's one collision); a contact after it is a
        secondary collision."""
        if self._impact_contact:
            if overlap(corners(*ego_pose), corners(*_pose(self.vehicle))):
                self._last_touch_s = t
            elif t - self._last_touch_s > CONTACT_MERGE_S:
                self._impact_contact = False
        return self._impact_contact

    def metrics(self) -> dict[str, object]:
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        v = self.vehicle
        record.update({
            "vehicle": self.where, "vehicle_id": self.vehicle_id,
            "mass_kg": self.takeover.vehicle.m, "iz_kgm2": self.takeover.vehicle.iz,
            "length_m": v.LENGTH, "width_m": v.WIDTH,
            "speed_before_impact_mps": self.speed_before_mps,
            "lane_at_impact": list(self.lane_at_impact), "lane_at_end": list(v.lane_index),
            "outcome": self.final_outcome(),
            **self.contacts.record(),
        })
        if self.earlier:
            record["earlier"] = self.earlier
        return record

    def vehicle_record(self) -> dict[str, object]:
        return {**self.metrics(), "impact_time_s": self.impact_time_s}


def _pose(vehicle) -> tuple[float, float, float, float, float]:
    """(x, y, ψ, length, width) of a vehicle in the world frame, as ContactLog takes it."""
    return (*from_highway(*vehicle.position, vehicle.heading), vehicle.LENGTH, vehicle.WIDTH)


def _drive(vehicle, takeover: Takeover, dt: float) -> None:
    """One frame of a vehicle postcrash drives, written back to highway-env (the scene has
    advanced it already where contacts are resolved)."""
    if getattr(vehicle, "postcrash_advanced", False):
        vehicle.postcrash_advanced = False
        st = takeover.state
    else:
        st = takeover.advance(dt)
    x, y, heading = to_highway(st.x, st.y, st.psi)
    vehicle.position = np.array([x, y])
    vehicle.heading = heading
    vehicle.speed = st.vx  # along the heading: what followers' IDM sees
    if hasattr(vehicle, "lateral_speed"):  # BicycleVehicle's state
        vehicle.lateral_speed, vehicle.yaw_rate = -st.vy, -st.wz
    vehicle.impact = None
    vehicle.crashed = False
    vehicle.on_state_update()


def injection(env: gymnasium.Env) -> CollisionInjection:
    """The CollisionInjection in a stack of wrappers (gymnasium.make adds its own)."""
    while not isinstance(env, CollisionInjection):
        if not isinstance(env, gymnasium.Wrapper):
            raise ValueError("no CollisionInjection among the environment's wrappers")
        env = env.env
    return env


def _highway_env(env: gymnasium.Env) -> AbstractEnv:
    base = env.unwrapped
    if not isinstance(base, AbstractEnv):
        raise TypeError(f"{SOURCE}: {type(base).__name__} is not a highway-env environment")
    if isinstance(base.action_type, MultiAgentAction) or \
            base.config.get("controlled_vehicles", 1) != 1:
        raise ValueError(f"{SOURCE}: {type(base).__name__} has several controlled vehicles; "
                         "the wrapper takes over one ego")
    return base


def episode_end_s(base: AbstractEnv) -> float | None:
    """When the environment's own episode ends (its config's ``duration``, s, where it
    truncates there; None for one that never does: merge-v0, two-way-v0, lane-keeping-v0)."""
    duration = base.config.get("duration")
    if not isinstance(duration, (int, float)) or duration <= 0:
        return None
    now = base.time
    try:
        base.time = duration
        ends = bool(base._is_truncated())
    finally:
        base.time = now
    return float(duration) if ends else None


def _frequencies(base: AbstractEnv) -> dict[str, int]:
    c = base.config
    return {"simulation_frequency": int(c["simulation_frequency"]),
            "policy_frequency": int(c["policy_frequency"])}


def env_idle_action(base: AbstractEnv):
    """The environment's action that leaves its ego to its own behaviour."""
    action_type = base.action_type
    if isinstance(action_type, DiscreteMetaAction):
        return action_type.actions_indexes["IDLE"]
    if isinstance(action_type, ContinuousAction) and isinstance(base.action_space, spaces.Box):
        return np.zeros(base.action_space.shape, dtype=base.action_space.dtype)
    return None


_VEHICLE_CLASSES: dict[type, type] = {}
_ROAD_CLASSES: dict[type, type] = {}


def _recovering_vehicle(cls: type) -> type:
    """A vehicle's class with a takeover (the ego's, a striker's): its own ``act``/``step``
    until ``postcrash_takeover`` is set."""
    if getattr(cls, "_postcrash_driven", False):
        return cls
    if cls not in _VEHICLE_CLASSES:
        def act(self, action=None):
            if self.postcrash_takeover is None:
                super(recovering, self).act(action)

        def step(self, dt):
            if self.postcrash_held:  # a wreck: a static obstacle where it came to rest
                self.speed, self.impact, self.crashed = 0.0, None, False
            elif self.postcrash_takeover is None:
                super(recovering, self).step(dt)
            else:
                _drive(self, self.postcrash_takeover, dt)

        recovering = type(f"Recovering{cls.__name__}", (cls,),
                          {"act": act, "step": step, "postcrash_takeover": None,
                           "postcrash_held": False, "_postcrash_driven": True,
                           "__module__": __name__})
        _VEHICLE_CLASSES[cls] = recovering
    return _VEHICLE_CLASSES[cls]


def _recovering_road(cls: type) -> type:
    """The road's class with the impact before a frame and the watch after it; a plain Road
    gets the vectorized neighbour search too (FastRoad: the same answers, faster)."""
    if getattr(cls, "_postcrash_road", False):
        return cls
    if cls not in _ROAD_CLASSES:
        bases = (FastRoad,) if cls is Road else (cls,)

        def act(self):
            env = self.postcrash.env.unwrapped
            self.postcrash._before_frame(env)
            super(recovering, self).act()

        def step(self, dt):
            self.postcrash._scene_frame(self.postcrash.env.unwrapped, dt)
            super(recovering, self).step(dt)
            self.postcrash._after_frame(self.postcrash.env.unwrapped)

        recovering = type(f"Recovering{cls.__name__}", bases,
                          {"act": act, "step": step, "_postcrash_road": True,
                           "__module__": __name__})
        _ROAD_CLASSES[cls] = recovering
    return _ROAD_CLASSES[cls]


def _on_road(road: Road, vehicle) -> bool:
    """Its centre within _OFF_ROAD_M of some lane of the network: its own (the closest, by
    highway-env's measure that weighs the heading in) first, then any. (A route's lanes do not
    always join: a roundabout's exit starts a little outside its ring.)"""
    if vehicle.lane.on_lane(vehicle.position, margin=_OFF_ROAD_M):
        return True
    return any(lane.on_lane(vehicle.position, margin=_OFF_ROAD_M)
               for lane in road.network.lanes_list())


def _centreline(lane, start: float, end: float) -> np.ndarray:
    """World-frame points of a lane's centreline from station ``start`` to ``end``."""
    if isinstance(lane, StraightLane):
        s = np.array([start, end])
    else:
        s = np.linspace(start, end, max(2, int((end - start) / _LANE_SAMPLE_M) + 1))
    return np.array([from_highway(*lane.position(si, 0.0), 0.0)[:2] for si in s])


def _drop_repeats(points: np.ndarray) -> np.ndarray:
    """Consecutive lanes share their end points: one of each."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return points[np.concatenate([[True], step > 1e-6])]
