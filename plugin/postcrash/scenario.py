"""Scenario files (DESIGN §5): TOML, strict, every key overridable with ``--set``.

Validation happens here, once, at the edge; everything past ``load_scenario`` trusts its input.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from postcrash import control, vehicle
from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.errors import InputError
from postcrash.metrics import Thresholds
from postcrash.vehicle import VehicleParams

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class VehicleSection(_Section):
    preset: str = "paper"
    m: Positive | None = None
    iz: Positive | None = None
    lf: Positive | None = None
    lr: Positive | None = None
    c_af: Positive | None = None
    c_ar: Positive | None = None
    mu0: NonNegative | None = None
    mu1: NonNegative | None = None
    g: Positive | None = None
    k_d: NonNegative | None = None
    mass_scale: Positive = 1.0  # the mass (preset or m) times this: load variations
    friction: Positive | None = None  # tyre-road friction coefficient (preset: 1.0)
    max_steer_rad: Positive | None = None  # actuator limits; the paper's vehicle has none
    max_steer_rate_rad_s: Positive | None = None
    max_force_n: Positive | None = None  # N, tractive force F_xt
    max_brake_n: Positive | None = None  # N, braking force -F_xt

    @model_validator(mode="after")
    def _known_preset(self) -> VehicleSection:
        if self.preset not in vehicle.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(vehicle.PRESETS)}")
        return self

    def params(self) -> VehicleParams:
        overrides = {k: v for k, v in self if k not in ("preset", "mass_scale") and v is not None}
        preset = vehicle.PRESETS[self.preset]
        if self.mass_scale != 1.0:
            overrides["m"] = overrides.get("m", preset.m) * self.mass_scale
        return preset.with_overrides(**overrides) if overrides else preset


class ModelSection(_Section):
    name: Literal["generalized", "reference_3dof"] = "generalized"
    tyres: Literal["linear", "fiala", "pacejka"] = "linear"  # linear: the paper's (DESIGN §3.6)
    min_speed: Positive = 1.0  # m/s; below it the kinematic model takes over (DESIGN §3.5)


class CollisionSection(_Section):
    vx0: Positive = 30.0  # m/s, model backend; a host's ego brings its own speed
    vy0: float = 0.0  # m/s
    wz0: float = 0.0  # rad/s
    time: NonNegative = 0.0  # s, host backends: simulation time of the impact
    vehicle: str = "ego"  # host backends: the vehicle struck
    enabled: bool = True  # false: the same scenario without the impact, as a baseline
    handback: bool = True  # host backends: the host drives the ego again after `duration`


class SumoSection(_Section):
    network: str  # .net.xml, relative to the scenario file
    routes: str | list[str]  # .rou.xml file(s), relative to the scenario file
    step_length: Positive = 0.1  # s
    lateral_resolution: Positive = 0.8  # m, sublane model: neighbours see the ego's offset
    seed: Annotated[int, Field(ge=0)] = 42
    scale: Positive = 1.0  # SUMO's --scale: the routes' traffic times this
    end: Positive = 3600.0  # s, simulation end
    gui: bool = False  # sumo-gui through TraCI (needs a display)
    interface: Literal["libsumo", "traci"] = "libsumo"
    cg_to_front: Positive | None = None  # m, CG to front bumper; default half the length
    neighbour_radius: Positive = 100.0  # m, vehicles this close to the ego are watched
    ssm_range: Positive = 50.0  # m, SSM device range

    @field_validator("network", "routes")
    @classmethod
    def _existing(cls, value: str | list[str], info: ValidationInfo) -> str | list[str]:
        base = Path((info.context or {}).get("base", "."))
        paths = [value] if isinstance(value, str) else value
        resolved = []
        for p in paths:
            full = (base / p).resolve()
            if not full.is_file():
                raise ValueError(f"|{p!r}|an existing file (looked for {full})")
            resolved.append(str(full))
        return resolved[0] if isinstance(value, str) else resolved


TUNE_START = "paper-case2-generalized"  # tuned's starting point without a preset
_LAW_FIELDS = ("k_dir", "a1_deg", "k1", "tau0", "tau1", "tau2", "tau3", "a_c", "tau_c1", "tau_c2")


class ControlSection(_Section):
    """The recovery controller (DESIGN §3.8); the law's fields are the paper's (heuristic, and
    tuned's starting point)."""

    kind: Literal["heuristic", "none", "brake", "feedback", "tuned"] = "heuristic"
    preset: str | None = None
    k_dir: float | None = None
    a1_deg: float | None = None
    k1: float | None = None
    tau0: NonNegative | None = None
    tau1: NonNegative | None = None
    tau2: NonNegative | None = None
    tau3: NonNegative | None = None
    a_c: float | None = None
    tau_c1: NonNegative | None = None
    tau_c2: NonNegative | None = None
    f_i: float | None = None
    feedforward: bool = True  # heuristic: plus the steady-state steering for the curvature
    rate_hz: Positive = 100.0  # Hz, closed-loop update rate (a whole number of substeps)
    max_steer_rad: Positive = 0.5  # feedback
    max_steer_rate_rad_s: Positive = 0.6  # feedback
    brake_decel_mps2: Positive = 6.0  # brake
    brake_until_mps: NonNegative = 10.0 / 3.6  # brake: released at 10 km/h
    # The model feedback's gains and tuned's law are designed on (default: the run's own).
    design_model: Literal["generalized", "reference_3dof"] | None = None
    tune_budget: Annotated[int, Field(gt=0)] = 1600  # tuned: model runs the search may take
    tune_seed: Annotated[int, Field(ge=0)] = 0  # tuned
    tune_substep: Positive = 0.01  # s, tuned: the search's RK4 step

    @model_validator(mode="after")
    def _complete_and_ordered(self) -> ControlSection:
        if self.preset is not None and self.preset not in control.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(control.PRESETS)}")
        if self.kind in ("none", "brake", "feedback"):
            return self
        if self.kind == "tuned" and self.preset is None:
            return self  # the search starts from TUNE_START
        if self.preset is None:
            missing = [k for k in _LAW_FIELDS if getattr(self, k) is None]
            if missing:
                raise ValueError(f"{missing[0]}|missing|a value, or a control preset")
        law = self.law()
        if not law.tau0 < law.tau1 <= law.tau2 < law.tau3:
            raise ValueError(f"tau0|{law.tau0}, tau1 {law.tau1}, tau2 {law.tau2}, tau3 "
                             f"{law.tau3}|tau0 < tau1 <= tau2 < tau3")
        if not law.tau_c1 < law.tau_c2:
            raise ValueError(f"tau_c1|{law.tau_c1}, tau_c2 {law.tau_c2}|tau_c1 < tau_c2")
        return self

    def law(self) -> RecoveryLaw:
        """The paper's law of a "heuristic" or "none" section; tuned's starting point."""
        if self.preset is not None:
            base = control.PRESETS[self.preset]
        else:
            base = control.PRESETS[TUNE_START] if self.kind == "tuned" else RecoveryLaw()
        overrides = {k: getattr(self, k) for k in (*_LAW_FIELDS, "f_i")
                     if getattr(self, k) is not None}
        kind = self.kind if self.kind in ("heuristic", "none") else "heuristic"
        if kind != base.kind:
            overrides["kind"] = kind
        return base.with_overrides(**overrides) if overrides else base

    def spec(self) -> ControlSpec:
        return ControlSpec(
            kind=self.kind, law=self.law(), feedforward=self.feedforward, rate_hz=self.rate_hz,
            max_steer_rad=self.max_steer_rad, max_steer_rate_rad_s=self.max_steer_rate_rad_s,
            brake_decel_mps2=self.brake_decel_mps2, brake_until_mps=self.brake_until_mps,
            design_model=self.design_model, tune_budget=self.tune_budget,
            tune_seed=self.tune_seed, tune_substep=self.tune_substep)


