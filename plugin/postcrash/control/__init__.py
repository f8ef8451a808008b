"""Recovery controllers (DESIGN §3.4, §3.8): what a scenario's [control] asks for, and the
compiled records the kernels run it from.

Each kind is a module with its own block of the control record and its own compiled update:
``heuristic`` (the paper's law, with the curvature feedforward), ``feedback`` (LQR on the
linearised error dynamics), ``brake`` (the multi-collision brake); ``tune`` finds the paper's
law's parameters for an impact. ``kernel`` dispatches to them inside the RK4 kernel.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from postcrash import models
from postcrash.control import brake, feedback
from postcrash.control import layout as L
from postcrash.control.heuristic import PRESETS, RecoveryLaw, law, pulse
from postcrash.control.layout import (
    BRAKE,
    EXTERNAL,
    F_I,
    FEEDBACK,
    HEURISTIC,
    KIND,
    KIND_IDS,
    N_CONTROL,
    N_CSTATE,
    NONE,
)
from postcrash.models import model_id
from postcrash.path import ReferencePath
from postcrash.vehicle import G, M, VehicleParams

__all__ = ["BRAKE", "EXTERNAL", "F_I", "FEEDBACK", "HEURISTIC", "KIND", "KIND_IDS", "N_CONTROL",
           "N_CSTATE", "NONE", "PRESETS", "ControlSpec", "RecoveryLaw", "law", "pack", "pulse"]

PREVIEW_S = 0.2  # curvature is read this far ahead of the car: the steering's lag
# The feedback reads it nearer: its LQR regulates to the steady state of the curvature it reads
# (e_ψ, vy, wz and δ together), so a longer preview cuts into the bends. Measured on highway-env
# (vy0 1.5 m/s at 2 s, Fiala, seeds 1-3, 20 s): racetrack-v0 recovered 1/3 at 0.2 s, 3/3 at
# 0.1 s and at 0.0 s; u-turn-v0's peak deviation 0.27 m at 0.2, 0.21 m at 0.1, 0.46 m at 0.0.
FEEDBACK_PREVIEW_S = 0.1
WHEEL_BRAKING_KINDS = ("feedback", "brake", "mpc")  # the kinds that may brake single wheels
# The limits are applied a hair inside their values, so that a ramp at the limit, measured as
# the finite difference of two logged floats, never reads above it by a rounding.
_INSIDE = 1.0 - 1e-12


@dataclass(frozen=True)
class ControlSpec:
    """A controller as a scenario's [control] section gives it (validated there)."""

    kind: str = "heuristic"  # none | heuristic | brake | feedback | tuned | external
    law: RecoveryLaw = field(default_factory=RecoveryLaw)  # heuristic; tuned's start
    feedforward: bool = True  # heuristic: plus the steady-state steering for the curvature
    rate_hz: float = 100.0  # closed-loop kinds' update rate; inputs held in between
    max_steer_rad: float = 0.5  # feedback
    max_steer_rate_rad_s: float = 0.6  # feedback
    brake_decel_mps2: float = brake.DECEL_MPS2
    brake_until_mps: float = brake.UNTIL_MPS
    design_model: str | None = None  # the model feedback's gains / tuned's law come from
    tune_budget: int = 1600  # tuned: runs of the model the search may take
    tune_seed: int = 0  # tuned: the search's seed
    tune_substep: float = 0.01  # s, tuned: the search's RK4 step
    # Each wheel braked on its own, ESC (DESIGN §3.10): None is on for the kinds that brake
    # the wheels (feedback, brake), off for the others.
    wheel_brakes: bool | None = None
    mpc: object | None = None  # "mpc": its ``control.mpc.MpcSpec``

    def brakes_wheels(self) -> bool:
        """Whether this controller brakes single wheels."""
        if self.wheel_brakes is None:
            return self.kind in WHEEL_BRAKING_KINDS
        return self.wheel_brakes

    def to_dict(self) -> dict:
        record = asdict(self)
        if self.mpc is None:
            del record["mpc"]
        return record


def rolling_force(p: tuple, vx: float) -> float:
    """What holds the whole car's speed vx against its saturating tyres' rolling resistance (N):
    (μ0 + μ1·vx²)·m·g, faded in near rest as the resistance is (``models.rolling_resistance``)."""
    return -models.rolling_resistance(max(vx, 0.0), p[M] * p[G], p)


def update_steps(rate_hz: float, substep: float) -> int:
    return max(1, round(1.0 / (rate_hz * substep)))


def pack(spec: ControlSpec, *, vehicle: VehicleParams, model: str, vx0: float,
         substep: float, path: ReferencePath,
         tyres: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """(control record, initial control state) of a run that starts at speed vx0 on ``path``
    with ``tyres``. "tuned" must have been resolved into its law ("heuristic") before."""
    kind = "heuristic" if spec.kind == "tuned" else spec.kind
    c = spec.law.with_overrides(kind=kind if kind in ("none", "heuristic", "external")
                                else "none").as_array(vehicle.k_d, vx0)
    c[L.KIND] = KIND_IDS[kind]
    # A controller plans within the vehicle's own limits too (the kernel enforces those).
    c[L.MAX_STEER] = min(spec.max_steer_rad, vehicle.max_steer_rad or math.inf) * _INSIDE
    c[L.MAX_STEER_RATE] = min(spec.max_steer_rate_rad_s,
                              vehicle.max_steer_rate_rad_s or math.inf) * _INSIDE
    c[L.PREVIEW_S] = FEEDBACK_PREVIEW_S if kind == "feedback" else PREVIEW_S
    curved = bool(np.any(path.curvature != 0.0))
    if kind in ("feedback", "brake", "mpc") or (kind == "heuristic" and spec.feedforward
                                                 and curved):
        c[L.UPDATE_STEPS] = update_steps(spec.rate_hz, substep)
    if kind == "heuristic":
        # On a straight path the feedforward is zero: the paper's law, bit for bit.
        c[L.FEEDFORWARD] = 1.0 if spec.feedforward and curved else 0.0
    elif kind == "feedback":
        design = model_id(spec.design_model or model, tyres)
        feedback.block(c, design, vehicle.as_tuple(), c[L.UPDATE_STEPS] * substep)
    elif kind == "brake":
        brake.block(c, spec.brake_decel_mps2, spec.brake_until_mps)
    if kind in WHEEL_BRAKING_KINDS and spec.brakes_wheels():
        c[L.WHEEL_BRAKES] = 1.0
    if tyres != "linear" and model == "generalized":
        # The saturating tyres' rolling resistance (DESIGN §3.6): the holding force makes up
        # for it as it does for the drag, on each axle its share (the linear tyres' law is
        # the paper's, whose rolling term vanishes straight ahead).
        c[L.ROLLING] = 1.0
        if spec.law.f_i is None:
            c[L.F_I] += 0.5 * rolling_force(vehicle.as_tuple(), vx0)
    cs = np.zeros(N_CSTATE)
    return c, cs
