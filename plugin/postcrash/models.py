# Over 500 lines: every model side by side, term by term, for numba to inline.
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

from numba import njit, types
from numba.extending import overload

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
    TRACK,
    TYRE_C,
    TYRE_D,
    TYRE_E,
    TYRE_K,
    TYRE_X_PEAK,
    G,
    M,
)

GENERALIZED = 0
REFERENCE_3DOF = 1
MODEL_IDS = {"generalized": GENERALIZED, "reference_3dof": REFERENCE_3DOF}
LINEAR, FIALA, PACEJKA = range(3)
TYRE_IDS = {"linear": LINEAR, "fiala": FIALA, "pacejka": PACEJKA}
_BODIES = len(MODEL_IDS)
_BRAKE_FADE_MPS = 0.5  # m/s: below this wheel speed a brake fades in proportion (``braking``)


def model_id(name: str, tyres: str = "linear") -> int:
    """The kernels' model number: the body model and its tyres (linear: the paper's models,
    the numbers of MODEL_IDS)."""
    return MODEL_IDS[name] + _BODIES * TYRE_IDS[tyres]


@njit(cache=True, forceinline=True)
def sin_cos(d):
    """sin and cos of a steering angle. The recovery law steers only inside its windows;
    skipping libm for the exact zero outside them saves a third of the kernel's time."""
    if d == 0.0:
        return 0.0, 1.0
    return math.sin(d), math.cos(d)


@njit(cache=True, forceinline=True)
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


@njit(cache=True, forceinline=True)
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


@njit(cache=True, forceinline=True)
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


@njit(cache=True, forceinline=True)
def planar(vx, vy, wz, sin_psi, cos_psi):
    """World-frame velocity of the CG and the yaw rate: (x', y', ψ')."""
    return vx * cos_psi - vy * sin_psi, vx * sin_psi + vy * cos_psi, wz


@njit(cache=True, forceinline=True)
def fiala(z, c, fz, mu, f):
    """Fiala's brush tyre on one axle with a friction circle (DESIGN §3.6): (Fx, Fy, the
    friction's limit μ·Fz, sliding). z is the slip (tan α), c the axle's cornering stiffness,
    f the tractive force asked of the axle.

    Below the sliding slip z_sl = 3·Fpeak/C, with q = C·z / (3·Fpeak) (|q| < 1),
    −C·z + C²·|z|·z/(3·Fpeak) − C³·z³/(27·Fpeak²) = −C·z·(1 − |q| + q²/3): one division.
    """
    limit = mu * fz
    fx = min(max(f, -limit), limit)
    peak = math.sqrt(max(limit * limit - fx * fx, 0.0))
    cz = c * z
    if 3.0 * peak > abs(cz):
        q = cz / (3.0 * peak)
        return fx, -cz * (1.0 - abs(q) + q * q / 3.0), limit, False
    return fx, -peak if z > 0.0 else peak, limit, True


@njit(cache=True, forceinline=True)
def pacejka(alpha, fz, mu, f, p):
    """CommonRoad's lateral Magic Formula (``tire_model.formula_lateral``, camber 0) on one axle,
    its peak D scaled by the friction and shared with the tractive force by a friction circle
    (the cornering stiffness K_y = K·Fz kept): (Fx, Fy, the friction's limit, sliding)."""
    limit = p[TYRE_D] * mu * fz
    fx = min(max(f, -limit), limit)
    d_y = math.sqrt(max(limit * limit - fx * fx, 0.0))
    if d_y <= 0.0:
        return fx, 0.0, limit, True
    b_y = p[TYRE_K] * fz / (p[TYRE_C] * d_y)
    x = b_y * alpha
    fy = d_y * math.sin(p[TYRE_C] * math.atan(x - p[TYRE_E] * (x - math.atan(x))))
    return fx, fy, limit, abs(x) >= p[TYRE_X_PEAK]


@njit(cache=True, forceinline=True)
def brush_slip(v, u):
    """Fiala's slip z = tan α of a contact patch moving at (u, v) in its wheel's frame: v / |u|.

    A patch moving backwards grips as one moving forwards (the force opposes its lateral
    velocity, nought when it rolls straight back), which tan(atan2(v, u)) beyond 90° would not;
    a patch moving purely sideways slides (z infinite).
    """
    a = abs(u)
    if a > 0.0:
        return v / a
    if v == 0.0:
        return 0.0
    return math.copysign(math.inf, v)


