"""The single-track models of ``models.py`` in CasADi symbolics, for the optimal-control oracle
(DESIGN §3.11): the same equations term by term, so that the oracle's optimum is one of the
scenario's own model and tyres.

``body_rates`` mirrors ``models.dynamic`` (the paper's eqs. 7-9, the 3DOF model, the balance
with Fiala or Pacejka axle forces on the contact patches' slips) and adds §3.10's wheel brakes
(four braking forces, each wheel's own friction circle, the yaw moment of their split); with
the brakes at zero it is the kernel's right-hand side. ``smooth_mps`` > 0 smooths the two
pieces that are not differentiable where a car spins, |u| of a patch moving along its wheel
(sqrt(u² + s²)) and |vx| of the drag (the same), for a smooth NLP; at 0 they are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from postcrash.models import _BRAKE_FADE_MPS, FIALA, LINEAR, PACEJKA, TYRE_IDS
from postcrash.vehicle import (
    C_AF,
    C_AR,
    FRICTION,
    IZ,
    K_D,
    LF,
    LR,
    MU0,
    MU1,
    TYRE_C,
    TYRE_D,
    TYRE_E,
    TYRE_K,
    G,
    M,
    VehicleParams,
)

# A wheel's longitudinal force stays within this share of its friction circle, so that the
# saturating tyres keep a lateral capacity to divide by.
CIRCLE_MARGIN = 0.98
# The NLP's smoothing of |u| (m/s): far below any speed the dynamic model holds at (§3.5).
SMOOTH_MPS = 0.05
_CIRCLE_FLOOR = 0.01  # smoothed: the least share of a friction circle left to the lateral force


def _abs(u, smooth_mps: float):
    return ca.fabs(u) if smooth_mps == 0.0 else ca.sqrt(u * u + smooth_mps * smooth_mps)


def braking(f, u, fade: bool = True):
    """``models.braking``: a brake (f < 0) fades in below 0.5 m/s of the wheel's speed u and
    opposes a wheel moving backwards. ``fade=False``: f as asked, always (the oracle's NLP:
    the fade flips a brake's direction as a spinning car's wheel passes through u = 0, and
    IPOPT does not converge across it, exact or smoothed; measured on a side impact at
    wz0 = 4.4 rad/s: 500 iterations without converging, 104 to converge without it)."""
    if not fade:
        return f
    x = ca.fmin(ca.fmax(u / _BRAKE_FADE_MPS, -1.0), 1.0)
    return ca.if_else(ca.logic_or(f >= 0.0, u >= _BRAKE_FADE_MPS), f, f * x)


def fiala(z, c, peak):
    """``models.fiala``'s lateral force from the slip z, the axle's stiffness c and what the
    friction circle leaves, Fpeak: −3·Fpeak·(q − |q|·q + q³/3) with q = C·z/(3·Fpeak) clamped
    to [−1, 1], which is −C·z·(1 − |q| + q²/3) below the sliding slip and −Fpeak·sign(z)
    beyond it (continuously differentiable: its slope (1 − |q|)² vanishes at |q| = 1)."""
    q = ca.fmin(ca.fmax(c * z / (3.0 * peak), -1.0), 1.0)
    return -3.0 * peak * (q - ca.fabs(q) * q + q * q * q / 3.0)


def pacejka(alpha, fz, peak, p):
    """``models.pacejka``'s lateral Magic Formula, its peak D what the friction circle
    leaves and its stiffness K·Fz kept."""
    b_y = p[TYRE_K] * fz / (p[TYRE_C] * peak)
    x = b_y * alpha
    return peak * ca.sin(p[TYRE_C] * ca.atan(x - p[TYRE_E] * (x - ca.atan(x))))


def _axle(tyres, slip_v, slip_u, fz, c, fx_wheels, p, smooth_mps):
    """(Fx, Fy) of an axle: its two wheels' longitudinal forces (each within its own
    friction circle, half the axle's load, §3.10), and the lateral force of what the circles
    leave (their sum: §3.6's Fpeak when both wheels pull alike)."""
    mu = p[FRICTION]
    scale = p[TYRE_D] if tyres == PACEJKA else 1.0
    limit = scale * mu * fz / 2.0  # a wheel's
    fx = [ca.fmin(ca.fmax(f, -limit), limit) for f in fx_wheels]
    # Smoothed, the circle's floor keeps an iterate beyond it finite (a feasible one is
    # inside: the oracle holds every wheel within CIRCLE_MARGIN of its circle).
    floor = 0.0 if smooth_mps == 0.0 else (_CIRCLE_FLOOR * limit) ** 2
    peak = sum(ca.sqrt(ca.fmax(limit * limit - f * f, floor)) for f in fx)
    u = _abs(slip_u, smooth_mps)
    if tyres == FIALA:
        fy = fiala(slip_v / u, c, peak)
    else:
        fy = pacejka(ca.atan2(slip_v, u), fz, peak, p)
    return fx[0] + fx[1], fy


def body_rates(model: str, tyres: str, vx, vy, wz, d, f, p, brakes=None, track_m: float = 1.5,
               smooth_mps: float = 0.0, fade: bool = True):
    """(vx', vy', wz') of body ``model`` on ``tyres`` at steering d (rad) and tractive force f
    (N, each axle's), as ``models.dynamic`` gives them; ``brakes`` (B_fl, B_fr, B_rl, B_rr, N,
    each ≥ 0) add §3.10's braking forces and their yaw moment. ``p``: ``VehicleParams.as_tuple``;
    ``fade``: ``braking``'s.
    """
    reference = model == "reference_3dof"
    tyre = TYRE_IDS[tyres]
    m, iz, lf, lr = p[M], p[IZ], p[LF], p[LR]
    b = brakes if brakes is not None else (0.0, 0.0, 0.0, 0.0)
    sd, cd = ca.sin(d), ca.cos(d)
    if tyre == LINEAR:
        if reference:  # §3.3: −C·α with α from atan2
            zf, zr = ca.atan2(vy + lf * wz, vx) - d, ca.atan2(vy - lr * wz, vx)
        else:  # §3.6: eqs. 7-9 are this balance with z = (vy ± l·wz)/vx
            zf, zr = (vy + lf * wz) / vx - d, (vy - lr * wz) / vx
        fxf, fyf = f - b[0] - b[1], -2.0 * p[C_AF] * zf
        fxr, fyr = f - b[2] - b[3], -2.0 * p[C_AR] * zr
        drag = p[K_D] * vx * vx  # the linear models hold at vx ≥ min_speed > 0 alone
    else:
        wheelbase = lf + lr
        weight = m * p[G]
        fzf, fzr = weight * lr / wheelbase, weight * lf / wheelbase
        vf, vr = vy + lf * wz, vy - lr * wz
        uf_w, vf_w = vx * cd + vf * sd, vf * cd - vx * sd  # the front patch in its wheel's frame
        if brakes is None:
            ff, fr = braking(f, uf_w, fade), braking(f, vx, fade)
            front, rear = [ff / 2.0, ff / 2.0], [fr / 2.0, fr / 2.0]
        else:
            front = [braking(f / 2.0 - b[i], uf_w, fade) for i in (0, 1)]
            rear = [braking(f / 2.0 - b[i], vx, fade) for i in (2, 3)]
        fxf, fyf = _axle(tyre, vf_w, uf_w, fzf, 2.0 * p[C_AF], front, p, smooth_mps)
        fxr, fyr = _axle(tyre, vr, vx, fzr, 2.0 * p[C_AR], rear, p, smooth_mps)
        if not reference:
            # ``models.rolling_resistance``, outside the friction circle; faded always (its
            # fade is continuous and the force small beside a brake's).
            fxf = fxf + braking(-(p[MU0] + p[MU1] * uf_w * uf_w) * fzf, uf_w)
            fxr = fxr + braking(-(p[MU0] + p[MU1] * vx * vx) * fzr, vx)
        drag = p[K_D] * vx * _abs(vx, smooth_mps)
    # The paper's rolling term, on its linear tyres only (§3.6).
    rolling = 0.0 if reference or tyre != LINEAR else m * (p[MU0] + p[MU1] * vx * vx) * p[G]
    dvx = (fxf * cd + fxr - fyf * sd - rolling * (cd - 1.0) - drag) / m + wz * vy
    dvy = (fxf * sd + fyf * cd + fyr - rolling * sd) / m - wz * vx
    dwz = (lf * fyf * cd - lr * fyr + lf * fxf * sd - rolling * lf * sd) / iz
    if brakes is not None:
        # §3.10: braking the left wheels yaws the car left.
        dwz = dwz + track_m / 2.0 * ((b[0] - b[1]) * cd + (b[2] - b[3])) / iz
    return dvx, dvy, dwz


def frenet_rates(vx, vy, wz, e_y, e_psi, kappa=0.0):
    """(s', e_y', e_ψ') of the CG on a path of curvature κ (the model backend's path Y = 0:
    κ = 0, s = x, e_y = y, e_ψ = ψ)."""
    s_dot = (vx * ca.cos(e_psi) - vy * ca.sin(e_psi)) / (1.0 - kappa * e_y)
    return s_dot, vx * ca.sin(e_psi) + vy * ca.cos(e_psi), wz - kappa * s_dot


@dataclass(frozen=True)
class Limits:
    """What the oracle or a planner may command: the scenario's actuators (DESIGN §3.6,
    §3.10)."""

    max_steer_rad: float
    max_steer_rate_rad_s: float
    min_force_n: float  # each axle's tractive force F (below 0: braking)
    max_force_n: float
    wheel_brake_n: tuple[float, float] | None  # (a front wheel's, a rear wheel's); None: off
    max_brake_n: float  # each axle's two wheel brakes together (DESIGN §3.10, read per axle)
    min_speed_mps: float  # the dynamic model's domain (§3.5)


def axle_loads(p) -> tuple[float, float]:
    """(front, rear) static axle loads (N) of parameters ``p`` (``VehicleParams.as_tuple``)."""
    weight = p[M] * p[G]
    return weight * p[LR] / (p[LF] + p[LR]), weight * p[LF] / (p[LF] + p[LR])


def actuator_limits(v: VehicleParams, tyres: str, max_steer_rad: float,
                    max_steer_rate_rad_s: float, wheel_brakes: bool,
                    min_speed_mps: float) -> Limits:
    """The steering within the vehicle's limits and the controller's own (the paper's vehicle
    has none, and its linear tyres would let an unbounded steering hold any path); each axle's
    force within the vehicle's limits and, where it has none, the friction of the
    lighter-loaded axle (what a tyre can pass); each wheel's brake within its circle."""
    fzf, fzr = axle_loads(v.as_tuple())
    grip = (v.tyre_d if tyres == "pacejka" else 1.0) * v.friction
    axle = CIRCLE_MARGIN * grip * min(fzf, fzr)
    wheel = (CIRCLE_MARGIN * grip * fzf / 2.0, CIRCLE_MARGIN * grip * fzr / 2.0) \
        if wheel_brakes else None
    return Limits(
        max_steer_rad=min(max_steer_rad, v.max_steer_rad or math.inf),
        max_steer_rate_rad_s=min(max_steer_rate_rad_s, v.max_steer_rate_rad_s or math.inf),
        min_force_n=-min(v.max_brake_n or math.inf, axle),
        max_force_n=min(v.max_force_n or math.inf, axle),
        wheel_brake_n=wheel, max_brake_n=v.max_brake_n or math.inf,
        min_speed_mps=min_speed_mps)