class MetricsSection(_Section):
    lateral_error_m: Positive = 0.5
    heading_error_deg: Positive = 2.0
    yaw_rate_rad_s: Positive = 0.05
    hold_s: NonNegative = 2.0

    def thresholds(self) -> Thresholds:
        return Thresholds(**dict(self))


# [highway] keys that are highway-env config keys; an environment gets those its own config has.
HIGHWAY_ENV_KEYS = ("lanes_count", "vehicles_count", "vehicles_density", "simulation_frequency",
                    "policy_frequency", "initial_lane_id")


class HighwaySection(_Section):
    """highway-env: the environment (``postcrash run``/``video``) and the wrapper's options.

    ``env`` and the keys of HIGHWAY_ENV_KEYS and ``config`` make the environment; None is the
    environment's own value (for the default ``highway-fast-v0``, postcrash's highway: see
    ``postcrash.highway.env``). The rest are ``CollisionInjection``'s options."""

    env: str = "highway-fast-v0"  # a highway-env environment id
    seed: Annotated[int, Field(ge=0)] = 0  # reset(seed=...): the traffic
    lanes_count: Annotated[int, Field(ge=1)] | None = None
    vehicles_count: Annotated[int, Field(ge=0)] | None = None
    vehicles_density: Positive | None = None
    simulation_frequency: Annotated[int, Field(ge=1)] | None = None  # Hz, a frame a video frame
    policy_frequency: Annotated[int, Field(ge=1)] | None = None  # Hz
    initial_lane_id: Annotated[int, Field(ge=0)] | None = None
    config: dict[str, Any] = {}  # any other highway-env config key, passed on as it is
    # The wrapper's options: the scene at reset (None: as the environment makes it) ...
    ego_speed: Positive | None = None  # m/s, the ego's speed and target speed up to the impact
    ego_clearance_m: Positive | None = None  # m of free lane ahead of the ego at reset
    # ... and the recovery.
    action_mode: Literal["heuristic", "agent"] = "heuristic"
    steer_limit_deg: Positive = 2.0  # deg, agent mode: steering at action +-1
    force_limit_n: Positive = 2000.0  # N, agent mode: force on top of F_i at action +-1
    neighbour_radius: Positive = 100.0  # m, vehicles this close to the ego are watched

    @model_validator(mode="before")
    @classmethod
    def _the_envs_frequencies(cls, data: Any, info: ValidationInfo) -> Any:
        """A running environment's frequencies (the validation context's
        ``simulation_frequency``, ``policy_frequency``) are the section's."""
        context = info.context or {}
        if not isinstance(data, dict) or "simulation_frequency" not in context:
            return data
        data = dict(data)
        for key in ("simulation_frequency", "policy_frequency"):
            given = data.setdefault(key, context[key])
            if given != context[key]:
                raise ValueError(f"{key}|{given}|the environment's own, {context[key]} Hz "
                                 "(set it in the environment's config)")
        return data


