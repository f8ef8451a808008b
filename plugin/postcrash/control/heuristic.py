"""The paper's heuristic recovery law (eqs. 10-20), its Table 2 presets, and the curvature
feedforward that lets it follow a road that bends."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from numba import njit

from postcrash.control import layout as L
from postcrash.vehicle import C_AF, C_AR, LF, LR, M

# The law's block in the control record.
K_DIR, A1_DEG, K1, TAU0, TAU1, TAU2, TAU3, A_C, TAU_C1, TAU_C2 = range(L.BLOCK, L.BLOCK + 10)


@dataclass(frozen=True)
class RecoveryLaw:
    """Steering and tractive-force law; times in s since the collision.

    ``a1_deg`` is in degrees: Table 2's A1 = 0.175 has no unit and restores nothing read as
    radians (DESIGN §3.2). ``f_i`` is the paper's "initial force"; None means K_d·vx0²/2,
    which holds vx0 at zero steer in the generalized model. ``kind`` is "heuristic", or "none"
    / "external" for the holding force alone (plus an agent's inputs).
    """

    kind: str = "heuristic"
    k_dir: float = 0.0
    a1_deg: float = 0.0
    k1: float = 0.0
    tau0: float = 0.0
    tau1: float = 1.0
    tau2: float = 1.0
    tau3: float = 2.0
    a_c: float = 0.0  # N
    tau_c1: float = 0.0
    tau_c2: float = 1.0
    f_i: float | None = None  # N

    def initial_force(self, k_d: float, vx0: float) -> float:
        return self.f_i if self.f_i is not None else 0.5 * k_d * vx0 * vx0

    def as_array(self, k_d: float, vx0: float) -> np.ndarray:
        """The control record (no feedforward, no updates: the paper's open-loop law)."""
        c = np.zeros(L.N_CONTROL)
        c[L.KIND] = L.KIND_IDS[self.kind]
        c[L.UPDATE_STEPS] = 2.0**62  # an open-loop law is never updated
        c[L.F_I] = self.initial_force(k_d, vx0)
        c[L.VX_REF] = vx0
        c[K_DIR], c[A1_DEG], c[K1] = self.k_dir, self.a1_deg, self.k1
        c[TAU0], c[TAU1], c[TAU2], c[TAU3] = self.tau0, self.tau1, self.tau2, self.tau3
        c[A_C], c[TAU_C1], c[TAU_C2] = self.a_c, self.tau_c1, self.tau_c2
        return c

    def with_overrides(self, **overrides) -> RecoveryLaw:
        return replace(self, **overrides)

    def to_dict(self) -> dict:
        return asdict(self)


def _table2(k1: float, a_c: float, k_dir: float, tau1: float) -> RecoveryLaw:
    return RecoveryLaw(kind="heuristic", k_dir=k_dir, a1_deg=0.175, k1=k1, tau0=1.0, tau1=tau1,
                       tau2=10.0, tau3=11.0, a_c=a_c, tau_c1=5.443, tau_c2=10.0)


PRESETS: dict[str, RecoveryLaw] = {
    "paper-case1-generalized": _table2(k1=-1.91, a_c=900.0, k_dir=-0.2, tau1=3.0),
    "paper-case1-reference": _table2(k1=-1.818, a_c=1500.0, k_dir=-0.2, tau1=3.0),
    "paper-case2-generalized": _table2(k1=-1.4665, a_c=900.0, k_dir=-0.5, tau1=5.195),
    "paper-case2-reference": _table2(k1=-1.353, a_c=1550.0, k_dir=-0.5, tau1=5.195),
}


@njit(cache=True, inline="always")
def pulse(t, amplitude, t0, t1):
    """A half sine on [t0, t1): eqs. 13, 16 and 20 with T = 2·(t1 − t0)."""
    if t0 <= t < t1:
        return amplitude * math.sin(math.pi * (t - t0) / (t1 - t0))
    return 0.0


@njit(cache=True, inline="always")
def law(t, c):
    """(steering in rad, tractive force in N) of the law at t s after the collision.

    Eq. 17 with A2 = K1·A1 (Table 2 lists K1, the equations use A2) and δ2 on eq. 14's window
    [τ2, τ3) (eq. 15's reversed steps are a typo); eqs. 18-20 for the force. "none" and
    "external" records have their holding force F_i here and no steering.
    """
    if c[L.KIND] != L.HEURISTIC:
        return 0.0, c[L.F_I]
    a1 = c[A1_DEG]
    steer_deg = c[K_DIR] * (pulse(t, a1, c[TAU0], c[TAU1]) + pulse(t, c[K1] * a1, c[TAU2], c[TAU3]))
    force = c[L.F_I] + pulse(t, c[A_C], c[TAU_C1], c[TAU_C2])
    return math.radians(steer_deg), force


@njit(cache=True, forceinline=True)
def steady_state_steer(kappa, vx, p):
    """The steering that holds a curvature κ at speed vx on the linear single-track model:
    δ = κ·(L + K_us·vx²), K_us = m/L·(lr/Cf − lf/Cr) with the axles' stiffness C = 2Cα."""
    wheelbase = p[LF] + p[LR]
    k_us = p[M] / wheelbase * (p[LR] / (2.0 * p[C_AF]) - p[LF] / (2.0 * p[C_AR]))
    return kappa * (wheelbase + k_us * vx * vx)
