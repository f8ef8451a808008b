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


@njit(cache=True, forceinline=True)
def _axle(base, diff, limit):
    """(the braking side's brake, the other's) of an axle with ``base`` on each wheel and the
    difference ``diff`` between them (0 ≤ diff ≤ limit), both within [0, limit]."""
    side = min(max(base + 0.5 * diff, diff), limit)
    return side, max(side - diff, 0.0)


@njit(cache=True, forceinline=True)
def brakes(cs, decel, mz, p):
    """Set the four wheel brakes in ``cs``: a deceleration ``decel`` (m/s², ≥ 0) shared by the
    wheels as their static loads, and the yaw moment ``mz`` (N·m, + counter-clockwise: the
    left wheels braked harder), as far as the wheels' friction allows."""
    lf, lr = p[LF], p[LR]
    weight = p[M] * p[G]
    limit_f = WHEEL_SHARE * 0.5 * p[FRICTION] * weight * lr / (lf + lr)
    limit_r = WHEEL_SHARE * 0.5 * p[FRICTION] * weight * lf / (lf + lr)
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
def hold(wz_path, heading, speed, mu_g):
    """The yaw rate that turns a sliding body back to the path's direction: the path's, less
    HOLD_GAIN times the heading error, within HOLD_BOUND·μ·g/v; or nan where the heading
    error is beyond HOLD_MAX_RAD (a car spun round: ``target`` then)."""
    if abs(heading) >= HOLD_MAX_RAD:
        return math.nan
    bound = HOLD_BOUND * mu_g / max(speed, 1.0)
    return wz_path + min(max(-HOLD_GAIN * heading, -bound), bound)