class Scenario(_Section):
    name: str = "scenario"
    backend: Literal["model", "sumo", "highway"] = "model"
    duration: Positive = 20.0  # s of recovery after the collision
    substep: Positive = 0.001  # s, RK4 step
    log_interval: Positive = 0.01  # s between trajectory rows
    vehicle: VehicleSection = VehicleSection()
    model: ModelSection = ModelSection()
    # One impact, or a list of them ([[collision]]), one vehicle each.
    collision: CollisionSection | list[CollisionSection] = CollisionSection()
    control: ControlSection = ControlSection(preset="paper-case1-generalized")
    metrics: MetricsSection = MetricsSection()
    sumo: SumoSection | None = None
    highway: HighwaySection | None = None

    def collisions(self) -> list[CollisionSection]:
        """The enabled impacts."""
        events = self.collision if isinstance(self.collision, list) else [self.collision]
        return [c for c in events if c.enabled]

    @model_validator(mode="after")
    def _steps_fit(self) -> Scenario:
        if self.substep > self.log_interval:
            raise ValueError(f"substep|{self.substep}|at most log_interval ({self.log_interval})")
        if not _whole(self.log_interval, self.substep):
            raise ValueError(f"log_interval|{self.log_interval}|a whole number of substeps "
                             f"({self.substep} s)")
        if not _whole(self.duration, self.log_interval):
            raise ValueError(f"duration|{self.duration}|a whole number of log intervals "
                             f"({self.log_interval} s)")
        log_bytes = (self.duration / self.log_interval + 1.0) * _LOG_BYTES_A_ROW
        if log_bytes > _MEMORY_SHARE * _physical_memory():
            raise ValueError(f"duration|{self.duration}|a run whose log fits in memory: "
                             f"{self.duration / self.log_interval:.3g} rows of "
                             f"{self.log_interval} s take {log_bytes / 2**30:.3g} GiB, this "
                             f"machine has {_physical_memory() / 2**30:.3g} GiB (a shorter "
                             "duration or a longer log_interval)")
        if not _whole(1.0 / self.control.rate_hz, self.substep):
            raise ValueError(f"control.rate_hz|{self.control.rate_hz}|an update period "
                             f"(1 / rate_hz) of a whole number of substeps ({self.substep} s)")
        if self.control.kind == "tuned" and not _whole(self.duration,
                                                       self.control.tune_substep):
            raise ValueError(f"control.tune_substep|{self.control.tune_substep}|a step that "
                             f"divides duration ({self.duration} s)")
        if self.backend == "sumo":
            self._check_sumo()
        if self.backend == "highway":
            self._check_highway()
        return self

    def _check_highway(self) -> None:
        hw = self.highway or HighwaySection()
        if isinstance(self.collision, list):
            raise ValueError("collision|a list|one impact: highway-env has one ego")
        if hw.simulation_frequency is None:
            return  # the environment's own: checked when it is made
        frame = 1.0 / hw.simulation_frequency
        if not _whole(frame, self.substep):
            raise ValueError(
                f"highway.simulation_frequency|{hw.simulation_frequency}|a frame (1 / frequency) "
                f"of a whole number of substeps ({self.substep} s; at {hw.simulation_frequency} "
                f"Hz {self._fitting_substep(frame)} would do)")
        if not _whole_or_zero(self.collision.time, frame):
            raise ValueError(f"collision.time|{self.collision.time}|a whole number of frames "
                             f"({frame:g} s)")
        policy = hw.policy_frequency
        if policy is None:
            return
        if hw.simulation_frequency % policy:
            raise ValueError(f"highway.policy_frequency|{policy}|a divisor of "
                             f"simulation_frequency ({hw.simulation_frequency})")
        # The episode ends with the recovery, at the end of a policy step.
        if not _whole(self.collision.time + self.duration, 1.0 / policy):
            raise ValueError(f"duration|{self.duration}|a recovery that ends on a policy step: "
                             f"collision.time + duration ({self.collision.time} + "
                             f"{self.duration} s) a whole number of 1 / policy_frequency "
                             f"({1.0 / policy:g} s)")

    def _fitting_substep(self, frame: float) -> str:
        """A substep of at most 1 ms that divides the frame and the log interval."""
        for n in range(1, 100_000):
            if frame / n <= 0.001 and _whole(self.log_interval, frame / n):
                return f"substep = {frame / n!r} (1/{round(n / frame)} s)"
        return "a substep that divides it"

    def _check_sumo(self) -> None:
        if self.sumo is None:
            raise ValueError("sumo|missing|a [sumo] section with network and routes")
        step = self.sumo.step_length
        if not _whole(step, self.substep):
            raise ValueError(f"sumo.step_length|{step}|a whole number of substeps "
                             f"({self.substep} s)")
        events = self.collision if isinstance(self.collision, list) else [self.collision]
        seen = set()
        for i, event in enumerate(events):
            key = "collision" if not isinstance(self.collision, list) else f"collision[{i}]"
            if event.time >= self.sumo.end:
                raise ValueError(f"{key}.time|{event.time}|a time before sumo.end "
                                 f"({self.sumo.end} s)")
            if not _whole_or_zero(event.time, step):
                raise ValueError(f"{key}.time|{event.time}|a whole number of SUMO steps "
                                 f"({step} s)")
            if event.enabled and event.vehicle in seen:
                raise ValueError(f"{key}.vehicle|{event.vehicle!r}|one impact per vehicle")
            seen.add(event.vehicle)


