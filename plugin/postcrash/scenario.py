"""Scenario files (DESIGN §5): TOML, strict, every key overridable with ``--set``.

Validation happens here, once, at the edge; everything past ``load_scenario`` trusts its input.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
import typing
import xml.etree.ElementTree as ET
from fractions import Fraction
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from postcrash import control, impact, vehicle
from postcrash.control import ControlSpec, RecoveryLaw
from postcrash.errors import InputError
from postcrash.metrics import Thresholds
from postcrash.vehicle import VehicleParams

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
# Beyond these no road vehicle moves (540 km/h; 8 turns a second): a typo, not an impact.
SPEED_LIMIT_MPS = 150.0
YAW_RATE_LIMIT_RAD_S = 50.0

DEFAULT_SUBSTEP_S = 0.001  # s: the model backend's RK4 step, the longest a host's default takes
# A host's default sub-step is no shorter than this (ten times the RK4 work of 1 ms); where
# none fits, the error names what to change.
MIN_DEFAULT_SUBSTEP_S = 1e-4
_STEP_DENOMINATOR = 10**6  # steps and intervals are read as fractions of at most 1/10**6 s


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class VehicleSection(_Section):
    """`[vehicle]`: the vehicle's parameters (a preset and overrides), its body and its
    actuator limits (DESIGN §3.6)."""

    preset: str = Field(
        "paper", description=(
            "The vehicle's parameters: `paper` (the paper's Table 1), "
            '`commonroad_ford_escort`, `commonroad_bmw_320i` or `commonroad_vw_vanagon`; the '
            'keys below override it.'))
    m: Positive | None = Field(None, description="[kg] Mass (default: the preset's).")
    iz: Positive | None = Field(
        None, description="[kg·m²] Yaw moment of inertia (default: the preset's).")
    lf: Positive | None = Field(
        None, description="[m] CG to front axle (default: the preset's; the paper's 1.34).")
    lr: Positive | None = Field(
        None, description="[m] CG to rear axle (default: the preset's; the paper's 1.34).")
    c_af: Positive | None = Field(
        None, description="[N/rad] Front cornering stiffness, per tyre (default: the preset's).")
    c_ar: Positive | None = Field(
        None, description="[N/rad] Rear cornering stiffness, per tyre (default: the preset's).")
    mu0: NonNegative | None = Field(
        None, description=(
            '[-] Rolling-friction constant μ0 of fr = (μ0 + μ1·vx²)·g (default: the '
            "preset's)."))
    mu1: NonNegative | None = Field(
        None, description=(
            "[s²/m²] Speed-dependent rolling-friction coefficient μ1 (default: the preset's)."))
    g: Positive | None = Field(
        None, description="[m/s²] Gravitational acceleration (default: the preset's).")
    k_d: NonNegative | None = Field(
        None, description=(
            "[N·s²/m²] Lumped aerodynamic drag, F_air = K_d·vx² (default: the preset's)."))
    mass_scale: Positive = Field(
        1.0, description="[-] The mass (preset's or `m`) times this: load variations in a batch.")
    friction: Positive | None = Field(
        None, description=(
            '[-] Tyre-road friction coefficient μ (dry 1.0, wet 0.5-0.7, snow 0.3, ice 0.1); '
            "default the preset's, 1.0."))
    max_steer_rad: Positive | None = Field(
        None, description=(
            "[rad] Actuator limit on |steering angle| (none: no limit, as the paper's "
            'vehicle).'))
    max_steer_rate_rad_s: Positive | None = Field(
        None, description=(
            '[rad/s] Actuator limit on |steering rate|; with it the steering angle is a '
            'state, ramped each sub-step.'))
    max_force_n: Positive | None = Field(
        None, description='[N] Actuator limit on the tractive force F_xt.')
    max_brake_n: Positive | None = Field(
        None, description='[N] Actuator limit on the braking force −F_xt.')
    track_m: Positive | None = Field(
        None, description=(
            "[m] Track width, between an axle's left and right wheels: the lever of a wheel "
            "brake's yaw moment (DESIGN §3.10); default the preset's (the paper's vehicle "
            "1.5, CommonRoad's their own)."))
    length: Positive | None = Field(
        None, description="[m] The body's length (impacts, contacts); default the preset's.")
    width: Positive | None = Field(
        None, description="[m] The body's width (impacts, contacts); default the preset's.")

    @model_validator(mode="after")
    def _known_preset(self) -> VehicleSection:
        if self.preset not in vehicle.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(vehicle.PRESETS)}")
        return self

    def params(self) -> VehicleParams:
        overrides = {k: v for k, v in self
                     if k not in ("preset", "mass_scale", "length", "width", "track_m")
                     and v is not None}
        preset = vehicle.PRESETS[self.preset]
        if self.mass_scale != 1.0:
            overrides["m"] = overrides.get("m", preset.m) * self.mass_scale
        return preset.with_overrides(**overrides) if overrides else preset


    def dimensions(self) -> tuple[float, float]:
        """(length, width) of the body, m."""
        length, width = vehicle.DIMENSIONS.get(self.preset, vehicle.DEFAULT_DIMENSIONS)
        return self.length or length, self.width or width


class ModelSection(_Section):
    """`[model]`: the body model (DESIGN §3.1, §3.3) and its tyres (§3.6)."""

    name: Literal["generalized", "reference_3dof"] = Field(
        "generalized", description=(
            "The body model: `generalized` (the paper's eqs. 7-9) or `reference_3dof` "
            "(MATLAB's Vehicle Body 3DOF single track)."))
    tyres: Literal["linear", "fiala", "pacejka"] = Field(
        "linear", description=(
            "The tyres: `linear` (the paper's, bit for bit), `fiala` (brush tyre with a "
            "friction circle) or `pacejka` (CommonRoad's lateral Magic Formula)."))
    min_speed: Positive = Field(
        1.0, description=(
            "[m/s] Below this speed (the CG's on saturating tyres, vx on linear) the "
            'kinematic model takes over.'))


class SumoSection(_Section):
    """The SUMO simulation: a ``.sumocfg`` of the user's (its network, routes, additional files
    and options; the keys given here override it), or a network and routes of postcrash's
    (DESIGN §7). ``step``, ``begin``, ``end``, ``net_file`` and ``route_files`` are the
    values in effect."""

    config: str | None = Field(
        None, description=(
            'A `.sumocfg` of yours, relative to the scenario file: its network, routes, '
            'additional files and options; the keys given here override it.'))
    network: str | None = Field(
        None, description=(
            "A `.net.xml`, relative to the scenario file (or the config's `net-file`)."))
    routes: str | list[str] | None = Field(
        None, description=(
            "A `.rou.xml`, or a list of them, relative to the scenario file (or the config's "
            '`route-files`).'))
    step_length: Positive | None = Field(
        None, description="[s] SUMO's step; default the config's, or 0.1 without one.")
    lateral_resolution: Positive | None = Field(
        None, description=(
            "[m] The sublane model's resolution, so neighbours see the ego's lateral offset; "
            'default 0.8 without a config.'))
    seed: Annotated[int, Field(ge=0)] | None = Field(
        None, description="[-] SUMO's random seed; default the config's, or 42.")
    scale: Positive | None = Field(
        None, description="[-] SUMO's `--scale`: the routes' traffic times this.")
    end: Positive | None = Field(
        None, description="[s] Simulation end; default the config's, or 3600.")
    args: list[str] = Field(
        [], description=(
            'Further SUMO options, as on its command line (`["--time-to-teleport", "-1"]`).'))
    gui: bool = Field(False, description='Run sumo-gui through TraCI (needs a display).')
    interface: Literal["libsumo", "traci"] = Field(
        "libsumo", description=(
            '`libsumo` (in-process, fast) or `traci` (a socket; what sumo-gui needs).'))
    cg_to_front: Positive | None = Field(
        None, description='[m] CG to front bumper of the struck vehicle; default half its length.')
    neighbour_radius: Positive = Field(
        100.0, description=(
            '[m] Vehicles this close to the ego are watched (gaps, decelerations, contacts).'))
    ssm_range: Positive = Field(
        50.0, description="[m] Range of the struck vehicle's SSM device (TTC).")
    _effective: dict[str, Any] = PrivateAttr(default_factory=dict)

    @field_validator("network", "routes", "config")
    @classmethod
    def _existing(cls, value: str | list[str] | None,
                  info: ValidationInfo) -> str | list[str] | None:
        if value is None:
            return None
        if (info.context or {}).get("attached"):
            raise ValueError(f"|{value!r}|no {info.field_name} here: the simulation "
                             f"postcrash attaches to is running already")
        base = Path((info.context or {}).get("base", "."))
        resolved = [_existing_file(base, p) for p in ([value] if isinstance(value, str)
                                                      else value)]
        return resolved[0] if isinstance(value, str) else resolved

    @model_validator(mode="after")
    def _in_effect(self, info: ValidationInfo) -> SumoSection:
        context = info.context or {}
        if context.get("attached"):
            given = [k for k in ("step_length", "lateral_resolution", "seed", "scale", "end",
                                 "args", "gui", "interface", "ssm_range")
                     if k in self.model_fields_set]
            if given:
                raise ValueError(f"{given[0]}|{getattr(self, given[0])!r}|no {given[0]} "
                                 "here: the simulation postcrash attaches to is running "
                                 "already (attach takes cg_to_front and neighbour_radius)")
            self._effective.update(step=context["step_length"], begin=None, end=None,
                                   net_file=None, route_files=[])
            return self
        options = read_sumocfg(Path(self.config)) if self.config else {}
        here = Path(self.config).parent if self.config else Path(".")

        def option(name: str, cast, default):
            if name not in options:
                return default
            try:
                return cast(options[name])
            except ValueError:
                raise ValueError(f"config|{self.config!r}|a {name} that is a number, not "
                                 f"{options[name]!r}") from None

        net_file = self.network or (str((here / options["net-file"]).resolve())
                                    if "net-file" in options else None)
        if net_file is None:
            raise ValueError("network|missing|a network (or a config with a net-file)")
        if self.routes is not None:
            route_files = [self.routes] if isinstance(self.routes, str) else list(self.routes)
        elif self.config is None:
            raise ValueError("routes|missing|route files (or a config with them)")
        else:
            route_files = [str((here / f.strip()).resolve())
                           for f in options.get("route-files", "").split(",") if f.strip()]
        for f in [net_file, *route_files]:
            if not Path(f).is_file():
                raise ValueError(f"config|{self.config!r}|a config whose files exist "
                                 f"({f} does not)")
        _check_root(net_file, "network" if self.network else "config", "net",
                    "a SUMO network (<net>, as netconvert writes)")
        for f in route_files:
            _check_root(f, "routes" if self.routes is not None else "config", "routes",
                        "a SUMO route file (<routes>)")
        self._effective.update(
            step=self.step_length or option("step-length", float,
                                            1.0 if self.config else DEFAULT_STEP_S),
            begin=option("begin", float, 0.0),
            end=self.end or option("end", float, None if self.config else DEFAULT_END_S),
            net_file=net_file, route_files=route_files)
        return self

    @property
    def step(self) -> float:
        """s, SUMO's step in effect."""
        return self._effective["step"]

    @property
    def begin(self) -> float | None:
        """s, when the simulation starts (None: attached, already running)."""
        return self._effective["begin"]

    @property
    def end_s(self) -> float | None:
        """s, when the simulation ends (None: when its routes are done)."""
        return self._effective["end"]

    @property
    def net_file(self) -> str | None:
        return self._effective["net_file"]

    @property
    def route_files(self) -> list[str]:
        return self._effective["route_files"]


