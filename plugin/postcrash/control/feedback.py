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
curvature (read ahead at ``FEEDBACK_PREVIEW_S``), so there is no error left in a long bend.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.linalg import expm, solve_discrete_are

from postcrash import models
from postcrash.control import esc
from postcrash.control import layout as L
from postcrash.track import PKAPPA, PS, curvature_at, project, wrap
from postcrash.vehicle import (
    C_AF,
    C_AR,
    FRICTION,
    K_D,
    LF,
    LR,
    TYRE_C,
    TYRE_D,
    TYRE_K,
    TYRE_X_PEAK,
    G,
    M,
)

N_ROW = 9  # v, five gains, steady state vy, δ, e_ψ per unit curvature
ROWS, KV = L.BLOCK, L.BLOCK + 1
# The tyres' envelope (inf for linear tyres, which have none): the front and rear axles' peak
# slip, the yaw rate's bound times speed (μ·g), the errors the return to the path may act on.
ZF_PEAK, ZR_PEAK, YAW_BOUND, EY_SAT, EPSI_SAT, K_YAW, AHEAD = range(L.BLOCK + 2, L.BLOCK + 9)
# With wheel brakes (``esc``): the sideslip's share of the yaw rate aimed at (1/s).
ESC_BETA = L.BLOCK + 9
TABLE = L.BLOCK + 10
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
    """d(vy', wz')/d(vy, wz, δ) of the model at straight driving and the holding force (no
    tractive force on saturating tyres: their friction circle would take the stiffness away
    where the friction cannot hold the speed; at small slip they are linear anyway)."""
    f = 0.5 * p[K_D] * vx * vx if model < len(models.MODEL_IDS) else 0.0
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


# Slow for the road ahead: the speed is held to what lets the tyres take the curvature ahead
# with a lateral acceleration of at most LATERAL_SHARE·μ·g, braking for a curve at no more than
# PLAN_SHARE·μ·g, reaching it; looked ahead over the braking distance and ROAD_PREVIEW_S more,
# the speed followed at ROAD_GAIN while the road limits it.
LATERAL_SHARE = 0.8
PLAN_SHARE = 0.3
ROAD_PREVIEW_S = 1.0
ROAD_GAIN = 2.0  # 1/s


@njit(cache=True, forceinline=True)
def road_speed(path, i, station, speed, lateral, decel):
    """The highest speed at ``station`` (on segment i) from which braking at ``decel`` meets
    every vertex ahead at the speed its curvature allows, sqrt(lateral / |κ|); inf on a
    straight path."""
    n = path.shape[0]
    reach = station + speed * ROAD_PREVIEW_S + speed * speed / (2.0 * decel)
    best = math.inf
    j = i
    while j < n and path[j, PS] <= reach:
        k = abs(path[j, PKAPPA])
        if k > 0.0:
            best = min(best, math.sqrt(lateral / k + 2.0 * decel * max(path[j, PS] - station,
                                                                      0.0)))
        j += 1
    return best


