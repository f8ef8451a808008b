"""Electronic stability control: a yaw moment from braking single wheels (DESIGN §3.10), for
the kinds that brake the wheels (``feedback``, ``brake``).

A yaw-rate error beyond what the tyres' lateral forces can correct asks for a corrective yaw
moment Mz = −K·Iz·(wz − wz_target); the moment is made by braking one side harder than the
other, the front axle first (a braked rear wheel loses the lateral grip that holds the car),
each wheel within a share of its own friction circle, so that what is left of it still
corners; each axle's two brakes together within the vehicle's ``max_brake_n``.
"""

from __future__ import annotations

import math

from numba import njit

from postcrash.control import layout as L
from postcrash.vehicle import FRICTION, IZ, LF, LR, MAX_BRAKE, TRACK, G, M

# A wheel brakes with up to this share of its friction circle. All of it: measured on 200 side
# impacts of side_impacts.toml, 0.8 (what is left, 0.6 of the circle, for the lateral force)
# recovered 87-89 % against 94.5 % with the whole circle; the peak deviation is the same.
WHEEL_SHARE = 1.0
GAIN = 4.0  # 1/s: the yaw-rate error's decay the moment asks for (limited by the brakes)
BETA_GAIN = 2.0  # 1/s: the yaw rate aimed at per radian of sideslip
DEADBAND_RAD_S = 0.05  # rad/s: a yaw-rate error the steering corrects alone
# While the car slides (``feedback``'s envelope), the yaw rate aimed at turns the body back to
# the path's direction at HOLD_GAIN per radian of heading error, up to HOLD_BOUND times the
# yaw rate the friction holds (μ·g/v), while the heading error is within HOLD_MAX_RAD. A body
# turned past its course pushes the car further off: its tyres' forces point away from the
# path. Measured on 200 side impacts of side_impacts.toml (feedback, wheel brakes): within
# 3.2 m 39.0 % → 48.0 %, median peak deviation 4.40 → 3.30 m, recovered 97.5 → 98.0 %.
HOLD_GAIN = 3.0  # 1/s
HOLD_BOUND = 3.0
HOLD_MAX_RAD = 0.5 * math.pi
# A spin coming round toward the path's heading is slowed so that it stops there, at the yaw
# deceleration braking one side's wheels gives at SPIN_SHARE of their friction (``hold``).
SPIN_SHARE = 0.7
# While the car slides off its path (``against``), the share of a wheel's aim given to a yaw
# moment ESC asks for, per unit of the moment one side's brakes make. Measured (feedback):
# side_impacts.toml (2000, Fiala) within a lane 79.3 % at 0.5, 78.9 % at 1, 78.1 % at 3;
# pacejka_controllers.toml (300, the BMW on the Magic Formula, whose force falls past its
# peak) recovered 95.3 % at 0.5, 100 % from 1 on.
AGAINST_YAW = 1.0


@njit(cache=True, forceinline=True)
def _axle(base, diff, limit):
    """(the braking side's brake, the other's) of an axle with ``base`` on each wheel and the
    difference ``diff`` between them (0 ≤ diff ≤ limit), both within [0, limit]."""
    side = min(max(base + 0.5 * diff, diff), limit)
    return side, max(side - diff, 0.0)


@njit(cache=True, forceinline=True)
def circles(p):
    """A front and a rear wheel's friction circle (N): μ times half its axle's static load."""
    lf, lr = p[LF], p[LR]
    weight = p[M] * p[G]
    return (0.5 * p[FRICTION] * weight * lr / (lf + lr),
            0.5 * p[FRICTION] * weight * lf / (lf + lr))


@njit(cache=True, forceinline=True)
def one_side(p):
    """The yaw moment (N·m) of one side's wheels braked with their whole friction circles."""
    return 0.5 * p[FRICTION] * p[G] * p[M] * 0.5 * p[TRACK]