def _check_root(path: str, key: str, tag: str, expected: str) -> None:
    """That a SUMO input file is XML with the root SUMO expects: its first element only (a
    network is megabytes), so a file that is not one is an error here, not SUMO's later."""
    try:
        _, root = next(ET.iterparse(path, events=("start",)))
    except (ET.ParseError, StopIteration) as e:
        raise ValueError(f"{key}|{path!r}|{expected}; the file is not XML ({e})") from None
    if root.tag != tag:
        raise ValueError(f"{key}|{path!r}|{expected}; its root element is <{root.tag}>")


DEFAULT_STEP_S = 0.1  # s, SUMO's step for a network and routes of postcrash's
DEFAULT_END_S = 3600.0  # s
DEFAULT_LATERAL_RESOLUTION_M = 0.8  # m
DEFAULT_SEED = 42


def _existing_file(base: Path, name: str) -> str:
    full = (base / name).resolve()
    if not full.is_file():
        raise ValueError(f"|{name!r}|an existing file (looked for {full})")
    return str(full)


def read_sumocfg(path: Path) -> dict[str, str]:
    """A SUMO configuration's options, as SUMO reads them: each element's tag is an option,
    its ``value`` attribute the value (files relative to the configuration)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"config|{str(path)!r}|a SUMO configuration (XML): {e}") from None
    if root.tag not in ("configuration", "sumoConfiguration"):
        raise ValueError(f"config|{str(path)!r}|a SUMO configuration (<configuration>), not "
                         f"<{root.tag}>")
    return {e.tag: e.attrib["value"] for e in root.iter() if e is not root and "value" in e.attrib}


TUNE_START = "paper-case2-generalized"  # tuned's starting point without a preset
_LAW_FIELDS = ("k_dir", "a1_deg", "k1", "tau0", "tau1", "tau2", "tau3", "a_c", "tau_c1", "tau_c2")


class ControlSection(_Section):
    """The recovery controller (DESIGN §3.8); the law's fields are the paper's (heuristic, and
    tuned's starting point)."""

    kind: Literal["heuristic", "none", "brake", "feedback", "tuned"] = Field(
        "heuristic", description=(
            "The controller: `heuristic` (the paper's law), `none`, `brake`, `feedback` (LQR)"
            " or `tuned` (the paper's law tuned at the impact)."))
    preset: str | None = Field(
        None, description=(
            "A Table 2 preset of the paper's law (`paper-case1-generalized`, `paper-"
            'case1-reference`, `paper-case2-generalized`, `paper-case2-reference`); the '
            'fields below override it.'))
    k_dir: float | None = Field(
        None, description="[-] K_dir, the steering direction (+1 or −1) of the paper's law.")
    a1_deg: float | None = Field(
        None, description="[deg] A1, the first steering pulse's amplitude.")
    k1: float | None = Field(
        None, description="[-] K1: the second pulse's amplitude is A2 = K1·A1.")
    tau0: NonNegative | None = Field(
        None, description='[s] τ0, start of the first steering pulse (τ0 < τ1 ≤ τ2 < τ3).')
    tau1: NonNegative | None = Field(None, description='[s] τ1, end of the first steering pulse.')
    tau2: NonNegative | None = Field(
        None, description='[s] τ2, start of the second steering pulse.')
    tau3: NonNegative | None = Field(None, description='[s] τ3, end of the second steering pulse.')
    a_c: float | None = Field(None, description="[N] A_c, the tractive-force pulse's amplitude.")
    tau_c1: NonNegative | None = Field(
        None, description='[s] τc1, start of the force pulse (τc1 < τc2).')
    tau_c2: NonNegative | None = Field(None, description='[s] τc2, end of the force pulse.')
    f_i: float | None = Field(
        None, description=(
            '[N] F_i, the holding force; default K_d·vx0²/2, which holds vx0 at zero '
            'steering.'))
    feedforward: bool = Field(
        True, description=(
            "Heuristic: add the steady-state steering δ = κ·(L + K_us·vx²) for the path's "
            'curvature (zero on a straight path).'))
    rate_hz: Positive = Field(
        100.0, description='[Hz] Closed-loop update rate (a whole number of sub-steps).')
    max_steer_rad: Positive = Field(
        0.5, description='[rad] Feedback: the steering angle it commands at most.')
    max_steer_rate_rad_s: Positive = Field(
        0.6, description=(
            "[rad/s] Feedback: the steering rate it commands at most (0.6, a driver's "
            'fastest).'))
    brake_decel_mps2: Positive = Field(
        6.0, description='[m/s²] Brake: the deceleration of the multi-collision brake.')
    brake_until_mps: NonNegative = Field(
        10.0 / 3.6, description='[m/s] Brake: released at this speed (10 km/h).')
    design_model: Literal["generalized", "reference_3dof"] | None = Field(
        None, description=(
            "The model the feedback's gains and tuned's law are designed on (`generalized` or"
            " `reference_3dof`); default the run's own."))
    tune_budget: Annotated[int, Field(gt=0)] = Field(
        1600, description='[runs] Tuned: model runs the differential-evolution search may take.')
    tune_seed: Annotated[int, Field(ge=0)] = Field(
        0, description="[-] Tuned: the search's random seed.")
    tune_substep: Positive = Field(
        0.01, description="[s] Tuned: the search's RK4 step (must divide `duration`).")

    wheel_brakes: bool | None = Field(
        None, description=(
            "Each wheel braked on its own, as ESC does (DESIGN §3.10): the yaw rate and the "
            "sideslip stabilised by braking one side harder. Default: on for `feedback` and "
            "`brake`, off for the others (which cannot take it); `false` gives the runs "
            "without it, bit for bit."))

    @model_validator(mode="after")
    def _complete_and_ordered(self) -> ControlSection:
        if self.preset is not None and self.preset not in control.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(control.PRESETS)}")
        if self.wheel_brakes and self.kind not in control.WHEEL_BRAKING_KINDS:
            raise ValueError(f"wheel_brakes|true|false for kind {self.kind!r} (the kinds that "
                             f"brake single wheels: {', '.join(control.WHEEL_BRAKING_KINDS)})")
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
            tune_seed=self.tune_seed, tune_substep=self.tune_substep,
            wheel_brakes=self.wheel_brakes)


