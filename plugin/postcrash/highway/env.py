"""``postcrash/CollisionRecovery-v0``: post-collision recovery on highway-env's highway.

The ego drives under highway-env's own control (its lane and speed controllers, in its lane at
``ego_speed``) until the impact at ``collision.time``; from then on the shared Takeover object
drives it, with RK4 sub-steps inside every highway-env frame, and the IDM/MOBIL traffic reacts
to where it is.
A secondary collision is recorded, it does not end the episode or freeze the ego. At the end of
an episode ``info["recovery"]`` holds the recovery metrics.

Actions: ``action_mode = "heuristic"`` (the paper's law drives; the action is ignored) or
``"agent"``: a = (steering, force) in [-1, 1]², steering = a0·steer_limit_deg (left positive),
tractive force = F_i + a1·force_limit_n, so a zero action is "no control".

Observation: a dict. ``"kinematics"`` is highway-env's kinematics observation (config
"observation"); ``"recovery"`` is [e_y (m, left of the lane centre positive), e_ψ (rad),
vy (m/s, left positive), wz (rad/s, counter-clockwise)] of the ego in the world frame, all zero
until the impact but e_y, e_ψ.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.action import action_factory
from highway_env.envs.common.observation import ObservationType, observation_factory
from highway_env.envs.highway_env import HighwayEnv
from highway_env.road.lane import StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle

from postcrash.contacts import ContactLog
from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.highway.frames import from_highway, to_highway
from postcrash.highway.road import FastRoad
from postcrash.path import ReferencePath
from postcrash.scenario import ControlSection, MetricsSection, ModelSection, VehicleSection
from postcrash.takeover import EgoState, Takeover, steps_in

STATUS_LEFT_ROAD = "left_road"
TAKEOVER_COLOR = (230, 120, 0)  # the ego while postcrash drives it
_LANE_SAMPLE_M = 1.0  # spacing of the points of a curved lane's reference polyline
_PATH_BEHIND_M = 30.0  # the reference path starts this far behind the ego
_PATH_MARGIN_M = 200.0  # and reaches this far beyond the recovery's duration at its speed


def _load_kernel() -> None:
    """Load (or compile) the RK4 kernel once a process, before an episode runs, so the first
    impact does not stall a frame."""
    Takeover(vehicle=VehicleSection().params(), model="generalized",
             control=ControlSpec(kind="none", law=RecoveryLaw(kind="none")),
             start=EgoState(30.0, 0.0, 0.0, 0.0, 0.0, 0.0), substep=0.01, log_interval=0.01,
             duration=0.01, reference=ReferencePath.straight()).advance(0.01)


class RecoveringVehicle(ControlledVehicle):
    """The ego: highway-env's own lane and speed controller (its ego's, with no action given)
    until the impact, the postcrash model after it."""

    takeover: Takeover | None = None

    def act(self, action: dict | str | None = None) -> None:
        if self.takeover is None:
            super().act(action)

    def step(self, dt: float) -> None:
        if self.takeover is None:
            super().step(dt)
            return
        st = self.takeover.advance(dt)
        x, y, heading = to_highway(st.x, st.y, st.psi)
        self.position = np.array([x, y])
        self.heading = heading
        self.speed = st.vx  # along the heading: what followers' IDM sees
        # highway-env would push a colliding vehicle aside and brake it to a halt; the model
        # drives on, and the collision is recorded by the environment.
        self.impact = None
        self.crashed = False
        self.on_state_update()


class RecoveryObservation(ObservationType):
    def __init__(self, env: CollisionRecoveryEnv, kinematics: ObservationType) -> None:
        super().__init__(env)
        self.kinematics = kinematics

    def space(self) -> spaces.Dict:
        return spaces.Dict({
            "kinematics": self.kinematics.space(),
            "recovery": spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32),
        })

    def observe(self) -> dict[str, np.ndarray]:
        return {"kinematics": self.kinematics.observe(),
                "recovery": self.env.recovery_state().astype(np.float32)}


class CollisionRecoveryEnv(HighwayEnv):
    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        _load_kernel()
        super().__init__(config, render_mode)

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        utils.update_config(config, {
            "lanes_count": 3,
            "vehicles_count": 20,
            "vehicles_density": 1.5,
            "simulation_frequency": 10,  # [Hz], a whole number of sub-steps a frame
            "policy_frequency": 1,  # [Hz]; the heuristic ignores actions, an agent wants more
            "initial_lane_id": 1,
            "ego_speed": 30.0,  # [m/s] the ego's IDM target and initial speed
            "speed_limit": 40.0,  # [m/s] traffic starts at 0.7-0.8 of it, about the ego's speed
            "vehicles_behind": 0.4,  # share of the traffic placed behind the ego
            "ego_clearance_m": 120.0,  # [m] free road ahead of the ego in its lane at the start
            "traffic_collisions": False,  # check the traffic's collisions among itself too
            "collision": {"time": 5.0, "vy0": 20.0, "wz0": 0.0, "enabled": True},  # [s, m/s, rad/s]
            "recovery_duration": 20.0,  # [s] the episode ends this long after the impact
            "substep": 0.001,  # [s] RK4 step
            "log_interval": 0.01,  # [s] trajectory rows
            "vehicle": {"preset": "paper"},  # postcrash's [vehicle] section
            "model": {"name": "generalized"},  # postcrash's [model] section
            "control": {"preset": "paper-case1-generalized"},  # postcrash's [control] section
            "metrics": {},  # postcrash's [metrics] thresholds
            "action_mode": "heuristic",  # or "agent"
            "steer_limit_deg": 2.0,  # [deg] agent mode: steering at action +-1
            "force_limit_n": 2000.0,  # [N] agent mode: force on top of F_i at action +-1
            "neighbour_radius": 100.0,  # [m] vehicles watched for decelerations
            "duration": None,  # [s] derived: collision time + recovery duration
        })
        return config

    def configure(self, config: dict) -> None:
        super().configure(config)
        c = self.config
        c["duration"] = c["collision"]["time"] + c["recovery_duration"]
        frame = 1.0 / c["simulation_frequency"]
        steps_in(frame, c["substep"], "a highway-env frame (1 / simulation_frequency)")
        if c["simulation_frequency"] % c["policy_frequency"]:
            raise ValueError("simulation_frequency must be a multiple of policy_frequency")
        if c["action_mode"] not in ("heuristic", "agent"):
            raise ValueError(f"action_mode {c['action_mode']!r}: expected 'heuristic' or 'agent'")
        self._vehicle = VehicleSection(**c["vehicle"]).params()
        self._model = ModelSection(**c["model"])
        self._control = ControlSection(**c["control"]).spec()
        self._thresholds = MetricsSection(**c["metrics"]).thresholds()

    def update_metadata(self, video_real_time_ratio: float = 1) -> None:
        # Videos play in real time: one frame a simulation step at the simulation frequency.
        super().update_metadata(video_real_time_ratio=1)

    def define_spaces(self) -> None:
        kinematics = observation_factory(self, self.config["observation"])
        self.observation_type = RecoveryObservation(self, kinematics)
        self.action_type = action_factory(self, self.config["action"])  # the ego ignores it
        self.observation_space = self.observation_type.space()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _reset(self) -> None:
        self._lane_paths: dict[tuple, ReferencePath] = {}
        super()._reset()
        self.frame = 0
        self.takeover: Takeover | None = None
        self.impact_lane = None
        self.reference: ReferencePath | None = None
        self.contacts = ContactLog()
        self.max_neighbour_decel_mps2 = 0.0
        self.status: str | None = None
        self._new_contacts = 0

    def _create_road(self) -> None:
        self.road = FastRoad(
            network=RoadNetwork.straight_road_network(self.config["lanes_count"],
                                                      speed_limit=self.config["speed_limit"]),
            np_random=self.np_random, record_history=self.config["show_trajectories"],
            neighbour_vehicles_connected_lanes=self.config["neighbour_vehicles_connected_lanes"])

    def _create_vehicles(self) -> None:
        """Traffic behind the ego and ahead of it, as highway-env places it: each new vehicle
        goes ahead of the others, at a random spacing set by vehicles_density."""
        others = utils.class_from_path(self.config["other_vehicles_type"])
        count = self.config["vehicles_count"]
        behind = round(count * self.config["vehicles_behind"])
        spacing = 1.0 / self.config["vehicles_density"]
        for i in range(count + 1):
            if i == behind:
                placed = Vehicle.create_random(self.road, speed=self.config["ego_speed"],
                                               lane_id=self.config["initial_lane_id"],
                                               spacing=self.config["ego_spacing"])
                # The ego: in its lane at ego_speed, under highway-env's control, until the impact.
                ego = RecoveringVehicle(self.road, placed.position, placed.heading,
                                        placed.speed, target_speed=self.config["ego_speed"])
                ego.color = VehicleGraphics.EGO_COLOR
                self.controlled_vehicles = [ego]
                self.road.vehicles.append(ego)
            else:
                vehicle = others.create_random(self.road, spacing=spacing)
                vehicle.randomize_behavior()
                # As in highway-env's fast highway: the traffic's collisions with each other are
                # not checked unless asked for; the ego's always are.
                vehicle.check_collisions = self.config["traffic_collisions"]
                self.road.vehicles.append(vehicle)
        self._clear_ahead()

    def _clear_ahead(self) -> None:
        """The ego holds its speed up to the impact (the paper's presets are made for 30 m/s),
        so it must not close on a slower leader before it: vehicles ahead in its lane start at
        least ``ego_clearance_m`` ahead and aim at least 3 m/s faster than the ego."""
        ego = self.vehicle
        lane = self.road.network.get_lane(ego.lane_index)
        s_ego = lane.local_coordinates(ego.position)[0]
        ahead = [v for v in self.road.vehicles if v is not ego and v.lane_index == ego.lane_index
                 and lane.local_coordinates(v.position)[0] > s_ego]
        if not ahead:
            return
        nearest = min(lane.local_coordinates(v.position)[0] for v in ahead) - s_ego
        shift = max(0.0, self.config["ego_clearance_m"] - nearest)
        for v in ahead:
            v.position = v.position + shift * lane.direction
            v.target_speed = max(v.target_speed, self.config["ego_speed"] + 3.0)
            v.on_state_update()

    # --- one policy step: several highway-env frames -------------------------------------------

    def _simulate(self, action=None) -> None:
        frames = self.config["simulation_frequency"] // self.config["policy_frequency"]
        dt = 1.0 / self.config["simulation_frequency"]
        for frame in range(frames):
            t = self.frame * dt
            c = self.config["collision"]
            if self.takeover is None and c["enabled"] and t >= c["time"] - 0.5 * dt:
                self._impact()
            if self.takeover is not None and self.config["action_mode"] == "agent":
                self._apply(action)
            self.road.act()
            self.road.step(dt)
            self.frame += 1
            self.steps += 1
            if self.takeover is not None:
                self._observe_traffic(self.frame * dt)
            if frame < frames - 1:
                self._automatic_rendering()
        self.enable_auto_render = False

    def _impact(self) -> None:
        ego = self.vehicle
        x, y, psi = from_highway(*ego.position, ego.heading)
        c = self.config["collision"]
        self.impact_lane = ego.lane_index
        self.reference = self._route_path(ego)
        control = self._control
        if self.config["action_mode"] == "agent":
            control = ControlSpec(kind="external",
                                  law=RecoveryLaw(kind="external", f_i=control.law.f_i))
        self.takeover = Takeover(
            vehicle=self._vehicle, model=self._model.name, control=control,
            start=EgoState(vx=ego.speed, vy=c["vy0"], wz=c["wz0"], x=x, y=y, psi=psi),
            substep=self.config["substep"], log_interval=self.config["log_interval"],
            duration=self.config["recovery_duration"], reference=self.reference,
            thresholds=self._thresholds, min_speed=self._model.min_speed,
            tyres=self._model.tyres)
        ego.takeover = self.takeover
        ego.color = TAKEOVER_COLOR
        self.impact_time = self.frame / self.config["simulation_frequency"]

    def _lane_path(self, lane_index) -> ReferencePath:
        """A lane's centreline in the world frame (sampled, unless it is straight)."""
        key = tuple(lane_index)
        if key not in self._lane_paths:
            lane = self.road.network.get_lane(lane_index)
            self._lane_paths[key] = ReferencePath.smoothed(_centreline(lane, 0.0, lane.length))
        return self._lane_paths[key]

    def _route_path(self, vehicle: Vehicle) -> ReferencePath:
        """The vehicle's lane continued along its route (or, without one, the lanes highway-env
        would take next: the closest), from a little behind it to beyond the recovery."""
        network = self.road.network
        index = vehicle.lane_index
        lane = network.get_lane(index)
        start = max(0.0, lane.local_coordinates(vehicle.position)[0] - _PATH_BEHIND_M)
        need = (_PATH_BEHIND_M + _PATH_MARGIN_M
                + self.config["recovery_duration"] * max(vehicle.speed, 1.0))
        route = list(getattr(vehicle, "route", None) or [])
        pieces, length = [], 0.0
        while True:
            pieces.append(_centreline(lane, start, lane.length))
            length += lane.length - start
            following = network.next_lane(index, route=route,
                                          position=lane.position(lane.length, 0.0))
            if length >= need or tuple(following) == tuple(index):
                break
            index, lane, start = following, network.get_lane(following), 0.0
        return ReferencePath.smoothed(np.concatenate(pieces))

    def _apply(self, action) -> None:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.takeover.set_input(math.radians(a[0] * self.config["steer_limit_deg"]),
                                a[1] * self.config["force_limit_n"])

    def _observe_traffic(self, t: float) -> None:
        ego = self.vehicle
        ex, ey, epsi = from_highway(*ego.position, ego.heading)
        others = []
        radius = self.config["neighbour_radius"]
        for i, v in enumerate(self.road.vehicles):
            if v is ego or np.linalg.norm(v.position - ego.position) > radius:
                continue
            self.max_neighbour_decel_mps2 = max(self.max_neighbour_decel_mps2,
                                                -float(v.action.get("acceleration", 0.0)))
            others.append((f"vehicle_{i}", *from_highway(*v.position, v.heading),
                           v.LENGTH, v.WIDTH))
        before = len(self.contacts.contacts)
        self.contacts.observe(t, (ex, ey, epsi, ego.LENGTH, ego.WIDTH), others)
        self._new_contacts += len(self.contacts.contacts) - before
        if self.status is None and not ego.on_road:
            self.status = STATUS_LEFT_ROAD

    # --- what an agent sees and gets ------------------------------------------------------------

    def recovery_state(self) -> np.ndarray:
        ego = self.vehicle
        x, y, psi = from_highway(*ego.position, ego.heading)
        path = self.reference or self._lane_path(ego.lane_index)
        e_y, e_psi = path.errors(np.array([x]), np.array([y]), np.array([psi]))
        if self.takeover is None:
            return np.array([e_y[0], e_psi[0], 0.0, 0.0])
        st = self.takeover.state
        return np.array([e_y[0], e_psi[0], st.vy, st.wz])

    def _reward(self, action) -> float:
        """After the impact: minus the lateral and heading errors in units of their recovery
        thresholds, and minus 1 for each new secondary collision; 0 before it."""
        if self.takeover is None:
            return 0.0
        e_y, e_psi, _, _ = self.recovery_state()
        th = self._thresholds
        penalty = abs(e_y) / th.lateral_error_m + abs(e_psi) / math.radians(th.heading_error_deg)
        collisions, self._new_contacts = self._new_contacts, 0
        return float(-0.5 * penalty - collisions)

    def _rewards(self, action) -> dict[str, float]:
        return {}

    def _is_terminated(self) -> bool:
        return self.status == STATUS_LEFT_ROAD

    def _is_truncated(self) -> bool:
        return self.frame >= round(self.config["duration"] * self.config["simulation_frequency"])

    def _info(self, obs, action=None) -> dict:
        info = {"speed": self.vehicle.speed, "takeover": self.takeover is not None,
                "secondary_collisions": len(self.contacts.contacts)}
        if self.takeover is not None and (self._is_truncated() or self._is_terminated()):
            info["recovery"] = self.recovery_metrics()
        return info

    def recovery_metrics(self) -> dict[str, object]:
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        record.update({
            "impact_time_s": self.impact_time,
            "vx0_mps": self.takeover.start.vx,
            "lane_at_impact": list(self.impact_lane),
            "lane_at_end": list(self.vehicle.lane_index),
            "back_in_original_lane": tuple(self.vehicle.lane_index) == tuple(self.impact_lane),
            **self.contacts.record(),
            "max_neighbour_decel_mps2": self.max_neighbour_decel_mps2,
        })
        return record


def _centreline(lane, start: float, end: float) -> np.ndarray:
    """World-frame points of a lane's centreline from station ``start`` to ``end``."""
    if isinstance(lane, StraightLane):
        s = np.array([start, end])
    else:
        s = np.linspace(start, end, max(2, int((end - start) / _LANE_SAMPLE_M) + 1))
    return np.array([from_highway(*lane.position(si, 0.0), 0.0)[:2] for si in s])