@njit(cache=True, forceinline=True)
def brakes(cs, decel, mz, p):
    """Set the four wheel brakes in ``cs``: a deceleration ``decel`` (m/s², ≥ 0) shared by the
    wheels as their static loads, and the yaw moment ``mz`` (N·m, + counter-clockwise: the
    left wheels braked harder), as far as the wheels' friction allows.

    The moment's side assumes wheels rolling forwards: a wheel rolling backwards is pushed
    forwards by its brake, so where the body moves backwards the moment made is the opposite
    of ``mz``. ``feedback`` makes a spin's moments with ``against`` (which takes each wheel's
    rolling direction and slip as they are); what comes here is ESC's correction of a car not
    spinning (its tyres within their envelope, or its yaw rate within ``feedback.SPIN_RAD_S``
    of the path's), and the ``brake`` kind's."""
    lf, lr = p[LF], p[LR]
    weight = p[M] * p[G]
    circle_f, circle_r = circles(p)
    limit_f, limit_r = WHEEL_SHARE * circle_f, WHEEL_SHARE * circle_r
    axle_max = 0.5 * p[MAX_BRAKE]  # a wheel's share of its axle's limit (inf: none)
    limit_f, limit_r = min(limit_f, axle_max), min(limit_r, axle_max)
    share = decel / p[G]  # of each wheel's load
    base_f = min(share * 0.5 * weight * lr / (lf + lr), limit_f)
    base_r = min(share * 0.5 * weight * lf / (lf + lr), limit_r)
    need = abs(mz) / (0.5 * p[TRACK])
    diff_f = min(need, limit_f)
    diff_r = min(need - diff_f, limit_r)
    side_f, other_f = _axle(base_f, diff_f, limit_f)
    side_r, other_r = _axle(base_r, diff_r, limit_r)
    if mz >= 0.0:
        cs[L.B_FL], cs[L.B_FR], cs[L.B_RL], cs[L.B_RR] = side_f, other_f, side_r, other_r
    else:
        cs[L.B_FL], cs[L.B_FR], cs[L.B_RL], cs[L.B_RR] = other_f, side_f, other_r, side_r


@njit(cache=True, forceinline=True)
def moment(wz, wz_target, p):
    """The corrective yaw moment for a yaw rate wz against its target: none within
    DEADBAND_RAD_S of it (the steering's), beyond it −K·Iz times the error outside it."""
    error = wz - wz_target
    if abs(error) <= DEADBAND_RAD_S:
        return 0.0
    return -GAIN * p[IZ] * (error - math.copysign(DEADBAND_RAD_S, error))


@njit(cache=True, forceinline=True)
def target(wz, wz_path, align):
    """The yaw rate ESC aims at: the path's, but it leaves a spin the part of it, up to
    ``align`` (the yaw rate that would turn the body toward its velocity), that turns the
    body toward where it is going; it never starts a rotation (a car sliding sideways
    without one slides, its tyres' friction all against the slide)."""
    error = wz - wz_path
    if align * error <= 0.0:
        return wz_path
    return wz_path + (align if abs(align) < abs(error) else error)


@njit(cache=True, forceinline=True)
def hold(wz_path, wz, heading, speed, mu_g, alpha):
    """The yaw rate that turns a sliding body back to the path's direction: the path's, less
    HOLD_GAIN times the heading error, within HOLD_BOUND·μ·g/v, and no faster than a yaw
    deceleration ``alpha`` stops at the path's heading; a spin coming round toward it is
    slowed so that it stops there; nan where the heading error is beyond HOLD_MAX_RAD and the
    spin turns away from it (``target`` then)."""
    rel = wz - wz_path
    approach = abs(rel) if rel * heading < 0.0 else 0.0
    profile = min(HOLD_GAIN * abs(heading), math.sqrt(2.0 * alpha * abs(heading)))
    if abs(heading) >= HOLD_MAX_RAD:
        if approach == 0.0:
            return math.nan
        return wz_path - math.copysign(min(profile, approach), heading)
    bound = HOLD_BOUND * mu_g / max(speed, 1.0)
    return wz_path - math.copysign(min(profile, max(bound, approach)), heading)


@njit(cache=True, forceinline=True)
def yaw_capacity(p):
    """The yaw deceleration (rad/s²) braking one side's wheels at SPIN_SHARE of their friction
    gives."""
    return SPIN_SHARE * one_side(p) / p[IZ]


@njit(cache=True, forceinline=True)
def next_pass(rel, heading, alpha, p):
    """The yaw (``against``'s, per unit of one side's braking moment) that slows a spin
    beyond catching so that it stops at the path's heading when it next comes round: the
    yaw rate relative to the path's, ``rel``, held within sqrt(2·alpha·φ), φ the turn to go
    to that heading (|heading| if the spin turns toward it, 2π − |heading| if away); at
    GAIN per rad/s beyond it, as ``moment``; 0 within it (the spin turns on)."""
    ahead = abs(heading) if rel * heading < 0.0 else 2.0 * math.pi - abs(heading)
    excess = abs(rel) - math.sqrt(2.0 * alpha * ahead)
    if excess <= 0.0:
        return 0.0
    return -math.copysign(GAIN * p[IZ] * excess, rel) / one_side(p)