@njit(cache=True, forceinline=True)
def braking(f, u):
    """The force f asked of a wheel moving at u along itself: a tractive force (f ≥ 0) as asked;
    a brake (f < 0) opposes the wheel's motion, backwards too, fading in below 0.5 m/s so that
    it never pushes a car that has come to rest (DESIGN §3.5)."""
    if f >= 0.0 or u >= _BRAKE_FADE_MPS:
        return f
    return f * max(min(u / _BRAKE_FADE_MPS, 1.0), -1.0)


@njit(cache=True, forceinline=True)
def rolling_resistance(u, fz, p):
    """The rolling resistance of a wheel (or an axle) under the load fz moving at u along
    itself: the paper's coefficient (μ0 + μ1·u²) times the load, opposing the motion, backwards
    too, fading in below 0.5 m/s as a brake does (``braking``): a car that has come to rest
    stays there."""
    return braking(-(p[MU0] + p[MU1] * u * u) * fz, u)


@njit(cache=True, forceinline=True)
def axle_forces(tyres, rolling, vx, vy, wz, sd, cd, f, p):
    """Each axle's (Fx, Fy), the larger share of an axle's friction circle used, and whether
    an axle slides, for saturating tyres, at the steering angle's sine sd and cosine cd; static
    loads Fz = m·g·l_other/L. (The share is only read for the log: the compiled stages drop it.)

    The slips are those of the contact patches' velocities in their wheels' frames, on both body
    models (DESIGN §3.5): valid sideways and backwards (a spinning car, vx ≤ 0 included), and
    tan α = v_w/u_w with α = atan2(vy + lf·wz, vx) − d at the front wheel. With ``rolling``
    (the generalized body) each axle's longitudinal force has its rolling resistance in it
    (DESIGN §3.6): the paper's term −m·fr·(cos d − 1) vanishes straight ahead and would let a
    spun car roll on for ever.
    """
    lf, lr = p[LF], p[LR]
    wheelbase = lf + lr
    weight = p[M] * p[G]
    fzf, fzr = weight * lr / wheelbase, weight * lf / wheelbase
    mu = p[FRICTION]
    vf = vy + lf * wz
    uf_w, vf_w = vx * cd + vf * sd, vf * cd - vx * sd  # the front patch in its wheel's frame
    vr = vy - lr * wz
    ff, fr = braking(f, uf_w), braking(f, vx)
    if tyres == FIALA:
        fxf, fyf, lim_f, sf = fiala(brush_slip(vf_w, uf_w), 2.0 * p[C_AF], fzf, mu, ff)
        fxr, fyr, lim_r, sr = fiala(brush_slip(vr, vx), 2.0 * p[C_AR], fzr, mu, fr)
    else:
        fxf, fyf, lim_f, sf = pacejka(math.atan(brush_slip(vf_w, uf_w)), fzf, mu, ff, p)
        fxr, fyr, lim_r, sr = pacejka(math.atan(brush_slip(vr, vx)), fzr, mu, fr, p)
    if rolling:  # the tyre's own loss, not a grip on the road: outside the friction circle
        fxf += rolling_resistance(uf_w, fzf, p)
        fxr += rolling_resistance(vx, fzr, p)
    return fxf, fyf, fxr, fyr, lim_f, lim_r, sf or sr


@njit(cache=True, forceinline=True)
def balance(reference, vx, vy, wz, sd, cd, fxf, fyf, fxr, fyr, p):
    """The single-track balance with axle forces (DESIGN §3.6): the generalized model's, with
    its rolling resistance, or the 3DOF model's (§3.3), without; the drag opposes the motion,
    backwards too."""
    m, lf, lr = p[M], p[LF], p[LR]
    inv_m, inv_iz = 1.0 / m, 1.0 / p[IZ]
    rolling = 0.0 if reference else m * (p[MU0] + p[MU1] * vx * vx) * p[G]
    dvx = ((fxf * cd + fxr - fyf * sd - rolling * (cd - 1.0) - p[K_D] * vx * abs(vx)) * inv_m
           + wz * vy)
    dvy = (fxf * sd + fyf * cd + fyr - rolling * sd) * inv_m - wz * vx
    dwz = (lf * fyf * cd - lr * fyr + lf * fxf * sd - rolling * lf * sd) * inv_iz
    return dvx, dvy, dwz


@njit(cache=True, forceinline=True)
def saturating(tyres, reference, vx, vy, wz, d, f, p):
    """(vx', vy', wz') on saturating tyres: the balance without the paper's rolling term, the
    generalized body's rolling resistance in its axle forces."""
    sd, cd = sin_cos(d)
    fxf, fyf, fxr, fyr, _, _, _ = axle_forces(tyres, not reference, vx, vy, wz, sd, cd, f, p)
    return balance(True, vx, vy, wz, sd, cd, fxf, fyf, fxr, fyr, p)