# Saturation-aware: the position errors the controller acts on are bounded, so that it asks
# for a return to the path the friction can give, not one that drives the tyres beyond it.
E_Y_SAT_M = 3.0
E_PSI_SAT_RAD = 0.2
YAW_GAIN = 0.25  # s: the front slip asked per unit yaw-rate error, times C·lf / Iz
PREDICT_S = 0.5  # s: how far ahead the front slip is aimed while the rear slides
# With wheel brakes on saturating tyres, a car sliding off its path (the velocity across it
# beyond SLIDE_MPS, away from it or within SLIDE_EY_M of it) or spinning on it (its tyres
# beyond their envelope and its yaw rate more than SPIN_RAD_S off the path's), with a
# sideslip beyond SLIDE_BETA_RAD and the CG faster than SLIDE_MIN_SPEED_MPS, has its wheels'
# forces set by esc.against: against the slide, if it slides, and for the yaw moment asked.
# That moment is ESC's where the yaw would stop within CATCH_RAD of the path's heading at
# CATCH_ALPHA (or, on a car spinning on its path and turning away from the path's heading,
# within STOP_RAD of it); else it only slows the spin to stop at the path's heading when it
# next comes round, at NEXT_ALPHA (esc.next_pass). Measured on the 2000 side impacts of
# side_impacts.toml: within a lane 48.7 -> 78.9 % (the slide alone) -> 84.0 % (the spin too),
# median peak deviation 3.31 -> 1.42 -> 1.30 m, recovered 99.1 -> 98.6 -> 99.5 %.
# A car moving off its path faster than AWAY_MPS across it is handled as sliding off whatever
# its sideslip: a body the impact has turned with its velocity, away from the path, gripping,
# takes that velocity back sooner braked against it as well as steered (within a lane
# 84.0 -> 85.4 % at any AWAY_MPS from 0.5 to 2 m/s; without the sideslip test at all, the
# brakes fight the steering on a mild impact in a bend, u-turn-v0's, and it is not recovered).
SLIDE_MPS = 0.2
SLIDE_EY_M = 0.1
SLIDE_BETA_RAD = 0.05
SLIDE_MIN_SPEED_MPS = 2.0
SPIN_RAD_S = 1.0
CATCH_RAD = 0.3
CATCH_ALPHA = 4.0  # rad/s²
STOP_RAD = 2.0
NEXT_ALPHA = 3.0  # rad/s²
AWAY_MPS = 2.0


def envelope(model: int, p: tuple) -> tuple[float, float]:
    """The front and rear axles' peak slip (z, as the model's slip enters its tyre) at static
    load and no tractive force; infinite for linear tyres."""
    tyres = model // len(models.MODEL_IDS)
    if tyres == models.LINEAR:
        return math.inf, math.inf
    lf, lr = p[LF], p[LR]
    weight = p[M] * p[G]
    if tyres == models.FIALA:
        loads = (weight * lr / (lf + lr), weight * lf / (lf + lr))
        return tuple(3.0 * p[FRICTION] * fz / (2.0 * c) for fz, c in
                     zip(loads, (p[C_AF], p[C_AR]), strict=True))
    alpha = p[TYRE_X_PEAK] * p[TYRE_C] * p[TYRE_D] * p[FRICTION] / abs(p[TYRE_K])
    return alpha, alpha


def block(c: np.ndarray, model: int, p: tuple, period_s: float) -> None:
    """Write the gain table designed on ``model`` with the vehicle ``p`` into the record, and
    the tyres' envelope."""
    table = _table(model, tuple(float(v) for v in p), float(period_s))
    c[ROWS], c[KV] = len(table), SPEED_GAIN
    c[TABLE: TABLE + table.size] = table.ravel()
    c[ZF_PEAK], c[ZR_PEAK] = envelope(model, p)
    saturating = math.isfinite(c[ZF_PEAK])
    c[YAW_BOUND] = p[FRICTION] * p[G] if saturating else math.inf
    c[EY_SAT] = E_Y_SAT_M if saturating else math.inf
    c[EPSI_SAT] = E_PSI_SAT_RAD if saturating else math.inf
    c[K_YAW], c[AHEAD] = YAW_GAIN, PREDICT_S
    c[ESC_BETA] = esc.BETA_GAIN


@njit(cache=True, forceinline=True)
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