class StrikerSection(_Section):
    """A striking vehicle (DESIGN §3.7), in the ego's body frame at the impact: the impact
    then follows from the two vehicles' motion by impulse and momentum."""

    mass: Positive | None = Field(
        None, description=(
            "[kg] The striker's mass; default 1500, a host's striker its own (SUMO's vType "
            '`mass`).'))
    iz: Positive | None = Field(
        None, description="[kg·m²] The striker's yaw inertia; default mass·(length² + width²)/12.")
    length: Positive | None = Field(
        None, description="[m] The striker's length; default 4.5, a host's striker its own.")
    width: Positive | None = Field(
        None, description="[m] The striker's width; default 1.8, a host's striker its own.")
    speed: NonNegative | None = Field(
        None, le=SPEED_LIMIT_MPS, description=(
            "[m/s] The striker's CG speed; needed for a virtual striker, a host's striker its"
            ' own by default.'))
    heading_deg: float = Field(
        -90.0, description=(
            "[deg] The striker's direction of travel, counter-clockwise from the ego's "
            "forward axis: −90 comes from the ego's left."))
    wz: float = Field(0.0, description="[rad/s] The striker's yaw rate.")
    face: Literal["left", "right", "front", "rear"] = Field(
        "left", description="The ego's face it hits: `left`, `right`, `front` or `rear`.")
    offset_m: float = Field(
        0.0, description=(
            '[m] Where along that face, from its centre: + forward on a side, + left on the '
            'front or rear.'))
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(
        0.1, description='[-] Coefficient of restitution e along the contact normal, in [0, 1].')
    contact_friction: NonNegative = Field(
        0.5, description='[-] Coulomb friction μc between the two bodies.')
    vehicle: str | None = Field(
        None, description=(
            'A vehicle of the host as the striker (SUMO: its id; highway-env: `left`, `right`'
            ' or `behind`, the nearest one there), driven by postcrash after the impact; '
            'none: a virtual striker, only the ego moves.'))
    control: ControlSection = Field(
        ControlSection(kind="brake"), description=(
            "What drives a host's striker vehicle after the impact (a `[control]` section; "
            'default `brake`).'))

    DEFAULT_MASS: typing.ClassVar[float] = 1500.0
    DEFAULT_LENGTH: typing.ClassVar[float] = 4.5
    DEFAULT_WIDTH: typing.ClassVar[float] = 1.8

    @model_validator(mode="after")
    def _speed_known(self) -> StrikerSection:
        if self.speed is None and self.vehicle is None:
            raise ValueError("speed|missing|the striker's speed (only a host's striker "
                             "vehicle brings its own)")
        return self

    def body(self, where: impact.Contact, *, mass: float | None = None,
             length: float | None = None, width: float | None = None,
             speed: float | None = None) -> impact.Body:
        """The striker before the impact, its front bumper at the contact point; a host's
        striker vehicle gives what the section leaves open."""
        mass = self.mass or mass or self.DEFAULT_MASS
        length = self.length or length or self.DEFAULT_LENGTH
        width = self.width or width or self.DEFAULT_WIDTH
        iz = self.iz or mass * (length**2 + width**2) / 12.0
        speed = self.speed if self.speed is not None else speed
        return impact.striker_body(where, mass, iz, length, speed, self.heading_deg, self.wz,
                                   width)

    def strike(self, ego: impact.Body, ego_length: float, ego_width: float,
               **host: float | None) -> impact.Impact:
        """The impact on the ego (its motion before, in its own frame) from this striker."""
        where = impact.contact(self.face, self.offset_m, ego_length, ego_width)
        return impact.solve(ego, self.body(where, **host), where, self.restitution,
                            self.contact_friction)


