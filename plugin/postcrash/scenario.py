"""Scenario files (DESIGN §5): TOML, strict, every key overridable with ``--set``.

Validation happens here, once, at the edge; everything past ``load_scenario`` trusts its input.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from postcrash import control, vehicle
from postcrash.control import RecoveryLaw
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

    @model_validator(mode="after")
    def _known_preset(self) -> VehicleSection:
        if self.preset not in vehicle.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(vehicle.PRESETS)}")
        return self

    def params(self) -> VehicleParams:
        overrides = {k: v for k, v in self if k != "preset" and v is not None}
        return vehicle.PRESETS[self.preset].with_overrides(**overrides)


class ModelSection(_Section):
    name: Literal["generalized", "reference_3dof"] = "generalized"
    min_speed: Positive = 1.0  # m/s; below it the kinematic model takes over (DESIGN §3.5)


class CollisionSection(_Section):
    vx0: Positive = 30.0  # m/s, model backend; a host's ego brings its own speed
    vy0: float = 0.0  # m/s
    wz0: float = 0.0  # rad/s
    time: NonNegative = 0.0  # s, host backends: simulation time of the impact


_LAW_FIELDS = ("k_dir", "a1_deg", "k1", "tau0", "tau1", "tau2", "tau3", "a_c", "tau_c1", "tau_c2")


class ControlSection(_Section):
    kind: Literal["heuristic", "none"] = "heuristic"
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

    @model_validator(mode="after")
    def _complete_and_ordered(self) -> ControlSection:
        if self.preset is not None and self.preset not in control.PRESETS:
            raise ValueError(f"preset|{self.preset!r}|one of {_names(control.PRESETS)}")
        if self.kind == "none":
            return self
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
        base = control.PRESETS[self.preset] if self.preset is not None else RecoveryLaw()
        overrides = {k: getattr(self, k) for k in (*_LAW_FIELDS, "f_i")
                     if getattr(self, k) is not None}
        return base.with_overrides(kind=self.kind, **overrides)


class MetricsSection(_Section):
    lateral_error_m: Positive = 0.5
    heading_error_deg: Positive = 2.0
    yaw_rate_rad_s: Positive = 0.05
    hold_s: NonNegative = 2.0

    def thresholds(self) -> Thresholds:
        return Thresholds(**dict(self))


class Scenario(_Section):
    name: str = "scenario"
    backend: Literal["model"] = "model"
    duration: Positive = 20.0  # s of recovery after the collision
    substep: Positive = 0.001  # s, RK4 step
    log_interval: Positive = 0.01  # s between trajectory rows
    vehicle: VehicleSection = VehicleSection()
    model: ModelSection = ModelSection()
    collision: CollisionSection = CollisionSection()
    control: ControlSection = ControlSection(preset="paper-case1-generalized")
    metrics: MetricsSection = MetricsSection()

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
        return self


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
    return validate(data, str(path), bool(sets))


def validate(data: dict, source: str, with_sets: bool = False) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        where = f"{source} (with --set)" if with_sets else source
        raise InputError(_describe(e.errors()[0], data, where)) from None


def _describe(err: dict, data: dict, source: str) -> str:
    loc = [str(p) for p in err["loc"] if not isinstance(p, int)]
    if err["type"] == "value_error":
        # Our own checks: "key|value|expected", the key relative to the section that raised.
        key, value, expected = str(err["ctx"]["error"]).split("|", 2)
        return f"{source}: {'.'.join([*loc, key])} = {value}: expected {expected}"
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
        model = model.model_fields[part].annotation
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