# A run's log and the trajectory and metrics made from it: about 30 float64 columns a row.
_LOG_BYTES_A_ROW = 30 * 8
_MEMORY_SHARE = 0.5


def _physical_memory() -> float:
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def _whole_or_zero(interval: float, step: float) -> bool:
    return interval == 0.0 or _whole(interval, step)


def _whole(interval: float, step: float) -> bool:
    n = round(interval / step)
    return n >= 1 and math.isclose(n * step, interval, rel_tol=1e-9, abs_tol=1e-12)


def _names(presets: dict) -> str:
    return ", ".join(repr(k) for k in presets)


def parse_set(assignment: str) -> tuple[list[str], Any]:
    """``section.key=value`` → (["section", "key"], value); the value is read as TOML, and a
    bare word that is not TOML is taken as a string."""
    key, sep, raw = assignment.partition("=")
    path = key.strip().split(".")
    if not sep or not all(re.fullmatch(r"[A-Za-z0-9_\-]+", p) for p in path):
        raise InputError(f"--set {assignment!r}: expected section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_sets(data: dict, assignments: list[str], source: str) -> dict:
    for assignment in assignments:
        path, value = parse_set(assignment)
        table = data
        for i, part in enumerate(path[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise InputError(f"{source}: --set {assignment}: {'.'.join(path[: i + 1])} "
                                 "is a value, not a section")
        table[path[-1]] = value
    return data


def read_toml(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file; expected a scenario TOML file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot be read ({e}); expected a scenario TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None


def load_scenario(path: str | Path, sets: list[str] = ()) -> Scenario:
    path = Path(path)
    data = read_toml(path)
    data.setdefault("name", path.stem)
    apply_sets(data, list(sets), str(path))
    return validate(data, str(path), bool(sets), base=path.parent)


def from_keywords(keywords: dict[str, Any], source: str, base: Path = Path("."),
                  **context: Any) -> Scenario:
    """A scenario from a plugin call's keyword arguments (``attach``, ``CollisionInjection``):
    the same names, defaults and validation as a scenario file, top-level keys as they are and
    sections as dicts. ``context`` carries what the running host fixes (its step length, say)
    to the checks."""
    return validate(dict(keywords), source, base=base, context=context)


def validate(data: dict, source: str, with_sets: bool = False,
             base: Path = Path("."), context: dict[str, Any] | None = None) -> Scenario:
    """Validate a scenario's data; relative file paths in it are relative to ``base``."""
    try:
        return Scenario.model_validate(data, context={"base": str(base), **(context or {})})
    except ValidationError as e:
        where = f"{source} (with --set)" if with_sets else source
        raise InputError(_describe(e.errors()[0], where)) from None


def _describe(err: dict, source: str) -> str:
    # A union's branch names itself in the location ("CollisionSection", "list[...]"): drop it.
    loc: list[str] = []
    for part in err["loc"]:
        if isinstance(part, int):
            loc[-1] += f"[{part}]"
        elif not (part.endswith("Section") or part.startswith("list[")):
            loc.append(part)
    if err["type"] == "value_error":
        # Our own checks: "key|value|expected", the key relative to the section that raised.
        key, value, expected = err["msg"].removeprefix("Value error, ").split("|", 2)
        return f"{source}: {'.'.join([*loc, key] if key else loc)} = {value}: expected {expected}"
    key = ".".join(loc)
    if err["type"] == "extra_forbidden":
        section = _section_model(loc[:-1])
        allowed = ", ".join(section.model_fields)
        return f"{source}: {key}: unknown key; expected one of: {allowed}"
    if err["type"] == "missing":
        return f"{source}: {key}: missing; expected a value"
    return f"{source}: {key} = {_show(err.get('input'))}: expected {_expected(err)}"


def _section_model(loc: list[str]) -> type[BaseModel]:
    model: type[BaseModel] = Scenario
    for part in loc:
        annotation = model.model_fields[part.split("[")[0]].annotation
        # A section may be optional or a list of sections: take the section class.
        candidates = [annotation, *typing.get_args(annotation)]
        candidates += [a for c in list(candidates) for a in typing.get_args(c)]
        model = next(c for c in candidates
                     if isinstance(c, type) and issubclass(c, BaseModel))
    return model


def _expected(err: dict) -> str:
    ctx = err.get("ctx", {})
    kind = err["type"]
    if kind == "greater_than":
        return f"a number > {ctx['gt']}"
    if kind == "greater_than_equal":
        return f"a number >= {ctx['ge']}"
    if kind == "finite_number":
        return "a finite number"
    if kind in ("float_type", "float_parsing"):
        return "a number"
    if kind in ("string_type",):
        return "a string"
    if kind == "literal_error":
        return f"one of {ctx['expected']}"
    if kind == "model_type":
        return "a section (a TOML table)"
    return err["msg"]


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)
