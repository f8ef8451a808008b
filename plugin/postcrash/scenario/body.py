"""`[vehicle]` and `[model]`: the vehicle's parameters, body and actuator limits, and the body
and tyre model it moves by."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from postcrash import vehicle
from postcrash.scenario.base import NonNegative, Positive, Section, names
from postcrash.vehicle import VehicleParams


class VehicleSection(Section):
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
            raise ValueError(f"preset|{self.preset!r}|one of {names(vehicle.PRESETS)}")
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


class ModelSection(Section):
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
