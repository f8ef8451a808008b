"""Vehicle parameters of the single-track models, and the named presets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

# Positions in the float64 parameter vector the compiled kernels read (see ``as_array``).
M, IZ, LF, LR, C_AF, C_AR, MU0, MU1, G, K_D = range(10)
N_PARAMS = 10


@dataclass(frozen=True)
class VehicleParams:
    """One vehicle. Cornering stiffnesses are per tyre (two tyres an axle)."""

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

    def as_tuple(self) -> tuple[float, ...]:
        """The parameters in kernel order (M, IZ, ... K_D), as the models take them."""
        return tuple(float(getattr(self, f.name)) for f in fields(self))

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

PRESETS: dict[str, VehicleParams] = {
    # Table 1. lf, lr are not printed; lf = lr = 1.34 m makes the car neutral-steer
    # (Cαf·lf = Cαr·lr), which is why Case 1 without control ends parallel to the track
    # (DESIGN §3.2).
    "paper": VehicleParams(
        m=1750.0, iz=2350.0, lf=1.34, lr=1.34, c_af=12e4, c_ar=12e4,
        mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=9.8, k_d=_PAPER_K_D,
    ),
    # CommonRoad vehicle models 1-3, converted to per-tyre cornering stiffness
    # Cα = 21.92 /rad · static axle load / 2 with g = 9.81.
    "commonroad_ford_escort": VehicleParams(
        m=1225.888, iz=1538.853, lf=0.88392, lr=1.50876, c_af=83112.0, c_ar=48692.0,
        mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=9.81, k_d=_PAPER_K_D,
    ),
    "commonroad_bmw_320i": VehicleParams(
        m=1093.295, iz=1791.6, lf=1.156196, lr=1.422717, c_af=64848.0, c_ar=52700.0,
        mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=9.81, k_d=_PAPER_K_D,
    ),
    "commonroad_vw_vanagon": VehicleParams(
        m=1478.898, iz=2473.118, lf=1.150792, lr=1.321136, c_af=84982.0, c_ar=74025.0,
        mu0=_PAPER_MU0, mu1=_PAPER_MU1, g=9.81, k_d=_PAPER_K_D,
    ),
}