class ContactsSection(_Section):
    """Every contact after the first impact (DESIGN §3.9): found when it happens, resolved by
    impulse and momentum (§3.7's rules), a host's vehicle struck taken over and driven under
    ``control``."""

    enabled: bool = Field(
        True, description=(
            'Every contact after the first impact is an impact; false: later contacts are '
            'only counted (the vehicles pass through).'))
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(
        0.1, description="[-] Coefficient of restitution e along the contact's normal, in [0, 1].")
    friction: NonNegative = Field(0.5, description='[-] Coulomb friction μc between the bodies.')
    control: ControlSection = Field(
        ControlSection(kind="brake"), description=(
            'What drives a host vehicle struck (a `[control]` section): default the multi-'
            'collision `brake`; `none` for a disabled car rolling out.'))


class CollisionSection(_Section):
    """`[collision]` (or each `[[collision]]`): the impact, as the state right after it or
    from a striker (DESIGN §3.7), and in a host when and to which vehicle."""

    vx0: Positive = Field(
        30.0, le=SPEED_LIMIT_MPS, description=(
            "[m/s] Model backend: the ego's speed at the impact (a host's ego brings its "
            'own).'))
    vy0: float = Field(
        0.0, ge=-SPEED_LIMIT_MPS, le=SPEED_LIMIT_MPS, description=(
            '[m/s] Lateral speed after the impact, left positive (or a striker makes the '
            'impact).'))
    wz0: float = Field(
        0.0, ge=-YAW_RATE_LIMIT_RAD_S, le=YAW_RATE_LIMIT_RAD_S,
        description='[rad/s] Yaw rate after the impact, counter-clockwise positive.')
    time: NonNegative = Field(
        0.0, description=(
            "[s] Host backends: the simulation time of the impact (SUMO's clock; highway-env:"
            ' since reset).'))
    vehicle: str = Field("ego", description='Host backends: the id of the vehicle struck (SUMO).')
    enabled: bool = Field(
        True, description='False: the same scenario without the impact, as a baseline.')
    handback: bool = Field(
        True, description='Host backends: the host drives the vehicle again after `duration`.')
    striker: StrikerSection | None = Field(
        None, description=(
            'The impact from a striking vehicle (a `[collision.striker]` section) instead of '
            '`vy0`, `wz0`.'))

    @model_validator(mode="after")
    def _striker_or_state(self) -> CollisionSection:
        if self.striker is not None:
            given = [k for k in ("vy0", "wz0") if k in self.model_fields_set]
            if given:
                raise ValueError(f"{given[0]}|{getattr(self, given[0])} beside "
                                 "collision.striker|either vy0 and wz0 (the state after the "
                                 "impact) or a [collision.striker] (the impact), not both")
        return self


