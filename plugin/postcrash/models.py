"""The single-track models, as pure functions of state, inputs and parameters.

A model gives the body-frame accelerations (vx', vy', wz') from the body velocities, the
steering angle d (rad) and the tractive force f (N), and the parameter tuple of
``VehicleParams.as_tuple``. The planar kinematics x' = vx·cos ψ − vy·sin ψ,
y' = vx·sin ψ + vy·cos ψ, ψ' = wz are common to all models and live in ``planar``.
They are compiled with numba so that the RK4 kernel inlines them; they stay callable from
Python for tests and for scipy.
"""

from __future__ import annotations

import math

from numba import njit

from postcrash.vehicle import C_AF, C_AR, IZ, K_D, LF, LR, MU0, MU1, G, M

GENERALIZED = 0
REFERENCE_3DOF = 1
MODEL_IDS = {"generalized": GENERALIZED, "reference_3dof": REFERENCE_3DOF}


@njit(cache=True, inline="always")
def sin_cos(d):
    """sin and cos of a steering angle. The recovery law steers only inside its windows;
    skipping libm for the exact zero outside them saves a third of the kernel's time."""
    if d == 0.0:
        return 0.0, 1.0
    return math.sin(d), math.cos(d)


@njit(cache=True, inline="always")
def generalized(vx, vy, wz, d, f, p):
    """Paper eqs. 7-9 term by term as printed (DESIGN §3.1); ½ρC_dA_F is the lumped K_d."""
    m, iz, lf, lr = p[M], p[IZ], p[LF], p[LR]
    caf2, car2 = 2.0 * p[C_AF], 2.0 * p[C_AR]
    fr = (p[MU0] + p[MU1] * vx * vx) * p[G]
    sd, cd = sin_cos(d)
    inv_vx = 1.0 / vx
    vy_vx, wz_vx = vy * inv_vx, wz * inv_vx
    inv_m, inv_iz = 1.0 / m, 1.0 / iz
    # eq. 7
    dvx = (inv_m * (f * (cd + 1.0) - caf2 * d * sd + caf2 * vy_vx * sd + caf2 * lf * wz_vx * sd)
           - fr * (cd - 1.0) - p[K_D] * inv_m * vx * vx + wz * vy)
    # eq. 8
    dvy = (inv_m * (f * sd + caf2 * d * cd - caf2 * cd * vy_vx - car2 * vy_vx
                    - caf2 * lf * cd * wz_vx + car2 * lr * wz_vx)
           - fr * sd - wz * vx)
    # eq. 9
    dwz = inv_iz * (lf * caf2 * d * cd - (caf2 * lf * cd - car2 * lr) * vy_vx
                    - (caf2 * lf * lf * cd + car2 * lr * lr) * wz_vx
                    + lf * f * sd - fr * m * lf * sd)
    return dvx, dvy, dwz


@njit(cache=True, inline="always")
def reference_3dof(vx, vy, wz, d, f, p):
    """MATLAB "Vehicle Body 3DOF Single Track" with the external force f on each axle,
    linear tyres, no load transfer, no tyre lag (DESIGN §3.3)."""
    m, iz, lf, lr = p[M], p[IZ], p[LF], p[LR]
    alpha_f = math.atan2(vy + lf * wz, vx) - d
    alpha_r = math.atan2(vy - lr * wz, vx)
    fyf = -2.0 * p[C_AF] * alpha_f
    fyr = -2.0 * p[C_AR] * alpha_r
    sd, cd = sin_cos(d)
    dvx = (f * cd - fyf * sd + f - p[K_D] * vx * vx) / m + wz * vy
    dvy = (f * sd + fyf * cd + fyr) / m - wz * vx
    dwz = (lf * (fyf * cd + f * sd) - lr * fyr) / iz
    return dvx, dvy, dwz


@njit(cache=True, inline="always")
def kinematic(vx, d, f, p):
    """Kinematic single-track model about the CG, taken below ``min_speed`` (DESIGN §3.5).

    As in CommonRoad's low-speed branch the tyres do not slip, so the body velocities follow
    from vx and the steering and nothing divides by vx: returns (vx', vy, wz) with the
    algebraic vy = vx·lr·tan d / L and wz = vx·tan d / L. The longitudinal balance keeps the
    generalized model's force and friction terms; drag opposes the motion, so vx may pass
    through zero without a sign error.
    """
    wheelbase = p[LF] + p[LR]
    tan_d = math.tan(d)
    cd = math.cos(d)
    fr = (p[MU0] + p[MU1] * vx * vx) * p[G]
    dvx = f / p[M] * (cd + 1.0) - fr * (cd - 1.0) - p[K_D] / p[M] * vx * abs(vx)
    return dvx, vx * p[LR] * tan_d / wheelbase, vx * tan_d / wheelbase


@njit(cache=True, inline="always")
def planar(vx, vy, wz, sin_psi, cos_psi):
    """World-frame velocity of the CG and the yaw rate: (x', y', ψ')."""
    return vx * cos_psi - vy * sin_psi, vx * sin_psi + vy * cos_psi, wz


@njit(cache=True, inline="always")
def dynamic(model, vx, vy, wz, d, f, p):
    if model == GENERALIZED:
        return generalized(vx, vy, wz, d, f, p)
    return reference_3dof(vx, vy, wz, d, f, p)


@njit(cache=True)
def derivative(model, state, d, f, p):
    """Full state derivative of (vx, vy, wz, x, y, ψ) for a dynamic model, as a tuple."""
    vx, vy, wz, psi = state[0], state[1], state[2], state[5]
    dvx, dvy, dwz = dynamic(model, vx, vy, wz, d, f, p)
    dx, dy, dpsi = planar(vx, vy, wz, math.sin(psi), math.cos(psi))
    return dvx, dvy, dwz, dx, dy, dpsi