@njit(cache=True, forceinline=True)
def _wheels(f, b_l, b_r, u, turn, limit):
    """An axle's two wheels under wheel brakes (DESIGN §3.10): the longitudinal force of each,
    half the axle's tractive force f less its brake, each opposing its own wheel's motion
    (``braking``: the left wheel moves at u − turn, the right at u + turn along itself) and
    within its own friction circle ``limit``; and what the two circles leave for the axle's
    lateral force."""
    xl = braking(0.5 * f - b_l, u - turn)
    xr = braking(0.5 * f - b_r, u + turn)
    xl = min(max(xl, -limit), limit)
    xr = min(max(xr, -limit), limit)
    return xl, xr, (math.sqrt(max(limit * limit - xl * xl, 0.0))
                    + math.sqrt(max(limit * limit - xr * xr, 0.0)))


@njit(cache=True, forceinline=True)
def _fiala_lateral(z, c, peak):
    """Fiala's lateral force at slip z with the peak ``peak`` (``fiala``'s, its friction circle
    given), and whether it slides."""
    cz = c * z
    if 3.0 * peak > abs(cz):
        q = cz / (3.0 * peak)
        return -cz * (1.0 - abs(q) + q * q / 3.0), False
    return (-peak if z > 0.0 else peak), True


@njit(cache=True, forceinline=True)
def _pacejka_lateral(alpha, fz, d_y, p):
    """The lateral Magic Formula at slip angle alpha with the peak d_y (``pacejka``'s, its
    friction circle given; the cornering stiffness K·Fz kept), and whether it slides."""
    if d_y <= 0.0:
        return 0.0, True
    b_y = p[TYRE_K] * fz / (p[TYRE_C] * d_y)
    x = b_y * alpha
    fy = d_y * math.sin(p[TYRE_C] * math.atan(x - p[TYRE_E] * (x - math.atan(x))))
    return fy, abs(x) >= p[TYRE_X_PEAK]


@njit(cache=True, forceinline=True)
def braked_axle_forces(tyres, reference, vx, vy, wz, d, sd, cd, f, b, p):
    """Each axle's (Fx, Fy) under the four wheel brakes b = (fl, fr, rl, rr) (N, each ≥ 0), the
    yaw moment of their left/right split, the larger share of an axle's friction used and
    whether an axle slides (DESIGN §3.10). Each wheel has its own friction circle, μ·Fz/2 of
    its axle's static load (Pacejka's: times its peak factor); the axle's lateral force gets
    what the two leave. The paper's linear tyres know no friction: they get the axle forces
    and the moment alone, their lateral forces as their own model's."""
    lf, lr = p[LF], p[LR]
    wheelbase = lf + lr
    weight = p[M] * p[G]
    fzf, fzr = weight * lr / wheelbase, weight * lf / wheelbase
    mu = p[FRICTION]
    half = 0.5 * p[TRACK]
    vf = vy + lf * wz
    uf_w, vf_w = vx * cd + vf * sd, vf * cd - vx * sd  # the front patch in its wheel's frame
    vr = vy - lr * wz
    turn = wz * half
    if tyres == LINEAR:
        inf = math.inf
        xfl, xfr, _ = _wheels(f, b[0], b[1], uf_w, turn * cd, inf)
        xrl, xrr, _ = _wheels(f, b[2], b[3], vx, turn, inf)
        if reference:
            fyf = -2.0 * p[C_AF] * (math.atan2(vf, vx) - d)
            fyr = -2.0 * p[C_AR] * math.atan2(vr, vx)
        else:
            fyf = -2.0 * p[C_AF] * (vf / vx - d)
            fyr = -2.0 * p[C_AR] * vr / vx
        sliding = False
        use = max(math.hypot(xfl + xfr, fyf) / (mu * fzf),
                  math.hypot(xrl + xrr, fyr) / (mu * fzr))
    else:
        scale = 1.0 if tyres == FIALA else p[TYRE_D]
        lim_f, lim_r = scale * mu * fzf, scale * mu * fzr
        xfl, xfr, cap_f = _wheels(f, b[0], b[1], uf_w, turn * cd, 0.5 * lim_f)
        xrl, xrr, cap_r = _wheels(f, b[2], b[3], vx, turn, 0.5 * lim_r)
        zf, zr = brush_slip(vf_w, uf_w), brush_slip(vr, vx)
        if tyres == FIALA:
            fyf, sf = _fiala_lateral(zf, 2.0 * p[C_AF], cap_f)
            fyr, sr = _fiala_lateral(zr, 2.0 * p[C_AR], cap_r)
        else:
            fyf, sf = _pacejka_lateral(math.atan(zf), fzf, cap_f, p)
            fyr, sr = _pacejka_lateral(math.atan(zr), fzr, cap_r, p)
        sliding = sf or sr
        use_f = math.hypot(xfl + xfr, fyf) / lim_f if lim_f > 0.0 else 1.0
        use_r = math.hypot(xrl + xrr, fyr) / lim_r if lim_r > 0.0 else 1.0
        use = max(use_f, use_r)
    mz = half * ((xfr - xfl) * cd + (xrr - xrl))
    fxf, fxr = xfl + xfr, xrl + xrr
    if tyres != LINEAR and not reference:  # as ``axle_forces``: outside the friction circle
        fxf += rolling_resistance(uf_w, fzf, p)
        fxr += rolling_resistance(vx, fzr, p)
    return fxf, fyf, fxr, fyr, mz, use, sliding