class MetricsSection(_Section):
    """`[metrics]`: when a run counts as recovered (DESIGN §4)."""

    lateral_error_m: Positive = Field(0.5, description='[m] Recovered: |e_y| at most this ...')
    heading_error_deg: Positive = Field(2.0, description='[deg] ... |e_ψ| at most this ...')
    yaw_rate_rad_s: Positive = Field(
        0.05, description="[rad/s] ... and the yaw rate relative to the path's at most this ...")
    hold_s: NonNegative = Field(
        2.0, description='[s] ... from some time to the end of the run, held at least this long.')
    allow_truncated: bool = Field(
        False, description=(
            "Run a recovery window the host's end cuts short (SUMO's end, a highway-env "
            "episode's length), marked: `window_s` what ran, status `truncated`, never "
            "recovered. False: such a window is an error before anything runs."))

    def thresholds(self) -> Thresholds:
        return Thresholds(**self.model_dump(exclude={"allow_truncated"}))


# [highway] keys that are highway-env config keys; an environment gets those its own config has.
HIGHWAY_ENV_KEYS = ("lanes_count", "vehicles_count", "vehicles_density", "simulation_frequency",
                    "policy_frequency", "initial_lane_id")


class HighwaySection(_Section):
    """highway-env: the environment (``postcrash run``/``video``) and the wrapper's options.

    ``env`` and the keys of HIGHWAY_ENV_KEYS and ``config`` make the environment; None is the
    environment's own value (for the default ``highway-fast-v0``, postcrash's highway: see
    ``postcrash.highway.env``). The rest are ``CollisionInjection``'s options."""

    env: str = Field(
        "highway-fast-v0", description=(
            "A registered highway-env environment id (default: postcrash's highway on "
            '`highway-fast-v0`).'))
    seed: Annotated[int, Field(ge=0)] = Field(0, description='[-] `reset(seed=...)`: the traffic.')
    lanes_count: Annotated[int, Field(ge=1)] | None = Field(
        None, description="[-] highway-env's `lanes_count` (unset: the environment's own).")
    vehicles_count: Annotated[int, Field(ge=0)] | None = Field(
        None, description="[-] highway-env's `vehicles_count` (unset: the environment's own).")
    vehicles_density: Positive | None = Field(
        None, description="[-] highway-env's `vehicles_density` (unset: the environment's own).")
    simulation_frequency: Annotated[int, Field(ge=1)] | None = Field(
        None, description=(
            "[Hz] highway-env's frame rate; a frame is a video frame (unset: the "
            "environment's own)."))
    policy_frequency: Annotated[int, Field(ge=1)] | None = Field(
        None, description=(
            "[Hz] highway-env's policy rate, a divisor of the frame rate (unset: the "
            "environment's own)."))
    initial_lane_id: Annotated[int, Field(ge=0)] | None = Field(
        None, description=(
            "[-] highway-env's `initial_lane_id`, the ego's lane at reset (unset: the "
            "environment's own)."))
    config: dict[str, Any] = Field(
        {}, description='Any other highway-env config key, passed on as it is.')
    # The wrapper's options: the scene at reset (None: as the environment makes it) ...
    ego_speed: Positive | None = Field(
        None, description=(
            "[m/s] The ego's speed and target speed up to the impact (unset: as the "
            'environment makes it).'))
    ego_clearance_m: Positive | None = Field(
        None, description=(
            '[m] Free lane ahead of the ego at reset (unset: as the environment makes it).'))
    # ... and the recovery.
    action_mode: Literal["heuristic", "agent"] = Field(
        "heuristic", description=(
            "`heuristic`: the environment's own actions, ignored after the impact; `agent`: a"
            ' Box [-1, 1]² of (steering, force) after it.'))
    steer_limit_deg: Positive = Field(
        2.0, description='[deg] Agent mode: the steering at action ±1.')
    force_limit_n: Positive = Field(
        2000.0, description='[N] Agent mode: the force on top of F_i at action ±1.')
    neighbour_radius: Positive = Field(
        100.0, description='[m] Vehicles this close to the ego are watched.')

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
    """A scenario file: its top-level keys and its sections (DESIGN §5). ``load_scenario``
    reads one from TOML; ``attach`` and ``CollisionInjection`` take the same keys as
    keywords."""

    name: str = Field("scenario", description="The run's name (default: the file's stem).")
    backend: Literal["model", "sumo", "highway"] = Field(
        "model", description=(
            "`model` (the paper's set-up: no traffic, path Y = 0), `sumo` or `highway`."))
    duration: Positive = Field(20.0, description='[s] Recovery after the collision.')
    # Not given: a host's default is _default_substep's.
    substep: Positive = Field(
        DEFAULT_SUBSTEP_S, description=(
            '[s] The RK4 step. Not given: 1 ms in the model backend; in a host the longest of'
            ' at most 1 ms that divides its step, the log interval and the control period '
            '(1/1200 s at 15 Hz).'))
    log_interval: Positive = Field(
        0.01, description='[s] Between trajectory rows (a whole number of sub-steps).')
    vehicle: VehicleSection = Field(
        VehicleSection(), description="The vehicle's parameters and actuator limits (`[vehicle]`).")
    model: ModelSection = Field(ModelSection(), description='The body and tyre model (`[model]`).')
    collision: CollisionSection | list[CollisionSection] = Field(
        CollisionSection(), description=(
            'One impact (`[collision]`) or several (`[[collision]]`, one vehicle each).'))
    control: ControlSection = Field(
        ControlSection(preset="paper-case1-generalized"), description=(
            "The recovery controller (`[control]`); default the paper's Case 1 preset."))
    metrics: MetricsSection = Field(
        MetricsSection(), description='The recovery thresholds (`[metrics]`).')
    contacts: ContactsSection = Field(
        ContactsSection(), description='Every later contact (`[contacts]`).')
    sumo: SumoSection | None = Field(
        None, description='The SUMO simulation (`[sumo]`), for `backend = "sumo"`.')
    highway: HighwaySection | None = Field(
        None, description=(
            'The highway-env environment and wrapper options (`[highway]`), for `backend = '
            '"highway"`.'))

    def collisions(self) -> list[CollisionSection]:
        """The enabled impacts."""
        events = self.collision if isinstance(self.collision, list) else [self.collision]
        return [c for c in events if c.enabled]

    @model_validator(mode="after")
    def _steps_fit(self, info: ValidationInfo) -> Scenario:
        context = info.context or {}
        frequencies = self._highway_frequencies(context) if self.backend == "highway" else None
        if "substep" not in self.model_fields_set:
            self._default_substep(context, frequencies)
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
        steps = self.duration / self.substep
        if steps > MAX_SUBSTEPS:
            raise ValueError(f"substep|{self.substep}|a run of at most {MAX_SUBSTEPS:.0e} "
                             f"sub-steps: duration {self.duration} s at substep {self.substep} "
                             f"s is {steps:.3g}, about {steps / SUBSTEPS_A_SECOND / 60:.3g} min "
                             f"of RK4 at {SUBSTEPS_A_SECOND:.0e} sub-steps a second (a "
                             f"substep of at least {self.duration / MAX_SUBSTEPS:.2g} s)")
        if not _whole(1.0 / self.control.rate_hz, self.substep):
            raise ValueError(f"control.rate_hz|{self.control.rate_hz}|an update period "
                             f"(1 / rate_hz) of a whole number of substeps ({self.substep} s)")
        if self.control.kind == "tuned" and not _whole(self.duration,
                                                       self.control.tune_substep):
            raise ValueError(f"control.tune_substep|{self.control.tune_substep}|a step that "
                             f"divides duration ({self.duration} s)")
        for i, event in enumerate(self.collisions()):
            if event.striker is not None:
                key = "collision" if not isinstance(self.collision, list) else f"collision[{i}]"
                self._check_striker(event, f"{key}.striker")
        if self.backend == "sumo":
            self._check_sumo(context["step_length"] if context.get("attached") else None)
        if self.backend == "highway":
            self._check_highway(*frequencies)
        return self

    def _host_step(self, context: dict,
                   frequencies: tuple[int, int] | None) -> tuple[float, str] | None:
        """The host's step a sub-step must divide, in s, and what it is; None in the model
        backend, or before a SUMO section there is (refused after)."""
        if self.backend == "highway":
            frequency = frequencies[0]
            return 1.0 / frequency, f"a {frequency} Hz frame (1/{frequency} s)"
        if self.backend == "sumo":
            if context.get("attached"):
                step = context["step_length"]
                return step, f"the simulation's step ({step:g} s)"
            if self.sumo is not None:
                return self.sumo.step, f"SUMO's step ({self.sumo.step:g} s)"
        return None

    def _default_substep(self, context: dict, frequencies: tuple[int, int] | None) -> None:
        """Where ``substep`` is not given, a host's step decides it: the longest sub-step of at
        most 1 ms that divides the step and everything else that must be a whole number of
        sub-steps, the log interval and the control's update period. At 15 Hz that is 1/1200
        s, not 1/1005 s (the longest that divides the frame alone): 0.01 s of log interval
        would be 10.05 of those, and a 100 Hz update 10.05 too. Rounding the update period to
        10 sub-steps instead would run the controller at 100.5 Hz, not at the rate the
        scenario says, and its log off the 0.01 s grid; 1/1200 s keeps both exact for 19 %
        more RK4 steps. Wherever 1 ms fits (every SUMO step of whole milliseconds, 5 and 10
        Hz frames) it is the float 0.001 exactly, as before."""
        host = self._host_step(context, frequencies)
        if host is None:
            return
        step, what = host
        substep = fitting_substep(step, self.log_interval, 1.0 / self.control.rate_hz)
        if substep is None:
            if fitting_substep(step) is None:
                raise ValueError(f"substep|not given|a substep given: none from "
                                 f"{MIN_DEFAULT_SUBSTEP_S:g} to {DEFAULT_SUBSTEP_S:g} s "
                                 f"divides {what}")
            if fitting_substep(step, self.log_interval) is None:
                raise ValueError(f"log_interval|{self.log_interval}|an interval that a "
                                 f"sub-step of {MIN_DEFAULT_SUBSTEP_S:g} to "
                                 f"{DEFAULT_SUBSTEP_S:g} s divides with {what} (or a "
                                 "substep that divides both)")
            raise ValueError(f"control.rate_hz|{self.control.rate_hz}|an update period "
                             f"(1 / rate_hz) that a sub-step of {MIN_DEFAULT_SUBSTEP_S:g} to "
                             f"{DEFAULT_SUBSTEP_S:g} s divides with {what} and log_interval "
                             f"({self.log_interval} s) (or a substep that divides all three)")
        # The model is frozen: the default is its own, set once here; ``model_fields_set``
        # keeps substep out, so a check against a running host (CollisionInjection.for_scenario)
        # decides it afresh.
        self.__dict__["substep"] = substep

    def _highway_frequencies(self, context: dict) -> tuple[int, int]:
        """(simulation, policy) frequency in Hz of the environment: the running one's (the
        section has them from the validation's context), else that of the environment the
        section makes (``highway.env`` checked first)."""
        hw = self.highway or HighwaySection()
        if "simulation_frequency" in context:
            return hw.simulation_frequency, hw.policy_frequency
        from postcrash.highway import making

        problem = making.env_problem(hw.env)
        if problem is not None:
            raise ValueError(f"highway.env|{hw.env!r}|{problem}")
        config = making.config_in_effect(hw)
        if making.several_egos(config):
            raise ValueError(f"highway.env|{hw.env!r}|an environment with one controlled "
                             "vehicle (the wrapper takes over one ego)")
        return int(config["simulation_frequency"]), int(config["policy_frequency"])

    def _check_striker(self, event: CollisionSection, key: str) -> None:
        """The contact point on the ego's face; in the model backend, that the striker
        approaches (a host's ego brings its own motion, checked at the impact)."""
        striker = event.striker
        length, width = self.vehicle.dimensions()
        half = 0.5 * (length if striker.face in ("left", "right") else width)
        if abs(striker.offset_m) > half:
            raise ValueError(f"{key}.offset_m|{striker.offset_m}|a point on the ego's "
                             f"{striker.face} face, within ±{half:g} m of its centre")
        if self.backend != "model":
            return
        if striker.vehicle is not None:
            raise ValueError(f"{key}.vehicle|{striker.vehicle!r}|no striker vehicle in the "
                             "model backend (it has no traffic): a sumo or highway backend")
        try:
            model_impact(self, event)
        except impact.NoApproach as e:
            raise ValueError(f"{key}|{striker.speed} m/s at heading_deg {striker.heading_deg} "
                             f"on the {striker.face} face|a striker that approaches the "
                             f"ego: {e}") from None

    def _check_highway(self, frequency: int, policy: int) -> None:
        hw = self.highway or HighwaySection()
        if isinstance(self.collision, list):
            raise ValueError("collision|a list|one impact: highway-env has one ego")
        frame = 1.0 / frequency
        if not _whole(frame, self.substep):
            own = "" if hw.simulation_frequency is not None else f" ({hw.env}'s own)"
            raise ValueError(
                f"highway.simulation_frequency|{frequency}{own}|a frame (1 / frequency) of a "
                f"whole number of substeps (substep = {self.substep}; at {frequency} Hz "
                f"{self._fitting(frame)} would do, as would no substep)")
        if not _whole_or_zero(self.collision.time, frame):
            raise ValueError(f"collision.time|{self.collision.time}|a whole number of frames "
                             f"({frame:g} s)")
        if frequency % policy:
            raise ValueError(f"highway.policy_frequency|{policy}|a divisor of "
                             f"simulation_frequency ({frequency})")
        # The episode ends with the recovery, at the end of a policy step.
        if not _whole(self.collision.time + self.duration, 1.0 / policy):
            raise ValueError(f"duration|{self.duration}|a recovery that ends on a policy step: "
                             f"collision.time + duration ({self.collision.time} + "
                             f"{self.duration} s) a whole number of 1 / policy_frequency "
                             f"({1.0 / policy:g} s)")

    def _fitting(self, step: float) -> str:
        """The default sub-step at a host step, for an error about a given one."""
        substep = fitting_substep(step, self.log_interval, 1.0 / self.control.rate_hz)
        if substep is None:
            return "a substep that divides it"
        per_second = round(1.0 / substep)
        unit = per_second != 1000 and math.isclose(per_second * substep, 1.0, rel_tol=1e-12)
        return f"substep = {substep!r}" + (f" (1/{per_second} s)" if unit else "")

    def _check_sumo(self, attached_step: float | None) -> None:
        """``attached_step``: the step length of the running simulation attached to."""
        if attached_step is not None:
            if not _whole(attached_step, self.substep):
                raise ValueError(f"substep|{self.substep}|a step that divides the "
                                 f"simulation's step length ({attached_step} s): "
                                 f"{self._fitting(attached_step)}, or no substep")
            return  # the impact's time is checked against the running simulation's clock
        if self.sumo is None:
            raise ValueError("sumo|missing|a [sumo] section with a config, or a network and "
                             "routes")
        step = self.sumo.step
        if not _whole(step, self.substep):
            raise ValueError(f"sumo.step_length|{step}|a whole number of substeps "
                             f"(substep = {self.substep}; {self._fitting(step)} would do, "
                             "as would no substep)")
        events = self.collision if isinstance(self.collision, list) else [self.collision]
        seen = set()
        begin, end = self.sumo.begin, self.sumo.end_s
        for i, event in enumerate(events):
            key = "collision" if not isinstance(self.collision, list) else f"collision[{i}]"
            if end is not None and event.time >= end:  # the window's own: sumo/window.py
                last = end - (step if self.metrics.allow_truncated else self.duration)
                raise ValueError(f"{key}.time|{event.time}|an impact before SUMO's end "
                                 f"({end:g} s): at most {last:g} s")
            if event.time < begin:
                raise ValueError(f"{key}.time|{event.time}|a time after the simulation's "
                                 f"begin ({begin} s)")
            if not _whole_or_zero(event.time - begin, step):
                raise ValueError(f"{key}.time|{event.time}|a whole number of SUMO steps "
                                 f"({step} s)" + (f" from its begin ({begin} s)" if begin
                                                   else ""))
            if event.enabled and event.vehicle in seen:
                raise ValueError(f"{key}.vehicle|{event.vehicle!r}|one impact per vehicle")
            seen.add(event.vehicle)