@njit(cache=True, forceinline=True)
def _aim(a, b, side, limit, u):
    """A wheel's longitudinal force (N, + forward along it) that turns its force most toward
    the direction (a, b) in its own frame: its lateral force, of sign ``side`` (its slip's),
    takes what its friction circle ``limit`` leaves (DESIGN §3.10), so that its force can point
    anywhere on the half circle on that side. The whole circle along (a, b) where that lies on
    it; else the longitudinal end nearest. A wheel rolling backwards (u < 0) has only forward
    forces: its brake opposes its motion."""
    norm = math.hypot(a, b)
    if norm == 0.0:
        return 0.0
    if b * side >= 0.0:
        x = limit * a / norm
    else:
        x = math.copysign(limit, a)
    return max(x, 0.0) if u < 0.0 else x


@njit(cache=True, forceinline=True)
def against(cs, n_x, n_y, yaw, vx, vy, wz, d, p, arms):
    """Set the four brakes in ``cs`` and return the tractive force (each axle's) that turn
    every wheel's force toward the body-frame unit direction (n_x, n_y), against a slide off
    the path: each wheel's whole friction circle along it where its slip's lateral force
    allows (``_aim``). ``yaw`` (−1 to 1, + counter-clockwise) tilts each side's aim by
    AGAINST_YAW·yaw backwards on the left, forwards on the right: a yaw moment besides; with
    ``arms``, along each wheel's own direction of moment about the CG, (−r_y, r_x)/|r|, so
    that the lateral forces' arms (lf, lr) turn the car as well as the track's. (n_x, n_y) =
    (0, 0): the yaw moment alone.

    Measured, feedback on side_impacts.toml (2000, Fiala): a spin's moment with the arms
    within a lane 80.1 -> 84.0 %; ESC's moment against a slide with them too, 84.4 %, but
    pacejka_controllers.toml's feedback 100 -> 98.7 % recovered (the BMW on the Magic Formula
    is spun by the stronger moment), so a slide's ESC moment keeps the track's alone.

    A saturated tyre's force is the friction circle's, whichever way the brake turns it: what
    a brake on a sliding wheel chooses is its force's direction. With every wheel's force
    along the path's normal the car slides toward its path at μ·g, the least lateral
    deviation the friction allows (vy0²/2μg), where ESC's yaw control would spend it turning
    the body, and a car spun beyond catching keeps its rotation (the forces along one
    direction, in proportion to the axles' loads, have no moment about the CG).

    The wheels' longitudinal forces are made as the kernel takes them: half the axle's
    tractive force less each wheel's brake; the tractive force is the largest a forward-rolling
    wheel asks, each brake within its wheel's share of the friction and of ``max_brake_n``.
    """
    lf, lr = p[LF], p[LR]
    lim_f, lim_r = circles(p)
    sd, cd = math.sin(d), math.cos(d)
    half = 0.5 * p[TRACK]
    vf = vy + lf * wz
    uf, vf_w = vx * cd + vf * sd, vf * cd - vx * sd  # the front patch in its wheel's frame
    vr = vy - lr * wz
    side_f = -1.0 if vf_w > 0.0 else 1.0
    side_r = -1.0 if vr > 0.0 else 1.0
    u = (uf - wz * half * cd, uf + wz * half * cd, vx - wz * half, vx + wz * half)
    k = AGAINST_YAW * min(max(yaw, -1.0), 1.0)
    # Each wheel's tilt for the moment, in the body frame: FL, FR, RL, RR.
    if arms:
        rf, rr = math.hypot(lf, half), math.hypot(lr, half)
        tx = (-half / rf, half / rf, -half / rr, half / rr)
        ty = (lf / rf, lf / rf, -lr / rr, -lr / rr)
    else:
        tx = (-1.0, 1.0, -1.0, 1.0)
        ty = (0.0, 0.0, 0.0, 0.0)
    x = [0.0, 0.0, 0.0, 0.0]
    for w in range(4):
        a, b = n_x + k * tx[w], n_y + k * ty[w]
        if w < 2:  # the direction in the front wheels' frame
            x[w] = _aim(a * cd + b * sd, -a * sd + b * cd, side_f, lim_f, u[w])
        else:
            x[w] = _aim(a, b, side_r, lim_r, u[w])
    half_f = 0.0
    for w in range(4):
        if u[w] >= 0.0:
            half_f = max(half_f, x[w])
    axle_max = 0.5 * p[MAX_BRAKE]
    limit_f, limit_r = min(lim_f, axle_max), min(lim_r, axle_max)
    b = [0.0, 0.0, 0.0, 0.0]
    for w in range(4):
        # forward rolling: 0.5·F − B = x; backwards, a brake beyond 0.5·F pushes forward.
        want = half_f - x[w] if u[w] >= 0.0 else half_f + x[w]
        b[w] = min(max(want, 0.0), limit_f if w < 2 else limit_r)
    cs[L.B_FL], cs[L.B_FR], cs[L.B_RL], cs[L.B_RR] = b[0], b[1], b[2], b[3]
    return 2.0 * half_f