@njit(cache=True, forceinline=True)
def braked(model, vx, vy, wz, d, f, b, p):
    """(vx', vy', wz') of kernel model number ``model`` under wheel brakes b (DESIGN §3.10):
    §3.6's balance with the braked axle forces, plus the brakes' yaw moment."""
    sd, cd = sin_cos(d)
    fxf, fyf, fxr, fyr, mz, _, _ = braked_axle_forces(
        model // _BODIES, model % _BODIES == REFERENCE_3DOF, vx, vy, wz, d, sd, cd, f, b, p)
    # The paper's rolling term for its linear tyres; the saturating ones have theirs in the
    # wheels' forces.
    paper = model < _BODIES and model % _BODIES == GENERALIZED
    dvx, dvy, dwz = balance(not paper, vx, vy, wz, sd, cd, fxf, fyf, fxr, fyr, p)
    return dvx, dvy, dwz + mz / p[IZ]


@njit(cache=True, forceinline=True)
def braked_use(model, vx, vy, wz, d, f, b, p):
    """``tyre_use`` under wheel brakes b."""
    sd, cd = sin_cos(d)
    _, _, _, _, _, use, sliding = braked_axle_forces(
        model // _BODIES, model % _BODIES == REFERENCE_3DOF, vx, vy, wz, d, sd, cd, f, b, p)
    return use, sliding


@njit(cache=True, forceinline=True)
def low_speed(model, vx, d, f, p):
    """The kinematic model of kernel model ``model``: on the generalized body's saturating tyres
    with their rolling resistance too (it brings a car to rest; the paper's models as they
    are)."""
    dvx, vy, wz = kinematic(vx, d, f, p)
    if model >= _BODIES and model % _BODIES == GENERALIZED:
        dvx += rolling_resistance(vx, p[M] * p[G], p) / p[M]
    return dvx, vy, wz


@njit(cache=True, forceinline=True)
def braked_kinematic(model, vx, d, f, b, p):
    """The kinematic model (``low_speed``) with the wheel brakes' force on its speed, each
    opposing the motion and fading in near rest as ``braking`` does; no yaw moment (the tyres
    do not slip)."""
    dvx, vy, wz = low_speed(model, vx, d, f, p)
    return dvx + braking(-(b[0] + b[1] + b[2] + b[3]), vx) / p[M], vy, wz


@njit(cache=True, forceinline=True)
def moving(model, vx, vy, min_speed):
    """Whether the dynamic model holds at (vx, vy) (DESIGN §3.5): the paper's linear tyres divide
    by vx, so vx ≥ min_speed; the saturating ones take their slips from the patches'
    velocities, so the CG's speed sqrt(vx² + vy²) ≥ min_speed, sideways and backwards too."""
    if model < _BODIES:
        return vx >= min_speed
    return vx * vx + vy * vy >= min_speed * min_speed


def _dynamic_any(model, vx, vy, wz, d, f, p):
    if model == GENERALIZED:
        return generalized(vx, vy, wz, d, f, p)
    if model == REFERENCE_3DOF:
        return reference_3dof(vx, vy, wz, d, f, p)
    return saturating(model // _BODIES, model % _BODIES == REFERENCE_3DOF, vx, vy, wz, d, f, p)


def _tyre_use_any(model, vx, vy, wz, d, f, p):
    if model < _BODIES:
        return _linear_use(model == REFERENCE_3DOF, vx, vy, wz, d, f, p)
    return _saturating_use(model // _BODIES, vx, vy, wz, d, f, p)


_dynamic_compiled = njit(cache=True)(_dynamic_any)
_tyre_use_compiled = njit(cache=True)(_tyre_use_any)


def dynamic(model, vx, vy, wz, d, f, p):
    """(vx', vy', wz') of kernel model number ``model`` (``model_id``).

    In compiled code a model known when the kernel is compiled (a literal: ``integrate.kernel``
    passes its own) compiles that model alone; any other model number picks it at run time.
    """
    return _dynamic_compiled(model, vx, vy, wz, d, f, p)


def tyre_use(model, vx, vy, wz, d, f, p):
    """(the larger share of an axle's friction circle used, whether an axle slides). Linear
    tyres know no friction: their share is what the friction would have to give (the paper's
    Case 1 asks for many times it). Compiled per model as ``dynamic`` is."""
    return _tyre_use_compiled(model, vx, vy, wz, d, f, p)


@njit(cache=True, forceinline=True)
def _linear_use(reference, vx, vy, wz, d, f, p):
    lf, lr = p[LF], p[LR]
    wheelbase = lf + lr
    weight = p[M] * p[G]
    if reference:
        zf, zr = math.atan2(vy + lf * wz, vx) - d, math.atan2(vy - lr * wz, vx)
    else:
        zf, zr = (vy + lf * wz) / vx - d, (vy - lr * wz) / vx
    uf = math.hypot(f, 2.0 * p[C_AF] * zf) / (p[FRICTION] * weight * lr / wheelbase)
    ur = math.hypot(f, 2.0 * p[C_AR] * zr) / (p[FRICTION] * weight * lf / wheelbase)
    return max(uf, ur), False


@njit(cache=True, forceinline=True)
def _saturating_use(tyres, vx, vy, wz, d, f, p):
    """The share of the friction circle the tyres' grip uses (the rolling resistance is the
    tyre's own loss, outside it)."""
    sd, cd = sin_cos(d)
    fxf, fyf, fxr, fyr, lim_f, lim_r, sliding = axle_forces(tyres, False, vx, vy, wz, sd, cd,
                                                            f, p)
    use_f = math.hypot(fxf, fyf) / lim_f if lim_f > 0.0 else 1.0
    use_r = math.hypot(fxr, fyr) / lim_r if lim_r > 0.0 else 1.0
    return max(use_f, use_r), sliding


def _one_model(model: int, name: str):
    """The compiled body of ``dynamic`` or ``tyre_use`` (``name``) for one model number."""
    body, tyres = model % _BODIES, model // _BODIES
    reference = body == REFERENCE_3DOF
    if name == "dynamic":
        if model == GENERALIZED:
            return lambda model, vx, vy, wz, d, f, p: generalized(vx, vy, wz, d, f, p)
        if model == REFERENCE_3DOF:
            return lambda model, vx, vy, wz, d, f, p: reference_3dof(vx, vy, wz, d, f, p)

        return lambda model, vx, vy, wz, d, f, p: saturating(tyres, reference, vx, vy, wz, d,
                                                             f, p)
    if tyres == LINEAR:
        return lambda model, vx, vy, wz, d, f, p: _linear_use(reference, vx, vy, wz, d, f, p)
    return lambda model, vx, vy, wz, d, f, p: _saturating_use(tyres, vx, vy, wz, d, f, p)


def _dynamic_for(model, vx, vy, wz, d, f, p):
    if isinstance(model, types.IntegerLiteral):
        return _one_model(model.literal_value, "dynamic")
    return _dynamic_any


def _tyre_use_for(model, vx, vy, wz, d, f, p):
    if isinstance(model, types.IntegerLiteral):
        return _one_model(model.literal_value, "tyre_use")
    return _tyre_use_any


overload(dynamic, prefer_literal=True,
         jit_options={"forceinline": True})(_dynamic_for)
overload(tyre_use, prefer_literal=True,
         jit_options={"forceinline": True})(_tyre_use_for)


@njit(cache=True)
def derivative(model, state, d, f, p):
    """Full state derivative of (vx, vy, wz, x, y, ψ) for a dynamic model, as a tuple."""
    vx, vy, wz, psi = state[0], state[1], state[2], state[5]
    dvx, dvy, dwz = dynamic(model, vx, vy, wz, d, f, p)
    dx, dy, dpsi = planar(vx, vy, wz, math.sin(psi), math.cos(psi))
    return dvx, dvy, dwz, dx, dy, dpsi