def model_impact(scenario: Scenario, event: CollisionSection) -> impact.Impact:
    """The model backend's impact from a striker: the ego at collision.vx0 straight ahead,
    not turning (DESIGN §3.7)."""
    params = scenario.vehicle.params()
    ego = impact.Body(params.m, params.iz, 0.0, 0.0, event.vx0, 0.0, 0.0)
    return event.striker.strike(ego, *scenario.vehicle.dimensions())


# A run longer than this many RK4 sub-steps is a mistake (20 s at 1e-9 s, say): refused.
MAX_SUBSTEPS = 1e9
SUBSTEPS_A_SECOND = 7e6  # one run's RK4 sub-steps a second on one core (measured, 2026-12)

# A run's log and the trajectory and metrics made from it: about 30 float64 columns a row.
_LOG_BYTES_A_ROW = 30 * 8
_MEMORY_SHARE = 0.5


def _physical_memory() -> float:
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def fitting_substep(step: float, *intervals: float) -> float | None:
    """The longest sub-step of at most DEFAULT_SUBSTEP_S of which ``step`` and each of
    ``intervals`` are whole numbers; None if none of at least MIN_DEFAULT_SUBSTEP_S is.

    Exact: the sub-steps that divide them all are their greatest common divisor over whole
    numbers, so the longest of at most 1 ms is that divisor over the least whole number that
    brings it to 1 ms or less (0.1 s and 0.01 s: 0.01 s / 10, the float 0.001; 1/15 s and
    0.01 s: 1/300 s / 4 = 1/1200 s)."""
    common: Fraction | None = None
    for value in (step, *intervals):
        exact = _exact(value)
        if not math.isclose(float(exact), value, rel_tol=1e-9, abs_tol=1e-12):
            return None
        common = exact if common is None else _common_divisor(common, exact)
    substep = common / math.ceil(common / _exact(DEFAULT_SUBSTEP_S))
    return float(substep) if substep >= _exact(MIN_DEFAULT_SUBSTEP_S) else None