@njit(cache=True, forceinline=True)
def _asked(c, speed, d, wz_path):
    """The yaw rate the steering d asks at this speed: the steady state's (the model's own,
    its understeer included, from the table), within the friction's μ·g/v; as production ESC
    takes its reference from the steering wheel. The path's where the speed is nought.

    (With the path's yaw rate as its target, ESC fought the steering wherever the car was far
    off the path's heading, and held back its tractive force: a car that had spun round and
    was turning back crept along at walking pace to the end of the run. Measured on
    side_impacts.toml's feedback: recovered 99.6 -> 99.95 %, the eight runs that ended so; on
    controllers.toml's linear tyres the median peak deviation 0.925 -> 0.923 m.)
    """
    if speed <= 0.0:
        return wz_path
    per_kappa = _row(c, speed, 7)
    if per_kappa == 0.0:
        return wz_path
    bound = c[YAW_BOUND] / speed
    return min(max(speed * d / per_kappa, -bound), bound)


@njit(cache=True, forceinline=True)
def update(c, cs, t, h, vx, vy, wz, x, y, psi, p, path):
    """New steering rate and force from the state; the steering ramps from where it is."""
    i, e_y, theta, station = project(path, x, y, cs[L.PATH_I])
    cs[L.PATH_I] = i
    e_y_raw = e_y
    e_psi = wrap(psi - theta)
    heading = e_psi
    speed = max(vx, 0.0)
    kappa = curvature_at(path, station + speed * c[L.PREVIEW_S])
    d_now = cs[L.D_U] + cs[L.RATE] * (t - cs[L.T_U])
    e_y = min(max(e_y, -c[EY_SAT]), c[EY_SAT])
    e_psi = min(max(e_psi - _row(c, speed, 8) * kappa, -c[EPSI_SAT]), c[EPSI_SAT])
    wz_path = kappa * speed
    u = -(_row(c, speed, 1) * e_y
          + _row(c, speed, 2) * e_psi
          + _row(c, speed, 3) * (vy - _row(c, speed, 6) * kappa)
          + _row(c, speed, 4) * (wz - wz_path)
          + _row(c, speed, 5) * (d_now - _row(c, speed, 7) * kappa))
    period = c[L.UPDATE_STEPS] * h
    target = d_now + u * period
    sliding = False
    # With wheel brakes, a sliding car's yaw rate is aimed back to the path's heading (esc.hold).
    wz_hold = math.nan
    if c[L.WHEEL_BRAKES] != 0.0:
        wz_hold = esc.hold(wz_path, wz, heading, speed, c[YAW_BOUND], esc.yaw_capacity(p))
    if c[ZF_PEAK] < math.inf and speed > 0.0:
        # The tyres' envelope (Beal & Gerdes' stable handling envelope, on the front axle):
        # while the rear slides or the yaw rate is beyond what the friction holds, the front
        # axle's force damps the yaw rate; and the front slip stays within its peak, where
        # steering more only scrubs.
        zr = (vy - p[LR] * wz) / speed
        # While the rear slides, the friction brakes vy at about μ·g; the steering, limited in
        # rate, aims where the front's slip will be when it gets there, not where it is.
        if abs(zr) > c[ZR_PEAK]:
            decay = min(abs(vy), c[YAW_BOUND] * c[AHEAD])
            vy_ahead = vy - decay if vy > 0.0 else vy + decay
        else:
            vy_ahead = vy
        zf_kin = (vy_ahead + p[LF] * wz) / speed
        yaw_error = wz - wz_path
        if abs(zr) > c[ZR_PEAK] or abs(yaw_error) > c[YAW_BOUND] / speed:
            # Sliding by the path's yaw rate, not the hold's (a car returning to a path far
            # off, its heading turned toward it, is not sliding).
            sliding = True
            if not math.isnan(wz_hold):
                yaw_error = wz - wz_hold
            zf = min(max(c[K_YAW] * yaw_error * speed, -c[ZF_PEAK]), c[ZF_PEAK])
            target = zf_kin - zf
        target = min(max(target, zf_kin - c[ZF_PEAK]), zf_kin + c[ZF_PEAK])
    limit = c[L.MAX_STEER]
    target = min(max(target, -limit), limit)
    rate = min(max((target - d_now) / period, -c[L.MAX_STEER_RATE]), c[L.MAX_STEER_RATE])
    cs[L.D_U], cs[L.RATE], cs[L.T_U] = d_now, rate, t
    mu_g = p[FRICTION] * p[G]
    limit = road_speed(path, i, station, speed, LATERAL_SHARE * mu_g, PLAN_SHARE * mu_g)
    hold = 0.5 * p[K_D] * vx * vx
    if c[L.ROLLING] != 0.0:
        hold -= 0.5 * models.rolling_resistance(max(vx, 0.0), p[M] * p[G], p)
    if limit < c[L.VX_REF] and vx > limit:  # the road ahead asks to slow down
        cs[L.F_U] = hold + 0.5 * p[M] * max(ROAD_GAIN * (limit - vx), -PLAN_SHARE * mu_g)
    elif limit < c[L.VX_REF]:
        cs[L.F_U] = hold + 0.5 * p[M] * c[KV] * (limit - vx)
    else:
        cs[L.F_U] = hold + 0.5 * p[M] * c[KV] * (c[L.VX_REF] - vx)
    if c[L.WHEEL_BRAKES] != 0.0:
        # ESC (DESIGN §3.10): while the car slides, the yaw rate that turns it back to the
        # path's heading (esc.hold), the tractive force kept; otherwise the yaw rate the path
        # asks for (but a spin's part that turns the body toward its velocity), no tractive
        # force against the brakes; by braking single wheels where the steering alone does
        # not hold it. (Braking all four while unstable, as the multi-collision brake does,
        # measured worse: 55-67 % recovered against 90 % on 200 side impacts, the same peak
        # deviation.)
        holding = sliding and not math.isnan(wz_hold)
        if holding:
            wz_target = wz_hold
        else:
            wz_target = esc.target(wz, _asked(c, speed, d_now, wz_path),
                                   c[ESC_BETA] * math.atan2(vy, abs(vx)))
        mz = esc.moment(wz, wz_target, p)
        # (Linear tyres know no friction circle to turn: none of this.)
        sin_h, cos_h, across = 0.0, 0.0, 0.0
        if c[ZF_PEAK] < math.inf:
            sin_h, cos_h = math.sin(heading), math.cos(heading)
            across = vx * sin_h + vy * cos_h  # the velocity along the path's normal
        rel = wz - wz_path
        off = (abs(across) > SLIDE_MPS
               and (across * e_y_raw >= 0.0 or abs(e_y_raw) < SLIDE_EY_M))
        spin = sliding and abs(rel) > SPIN_RAD_S  # (sliding: saturating tyres only)
        away = abs(across) > AWAY_MPS and across * e_y_raw >= 0.0
        if ((off or spin)
                and (abs(math.atan2(vy, vx)) > SLIDE_BETA_RAD or away)
                and math.hypot(vx, vy) > SLIDE_MIN_SPEED_MPS):
            # Sliding off the path: every wheel's force against the slide; spinning, the yaw
            # moment (esc.against). Where the yaw would stop at CATCH_ALPHA:
            stop = abs(heading + rel * abs(rel) / (2.0 * CATCH_ALPHA))
            catch = stop < CATCH_RAD or (not off and rel * heading >= 0.0 and stop < STOP_RAD)
            if catch:
                yaw = mz / esc.one_side(p)
            else:
                yaw = esc.next_pass(rel, heading, NEXT_ALPHA, p)
            side = (-1.0 if across > 0.0 else 1.0) if off else 0.0
            # ESC's moment against a slide as the brakes make it; a spin's on the tyres'
            # lateral forces' arms as well.
            cs[L.F_U] = esc.against(cs, side * sin_h, side * cos_h, yaw, vx, vy, wz, d_now,
                                    p, not (catch and off))
        else:
            esc.brakes(cs, 0.0, mz, p)
            if mz != 0.0 and not holding:
                cs[L.F_U] = min(cs[L.F_U], hold)
