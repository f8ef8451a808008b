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
and whose ``step`` watches the traffic after every frame (vehicles.py). Nothing changes before
the impact. The episode's recovery is a ``RoadHost`` (host.py), made at each reset.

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

from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.driven import STATUS_LEFT_ROAD
from postcrash.errors import InputError
from postcrash.highway.host import RoadHost
from postcrash.highway.making import missing_package_error
from postcrash.highway.striker import STRIKER_POSITIONS
from postcrash.highway.vehicles import recovering_road, recovering_vehicle
from postcrash.scenario import HIGHWAY_ENV_KEYS, Scenario, from_keywords, validate

SOURCE = "postcrash.highway.CollisionInjection"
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
    def for_scenario(cls, env: gymnasium.Env, scenario: Scenario, source: str = "scenario",
                     step_on: bool = False) -> CollisionInjection:
        """The wrapper for a loaded scenario (``postcrash run``), checked again against the
        environment it wraps (its frequencies); errors name ``source``. With ``step_on`` the
        episode goes on past the ego's recovery until every vehicle postcrash drives has come
        to the end of its window, or to the environment's own end (its config's ``duration``,
        where it has one): the wrecks of a run are on its road."""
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
        self.step_on = step_on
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
        self.host: RoadHost | None = None  # the episode's, from each reset
        self.step_on = False  # past the ego's end, until every driven vehicle's window ends

    def __getattr__(self, name: str):
        # The episode's state is its RoadHost's (host.py): the ego's takeover, a striker, the
        # vehicles struck, the scene, its status; None before the first reset.
        if name in _EPISODE:
            host = self.__dict__.get("host")
            return None if host is None else getattr(host, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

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
        self.host = RoadHost(self, base)
        ego, road = base.vehicle, base.road
        ego.__class__ = recovering_vehicle(type(ego))
        ego.postcrash_takeover = None
        road.__class__ = recovering_road(type(road))
        road.postcrash = self.host
        if self._arrange_scene(base):
            obs = base.observation_type.observe()
        return obs, info

    def step(self, action):
        base, host = _highway_env(self.env), self.host
        if self.options.action_mode == "agent":
            host.agent_action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            if host.takeover is not None:
                host.apply_agent_action()
            action = env_idle_action(base)
        obs, reward, env_terminated, env_truncated, info = self.env.step(action)
        if host.takeover is not None:
            reward = host.recovery_reward()
        # Neither the environment's own duration nor its ego's crash ends the episode (a
        # baseline without the impact runs as long): the recovery's end does, or stepping on,
        # the end of every driven vehicle's window after it.
        left_road = host.status == STATUS_LEFT_ROAD
        ended = left_road or base.steps >= self.end_frame
        if ended and self.step_on and host.takeover is not None:
            host.end_ego()
            ended = not host.windows_open(base.steps * self.frame_s, episode_end_s(base))
            left_road = host.ego_left_road
        terminated = ended and left_road
        truncated = ended and not terminated
        info = {**info, "takeover": host.takeover is not None,
                "secondary_collisions": host.secondary_count(),
                "env_terminated": bool(env_terminated), "env_truncated": bool(env_truncated)}
        if host.takeover is not None:
            if "crashed" in info:
                info["crashed"] = False
            if terminated or truncated:
                info["recovery"] = host.recovery_metrics()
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


    # --- what an agent sees and gets ------------------------------------------------------------

    def recovery_state(self) -> np.ndarray:
        """[e_y, e_ψ, vy, wz] of the ego (RecoveryObservation's, its docstring says how)."""
        return self.host.recovery_state()

    def recovery_metrics(self) -> dict[str, object]:
        """The takeover's metrics and the host's (DESIGN §4)."""
        return self.host.recovery_metrics()

    def collisions(self) -> list[dict[str, object]] | None:
        """Every impact of the episode, the first included (DESIGN §3.9)."""
        return self.host.collisions()


# What a CollisionInjection gives of its episode, from its RoadHost.
_EPISODE = ("takeover", "reference", "impact_time", "impact_lane", "env_crash_s",
            "speed_before_impact", "impact", "contacts", "crash", "striker", "struck", "scene",
            "status", "path_lanes", "max_neighbour_decel_mps2", "_route_path")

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
