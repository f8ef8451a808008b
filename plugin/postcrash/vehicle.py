"""Vehicle parameters of the single-track models, and the named presets."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

# Positions in the float64 parameter vector the compiled kernels read (see ``as_array``).
(M, IZ, LF, LR, C_AF, C_AR, MU0, MU1, G, K_D, FRICTION, MAX_STEER, MAX_STEER_RATE, MAX_FORCE,
 MAX_BRAKE, TYRE_C, TYRE_D, TYRE_E, TYRE_K, TRACK, TYRE_X_PEAK) = range(21)
N_PARAMS = 21

# CommonRoad's tyre (its vehicles 1-3 share it): the lateral Magic Formula's coefficients,
# taken from the commonroad-vehicle-models package (``parameters_tire.yaml``) at import.
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2 as _cr_vehicle2  # noqa: E402

_CR_TYRE = _cr_vehicle2().tire


def magic_peak(c: float, e: float) -> float:
    """x = B·α at the lateral Magic Formula's peak: C·atan(x − E·(x − atan x)) = π/2."""
    target = math.tan(math.pi / (2.0 * c)) if c > 1.0 else math.inf
    if not math.isfinite(target):
        return math.inf
    x = target
    for _ in range(100):  # Newton on x − E·(x − atan x) = target; monotone for E < 1
        g = x - e * (x - math.atan(x)) - target
        dg = 1.0 - e * (1.0 - 1.0 / (1.0 + x * x))
        step = g / dg
        x -= step
        if abs(step) < 1e-15 * max(1.0, abs(x)):
            break
    return x


@dataclass(frozen=True)
class VehicleParams:
    """One vehicle. Cornering stiffnesses are per tyre (two tyres an axle). A limit of None is
    no limit (the paper's vehicle has none)."""

    m: float  # kg
    iz: float  # kg m^2, yaw moment of inertia
    lf: float  # m, CG to front axle
    lr: float  # m, CG to rear axle
    c_af: float  # N/rad, front tyre cornering stiffness
    c_ar: float  # N/rad, rear tyre cornering stiffness
    mu0: float  # -, rolling-friction constant
    mu1: float  # s^2/m^2, speed-dependent rolling-friction coefficient
    g: float  # m/s^2
    k_d: float  # N s^2/m^2, lumped aerodynamic drag (F_air = k_d * vx^2)
    friction: float = 1.0  # -, tyre-road friction coefficient (wet 0.5-0.7, snow 0.3, ice 0.1)
    max_steer_rad: float | None = None  # rad, |steering angle|
    max_steer_rate_rad_s: float | None = None  # rad/s, |steering rate|
    max_force_n: float | None = None  # N, tractive force F_xt (the model's, on each axle)
    max_brake_n: float | None = None  # N, braking force -F_xt
    # The lateral Magic Formula of the "pacejka" tyres (CommonRoad's tyre by default):
    # shape C, peak factor D (times friction), curvature E, stiffness factor K (K_y = K·Fz).
    tyre_c: float = float(_CR_TYRE.p_cy1)
    tyre_d: float = float(_CR_TYRE.p_dy1)
    tyre_e: float = float(_CR_TYRE.p_ey1)
    tyre_k: float = float(_CR_TYRE.p_ky1)
    # m, the distance between an axle's left and right wheels: the lever of a wheel brake's
    # yaw moment (DESIGN §3.10). The paper gives none: a mid-size car's.
    track_m: float = 1.5

    def as_tuple(self) -> tuple[float, ...]:
        """The parameters in kernel order (M, IZ, ... TRACK, TYRE_X_PEAK), as the models take them;
        no limit is an infinite one."""
        values = [math.inf if getattr(self, f.name) is None else float(getattr(self, f.name))
                  for f in fields(self)]
        return (*values, magic_peak(self.tyre_c, self.tyre_e))

    def as_array(self) -> np.ndarray:
        return np.array(self.as_tuple(), dtype=np.float64)

    def with_overrides(self, **overrides: float) -> VehicleParams:
        return replace(self, **overrides)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


FIELD_NAMES = tuple(f.name for f in fields(VehicleParams))

# The paper's friction and drag constants, shared by every preset (issue #2).
_PAPER_MU0 = 0.015
_PAPER_MU1 = 7e-6
_PAPER_K_D = 0.98


def commonroad(number: int) -> VehicleParams:
    """CommonRoad's vehicle ``number`` (1 Ford Escort, 2 BMW 320i, 3 VW Vanagon) from the
    commonroad-vehicle-models package: its mass, yaw inertia, axle distances, steering and
    acceleration limits, and per-tyre cornering stiffness Cα = −p_ky1 · static axle load / 2
    (its tyre's K_y = p_ky1·Fz, two tyres an axle); the paper's friction and drag constants."""
    import importlib

    module = importlib.import_module(f"vehiclemodels.parameters_vehicle{number}")
    p = getattr(module, f"parameters_vehicle{number}")()
    g = 9.81
    wheelbase = p.a + p.b
    load_front, load_rear = p.m * g * p.b / wheelbase, p.m * g * p.a / wheelbase
    stiffness = -p.tire.p_ky1
    # a_max bounds the acceleration both ways; the model's F_xt acts on each of two axles.
    axle_force = 0.5 * p.m * p.longitudinal.a_max
    return VehicleParams(
        m=p.m, iz=p.I_z, lf=p.a, lr=p.b, c_af=stiffness * load_front / 2.0,
        c_ar=stiffness * load_rear / 2.0, mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=g, k_d=_PAPER_K_D,
        max_steer_rad=p.steering.max, max_steer_rate_rad_s=p.steering.v_max,
        max_force_n=axle_force, max_brake_n=axle_force, tyre_c=p.tire.p_cy1,
        tyre_d=p.tire.p_dy1, tyre_e=p.tire.p_ey1, tyre_k=p.tire.p_ky1,
        track_m=0.5 * (p.T_f + p.T_r))


def commonroad_dimensions(number: int) -> tuple[float, float]:
    """CommonRoad's vehicle ``number``: (length, width), m."""
    import importlib

    module = importlib.import_module(f"vehiclemodels.parameters_vehicle{number}")
    p = getattr(module, f"parameters_vehicle{number}")()
    return p.l, p.w


# The bodies' (length, width), m: the paper gives none (a mid-size car's).
DEFAULT_DIMENSIONS = (4.5, 1.8)
DIMENSIONS: dict[str, tuple[float, float]] = {
    "paper": DEFAULT_DIMENSIONS,
    "commonroad_ford_escort": commonroad_dimensions(1),
    "commonroad_bmw_320i": commonroad_dimensions(2),
    "commonroad_vw_vanagon": commonroad_dimensions(3),
}

PRESETS: dict[str, VehicleParams] = {
    # Table 1. lf, lr are not printed; lf = lr = 1.34 m makes the car neutral-steer
    # (Cαf·lf = Cαr·lr), which is why Case 1 without control ends parallel to the track
    # (DESIGN §3.2). No actuator limits, as in the paper.
    "paper": VehicleParams(
        m=1750.0, iz=2350.0, lf=1.34, lr=1.34, c_af=12e4, c_ar=12e4,
        mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=9.8, k_d=_PAPER_K_D,
    ),
    "commonroad_ford_escort": commonroad(1),
    "commonroad_bmw_320i": commonroad(2),
    "commonroad_vw_vanagon": commonroad(3),
}