def _exact(value: float) -> Fraction:
    """The fraction a step or interval stands for (0.1: 1/10, not the float's binary value)."""
    return Fraction(value).limit_denominator(_STEP_DENOMINATOR)


def _common_divisor(a: Fraction, b: Fraction) -> Fraction:
    """The greatest d of which a and b are whole multiples."""
    return Fraction(math.gcd(a.numerator * b.denominator, b.numerator * a.denominator),
                    a.denominator * b.denominator)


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
        # utf-8-sig: a byte-order mark (as some Windows editors write) is not part of TOML.
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file; expected a scenario TOML file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot be read ({e}); expected a scenario TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None


def load_scenario(path: str | Path, sets: list[str] = ()) -> Scenario:
    """Read and validate a scenario file (what ``postcrash run`` and ``postcrash check`` do).

    Args:
        path: The scenario file (TOML); relative file names in it are relative to it.
        sets: ``section.key=value`` overrides, as ``--set`` gives them.

    Returns:
        The validated scenario.

    Raises:
        postcrash.errors.InputError: Naming the file, the key, the value and what was
            expected.
    """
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
        elif not (part.endswith("Section") or part.startswith(("list[", "function-"))):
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
    if kind == "less_than_equal":
        return f"a number <= {ctx['le']}"
    if kind == "less_than":
        return f"a number < {ctx['lt']}"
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
