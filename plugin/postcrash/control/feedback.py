"""A closed-loop recovery controller: LQR on the linearised single-track error dynamics,
scheduled on speed, steering through a rate-limited actuator (DESIGN §3.8).

Error state x = (e_y, e_ψ, vy, wz, δ), input u = δ' (the steering rate):

    e_y' = vy + vx·e_ψ          e_ψ' = wz − vx·κ
    (vy', wz') = the model's Jacobian in (vy, wz, δ) at (vx, 0, 0, δ = 0, holding force)
    δ'  = u

The steering rate is the input because it is what the actuator limits: the gains weigh it, and
a saturated rate is a ramp the model follows exactly. The design is discrete (zero-order hold
of u over the update period, as the kernel applies it); gains are tabled on speed and
interpolated. On a curve the controller regulates to the steady state that holds the path's
curvature (read ahead at ``PREVIEW_S``), so there is no error left in a long bend.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from scipy.linalg import expm, solve_discrete_are

from postcrash import models
from postcrash.control import layout as L
from postcrash.track import curvature_at, project, wrap
from postcrash.vehicle import K_D, M

N_ROW = 9  # v, five gains, steady state vy, δ, e_ψ per unit curvature
ROWS, KV = L.BLOCK, L.BLOCK + 1
TABLE = L.BLOCK + 2
MAX_ROWS = (L.N_CONTROL - TABLE) // N_ROW
SPEEDS_MPS = (1.0, 2.0, 3.0, 4.5, 6.5, 9.0, 12.5, 17.0, 23.0, 31.0, 42.0, 56.0, 75.0)
SPEED_GAIN = 0.5  # 1/s: the speed error dies out in about 2 s

# LQR weights: the error each state may have, the steering rate each costs (Bryson's rule).
E_Y_M = 0.3
E_PSI_RAD = 0.03
VY_MPS = 1.0
WZ_RAD_S = 0.1
STEER_RAD = 0.1
RATE_RAD_S = 0.3


def jacobian(model: int, vx: float, p: tuple) -> np.ndarray:
    """d(vy', wz')/d(vy, wz, δ) of the model at straight driving and the holding force."""
    f = 0.5 * p[K_D] * vx * vx
    base = np.array([0.0, 0.0, 0.0])
    out = np.empty((2, 3))
    for j in range(3):
        step = 1e-6 * (1.0 if j < 2 else 0.1)
        plus, minus = base.copy(), base.copy()
        plus[j] += step
        minus[j] -= step
        fp = models.dynamic(model, vx, plus[0], plus[1], plus[2], f, p)
        fm = models.dynamic(model, vx, minus[0], minus[1], minus[2], f, p)
        out[0, j] = (fp[1] - fm[1]) / (2.0 * step)
        out[1, j] = (fp[2] - fm[2]) / (2.0 * step)
    return out


def design(model: int, vx: float, p: tuple, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(gains K of u = −K·x, steady state (vy, δ, e_ψ) per unit curvature) at speed vx."""
    jac = jacobian(model, vx, p)
    a = np.zeros((5, 5))
    a[0, 1], a[0, 2] = vx, 1.0
    a[1, 3] = 1.0
    a[2, 2:4], a[2, 4] = jac[0, :2], jac[0, 2]
    a[3, 2:4], a[3, 4] = jac[1, :2], jac[1, 2]
    b = np.zeros((5, 1))
    b[4, 0] = 1.0
    # Zero-order hold of the rate over the update period: exp([[A, B], [0, 0]]·T).
    m = np.zeros((6, 6))
    m[:5, :5], m[:5, 5:] = a, b
    phi = expm(m * period_s)
    ad, bd = phi[:5, :5], phi[:5, 5:]
    q = np.diag(1.0 / np.array([E_Y_M, E_PSI_RAD, VY_MPS, WZ_RAD_S, STEER_RAD]) ** 2)
    r = np.array([[1.0 / RATE_RAD_S**2]])
    x = solve_discrete_are(ad, bd, q, r)
    gains = np.linalg.solve(r + bd.T @ x @ bd, bd.T @ x @ ad)[0]
    # Steady cornering: wz = κ·vx, vy' = wz' = 0, e_y' = 0.
    vy_d = np.linalg.solve(jac[:, [0, 2]], -jac[:, 1] * vx)
    return gains, np.array([vy_d[0], vy_d[1], -vy_d[0] / vx])


@lru_cache(maxsize=256)
def _table(model: int, p: tuple, period_s: float) -> np.ndarray:
    rows = []
    for v in SPEEDS_MPS:
        gains, steady = design(model, v, p, period_s)
        rows.append(np.concatenate([[v], gains, steady]))
    return np.array(rows)


def block(c: np.ndarray, model: int, p: tuple, period_s: float) -> None:
    """Write the gain table designed on ``model`` with the vehicle ``p`` into the record."""
    table = _table(model, tuple(float(v) for v in p), float(period_s))
    c[ROWS], c[KV] = len(table), SPEED_GAIN
    c[TABLE: TABLE + table.size] = table.ravel()


@njit(cache=True, inline="always")
def _row(c, vx, j):
    """Entry j of the table's row interpolated at speed vx (clamped to the table's speeds)."""
    n = int(c[ROWS])
    if vx <= c[TABLE]:
        return c[TABLE + j]
    last = TABLE + (n - 1) * N_ROW
    if vx >= c[last]:
        return c[last + j]
    i = 0
    while c[TABLE + (i + 1) * N_ROW] < vx:
        i += 1
    lo = TABLE + i * N_ROW
    w = (vx - c[lo]) / (c[lo + N_ROW] - c[lo])
    return c[lo + j] + w * (c[lo + N_ROW + j] - c[lo + j])


@njit(cache=True, inline="always")
def update(c, cs, t, h, vx, vy, wz, x, y, psi, p, path):
    """New steering rate and force from the state; the steering ramps from where it is."""
    i, e_y, theta, station = project(path, x, y, cs[L.PATH_I])
    cs[L.PATH_I] = i
    e_psi = wrap(psi - theta)
    speed = max(vx, 0.0)
    kappa = curvature_at(path, station + speed * c[L.PREVIEW_S])
    d_now = cs[L.D_U] + cs[L.RATE] * (t - cs[L.T_U])
    u = -(_row(c, speed, 1) * e_y
          + _row(c, speed, 2) * (e_psi - _row(c, speed, 8) * kappa)
          + _row(c, speed, 3) * (vy - _row(c, speed, 6) * kappa)
          + _row(c, speed, 4) * (wz - kappa * speed)
          + _row(c, speed, 5) * (d_now - _row(c, speed, 7) * kappa))
    period = c[L.UPDATE_STEPS] * h
    limit = c[L.MAX_STEER]
    target = min(max(d_now + u * period, -limit), limit)
    rate = min(max((target - d_now) / period, -c[L.MAX_STEER_RATE]), c[L.MAX_STEER_RATE])
    cs[L.D_U], cs[L.RATE], cs[L.T_U] = d_now, rate, t
    cs[L.F_U] = 0.5 * p[K_D] * vx * vx + 0.5 * p[M] * c[KV] * (c[L.VX_REF] - vx)
