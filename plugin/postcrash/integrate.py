"""Fixed-step classic RK4, compiled: one kernel for an ego stepped by a host and for a batch.

``run_steps`` advances one run by n sub-steps and writes a log row whenever the global step
index is a multiple of ``steps_per_log``; ``integrate_batch`` calls it for N independent runs
in parallel. Time is always ``k·h`` for the global step index k, so a run cut into host steps
and the same run integrated in one go give the same numbers, bit for bit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

from postcrash.control import layout as L
from postcrash.control.kernel import inputs, update, uses_feedforward
from postcrash.control.layout import B_FL, B_FR, B_RL, B_RR, D_ACT, NEXT_K
from postcrash.models import (
    MODEL_IDS,
    TYRE_IDS,
    braked,
    braked_kinematic,
    braked_use,
    dynamic,
    kinematic,
    low_speed,
    model_id,
    moving,
    planar,
    tyre_use,
)
from postcrash.vehicle import MAX_BRAKE, MAX_FORCE, MAX_STEER, MAX_STEER_RATE

_MODEL_NUMBERS = {model_id(m, t) for m in MODEL_IDS for t in TYRE_IDS}

# Columns of a log row: the state, the inputs applied, and what the tyres do there: the
# lateral acceleration a_y = vy' + vx·wz, the larger share of an axle's friction circle used,
# and 1 where an axle slides (beyond its peak).
T, VX, VY, WZ, X, Y, PSI, STEER, FORCE, AY, TYRE_USE, SLIDING = range(12)
N_LOG = 12
LOG_NAMES = ("t", "vx", "vy", "wz", "x", "y", "psi", "steer", "force", "lateral_accel",
             "tyre_use", "sliding")

# A step whose velocities come out beyond these has left the physics: RK4 is unstable at this
# sub-step for the vehicle (its fastest mode), and the run ends as diverged.
_BLOWUP_MPS = 1e4
_BLOWUP_RAD_S = 1e4

# States decay exponentially after an impact and reach subnormal floats after ~70 s, where float
# arithmetic is many times slower. Below this magnitude a state is physically zero; flushing it
# keeps every product of two states and a step size a normal float.
_FLUSH_BELOW = 1e-100

# Taylor coefficients of sin and cos; with |a| < _SMALL_TURN the truncation is below rounding.
_S3, _S5, _S7 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0
_C2, _C4, _C6, _C8 = -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0
_SMALL_TURN = 1e-2


@njit(cache=True, forceinline=True)
def _flush(v):
    return 0.0 if abs(v) < _FLUSH_BELOW else v


@njit(cache=True, forceinline=True)
def _turned(sin_psi, cos_psi, a):
    """sin and cos of ψ + a from those of ψ.

    An RK4 stage turns the heading by a fraction of h·wz, far below 1e-2 rad at any sensible
    sub-step, where a short series is exact to rounding; it saves two libm calls a stage.
    """
    if abs(a) < _SMALL_TURN:
        q = a * a
        sa = a + a * q * (_S3 + q * (_S5 + q * _S7))
        ca = 1.0 + q * (_C2 + q * (_C4 + q * (_C6 + q * _C8)))
    else:
        sa, ca = math.sin(a), math.cos(a)
    return sin_psi * ca + cos_psi * sa, cos_psi * ca - sin_psi * sa


def _stage(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    """Derivative of the six states at one RK4 stage; the kinematic model's vy, wz are algebraic.
    With ``brakes`` the wheel brakes b act too (DESIGN §3.10). ``kin`` and ``brakes`` are
    compile-time constants: a stage compiles its own model alone (``_stage_for``)."""
    raise TypeError("integrate._stage is compiled code: call it from a kernel")


def _kinematic_stage(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    dvx, vy, wz = low_speed(model, vx, d, f, p)
    dx, dy, dpsi = planar(vx, vy, wz, sin_psi, cos_psi)
    return dvx, 0.0, 0.0, dx, dy, dpsi


def _braked_kinematic_stage(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    dvx, vy, wz = braked_kinematic(model, vx, d, f, b, p)
    dx, dy, dpsi = planar(vx, vy, wz, sin_psi, cos_psi)
    return dvx, 0.0, 0.0, dx, dy, dpsi


def _dynamic_stage(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    dvx, dvy, dwz = dynamic(model, vx, vy, wz, d, f, p)
    dx, dy, dpsi = planar(vx, vy, wz, sin_psi, cos_psi)
    return dvx, dvy, dwz, dx, dy, dpsi


def _braked_stage(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    if b[0] != 0.0 or b[1] != 0.0 or b[2] != 0.0 or b[3] != 0.0:
        dvx, dvy, dwz = braked(model, vx, vy, wz, d, f, b, p)
    else:
        # No wheel braked (ESC idle, most of a run): the model without the brakes' terms, the
        # same equations (``braked`` at zero brakes is ``dynamic``), at its cost.
        dvx, dvy, dwz = dynamic(model, vx, vy, wz, d, f, p)
    dx, dy, dpsi = planar(vx, vy, wz, sin_psi, cos_psi)
    return dvx, dvy, dwz, dx, dy, dpsi


_STAGES = {(True, False): _kinematic_stage, (True, True): _braked_kinematic_stage,
           (False, False): _dynamic_stage, (False, True): _braked_stage}


@overload(_stage, prefer_literal=True, jit_options={"forceinline": True})
def _stage_for(kin, model, brakes, vx, vy, wz, sin_psi, cos_psi, d, f, b, p):
    if isinstance(kin, types.BooleanLiteral) and isinstance(brakes, types.BooleanLiteral):
        return _STAGES[kin.literal_value, brakes.literal_value]
    return None


@njit(cache=True, forceinline=True)
def _rk4(kin, model, brakes, vx, vy, wz, x, y, psi, h, p, d0, f0, d_half, f_half, d_end, f_end,
         b, floor):
    """One classic RK4 step of length h, with the inputs at its start, middle and end (the
    wheel brakes b held through it).

    Returns the new state and whether every stage stayed where the dynamic model holds at
    ``floor`` (``models.moving``).
    """
    half = 0.5 * h
    s1, c1 = math.sin(psi), math.cos(psi)
    a1, b1, g1, u1, v1, w1 = _stage(kin, model, brakes, vx, vy, wz, s1, c1, d0, f0, b, p)
    vx2 = vx + half * a1
    s2, c2 = _turned(s1, c1, half * w1)
    a2, b2, g2, u2, v2, w2 = _stage(kin, model, brakes, vx2, vy + half * b1, wz + half * g1,
                                    s2, c2, d_half, f_half, b, p)
    vx3 = vx + half * a2
    s3, c3 = _turned(s1, c1, half * w2)
    a3, b3, g3, u3, v3, w3 = _stage(kin, model, brakes, vx3, vy + half * b2, wz + half * g2,
                                    s3, c3, d_half, f_half, b, p)
    vx4 = vx + h * a3
    s4, c4 = _turned(s1, c1, h * w3)
    a4, b4, g4, u4, v4, w4 = _stage(kin, model, brakes, vx4, vy + h * b3, wz + h * g3, s4, c4,
                                    d_end, f_end, b, p)
    sixth = h / 6.0
    nvx = vx + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    nvy = vy + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    nwz = wz + sixth * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
    nx = x + sixth * (u1 + 2.0 * u2 + 2.0 * u3 + u4)
    ny = y + sixth * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
    npsi = psi + sixth * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
    # Every stage inside the dynamic model's domain, with a margin of half min_speed.
    inside = (moving(model, vx2, vy + half * b1, floor)
              and moving(model, vx3, vy + half * b2, floor)
              and moving(model, vx4, vy + h * b3, floor) and moving(model, nvx, nvy, floor))
    return nvx, nvy, nwz, nx, ny, npsi, inside


@njit(cache=True, forceinline=True)
def _actuate(d, f, p):
    """The steering and force the vehicle's actuators give for a command: within its limits."""
    d = min(max(d, -p[MAX_STEER]), p[MAX_STEER])
    return d, min(max(f, -p[MAX_BRAKE]), p[MAX_FORCE])


@njit(cache=True, forceinline=True)
def _ramp(d0, d_end, h, p):
    """(steering at the step's middle, at its end) from d0 toward the command d_end at no more
    than the steering rate limit: the steering angle is then a state, a ramp each step."""
    step = p[MAX_STEER_RATE] * h
    d1 = d0 + min(max(d_end - d0, -step), step)
    return 0.5 * (d0 + d1), d1


def _tyres(model, brakes, vx, vy, wz, d, f, b, p):
    """(the tyres' use, whether an axle slides, the lateral acceleration) of the dynamic model,
    with the wheel brakes b where ``brakes`` (a compile-time constant: each compiles alone)."""
    raise TypeError("integrate._tyres is compiled code: call it from a kernel")


def _plain_tyres(model, brakes, vx, vy, wz, d, f, b, p):
    use, sliding = tyre_use(model, vx, vy, wz, d, f, p)
    return use, sliding, dynamic(model, vx, vy, wz, d, f, p)[1] + vx * wz


def _braked_tyres(model, brakes, vx, vy, wz, d, f, b, p):
    use, sliding = braked_use(model, vx, vy, wz, d, f, b, p)
    return use, sliding, braked(model, vx, vy, wz, d, f, b, p)[1] + vx * wz


@overload(_tyres, prefer_literal=True, jit_options={"forceinline": True})
def _tyres_for(model, brakes, vx, vy, wz, d, f, b, p):
    if isinstance(brakes, types.BooleanLiteral):
        return _braked_tyres if brakes.literal_value else _plain_tyres
    return None


@njit(cache=True, forceinline=True)
def _log_row(out, row, t, model, brakes, vx, vy, wz, x, y, psi, d, f, b, p, kin):
    if kin:
        use, sliding, ay = 0.0, False, vx * wz  # the kinematic model's tyres do not slip
    else:
        use, sliding, ay = _tyres(model, brakes, vx, vy, wz, d, f, b, p)
    out[row, AY] = ay
    out[row, TYRE_USE] = use
    out[row, SLIDING] = 1.0 if sliding else 0.0
    out[row, T] = t
    out[row, VX] = vx
    out[row, VY] = vy
    out[row, WZ] = wz
    out[row, X] = x
    out[row, Y] = y
    out[row, PSI] = psi
    out[row, STEER] = d
    out[row, FORCE] = f


@njit(cache=True, inline="always")
def _brakes(brakes, cs):
    """The wheel brakes the controller holds (none without ``brakes``)."""
    if brakes:
        return cs[B_FL], cs[B_FR], cs[B_RL], cs[B_RR]
    return 0.0, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def _params(a):
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12],
            a[13], a[14], a[15], a[16], a[17], a[18], a[19], a[20])


@njit(cache=True)
def _advance(model, kind, brakes, feedforward, state, k0, n, h, params, c, cs, path, min_speed,
             steps_per_log, out, row):
    """Advance ``state`` (vx, vy, wz, x, y, ψ; updated in place) by n RK4 steps from global
    step k0, logging into ``out[row:]`` after every step whose end is a multiple of
    steps_per_log.

    ``c`` is the run's control record and ``cs`` its control state (updated in place, kept by
    the caller between calls); the controller is updated at every step its rate falls on, from
    the state there, and reads its errors from ``path`` (a path table). The vehicle's actuator
    limits (in ``params``) bound whatever the controller commands. With ``brakes`` (DESIGN
    §3.10) the wheel brakes the controller sets in ``cs`` act from one update to the next.
    A step starting where the dynamic model does not hold (``models.moving``: vx below
    min_speed on linear tyres, the CG's speed below it on saturating ones), or one whose stages
    would leave it at half min_speed, is taken by the kinematic model (DESIGN §3.5): no stage
    ever divides by a vanishing vx, and a car sliding sideways stays dynamic.
    A step whose velocities blow up ends the run there (the state stays the last sound one).
    Returns (next free row, first global step taken kinematically or -1, the step that
    diverged or -1).
    """
    p = _params(params)
    vx, vy, wz, x, y, psi = state[0], state[1], state[2], state[3], state[4], state[5]
    first_kinematic = diverged = -1
    floor = 0.5 * min_speed
    limited = (p[MAX_STEER] < math.inf or p[MAX_FORCE] < math.inf or p[MAX_BRAKE] < math.inf
               or p[MAX_STEER_RATE] < math.inf)
    rate_limited = p[MAX_STEER_RATE] < math.inf
    if k0 >= cs[NEXT_K]:
        update(kind, feedforward, k0, h, c, cs, vx, vy, wz, x, y, psi, p, path)
    d, f = inputs(k0 * h, c, cs)
    b = _brakes(brakes, cs)
    if limited:
        d, f = _actuate(d, f, p)
        if rate_limited:
            d = cs[D_ACT]
    # Steps left until the next log row: a countdown, not a modulo each step.
    until_log = steps_per_log - k0 % steps_per_log
    for k in range(k0, k0 + n):
        d_half, f_half = inputs((k + 0.5) * h, c, cs)
        d_end, f_end = inputs((k + 1) * h, c, cs)
        if limited:
            d_half, f_half = _actuate(d_half, f_half, p)
            d_end, f_end = _actuate(d_end, f_end, p)
            if rate_limited:
                d_half, d_end = _ramp(d, d_end, h, p)
        ok = False
        if moving(model, vx, vy, min_speed):
            nvx, nvy, nwz, nx, ny, npsi, inside = _rk4(False, model, brakes, vx, vy, wz, x, y,
                                                       psi, h, p, d, f, d_half, f_half, d_end,
                                                       f_end, b, floor)
            sound = (abs(nvx) < _BLOWUP_MPS and abs(nvy) < _BLOWUP_MPS
                     and abs(nwz) < _BLOWUP_RAD_S and math.isfinite(nx + ny + npsi))
            if inside and not sound:
                diverged = k
                break
            ok = inside
        kin = not ok
        if kin:
            nvx, nvy, nwz, nx, ny, npsi, _ = _rk4(True, model, brakes, vx, vy, wz, x, y, psi, h,
                                                  p, d, f, d_half, f_half, d_end, f_end, b,
                                                  floor)
            _, nvy, nwz = kinematic(nvx, d_end, f_end, p)
            if not (abs(nvx) < _BLOWUP_MPS and abs(nwz) < _BLOWUP_RAD_S
                    and math.isfinite(nvy + nx + ny + npsi)):
                diverged = k  # a vehicle beyond the physics (a mass of 1e-300 kg, say)
                break
            if first_kinematic < 0:
                first_kinematic = k
        vx, vy, wz = _flush(nvx), _flush(nvy), _flush(nwz)
        x, y, psi = _flush(nx), _flush(ny), _flush(npsi)
        if k + 1 >= cs[NEXT_K]:
            # An update at the step's end, from the state there: the log shows its inputs.
            update(kind, feedforward, k + 1, h, c, cs, vx, vy, wz, x, y, psi, p, path)
            command, f_end = inputs((k + 1) * h, c, cs)
            b = _brakes(brakes, cs)
            if limited:
                command, f_end = _actuate(command, f_end, p)
            if not rate_limited:
                d_end = command  # a rate-limited steering goes on from where it is
        d, f = d_end, f_end
        until_log -= 1
        if until_log == 0:
            _log_row(out, row, (k + 1) * h, model, brakes, vx, vy, wz, x, y, psi, d, f, b, p,
                     kin)
            row += 1
            until_log = steps_per_log
    state[0], state[1], state[2], state[3], state[4], state[5] = vx, vy, wz, x, y, psi
    cs[D_ACT] = d
    return row, first_kinematic, diverged


@njit(cache=True)
def _first_row(model, kind, brakes, feedforward, state, k, h, params, c, cs, path, min_speed,
               out, row):
    """Write the log row of ``state`` at global step k (t = k·h), after the controller's update
    if one falls on k (the start of a run). A rate-limited steering starts at 0, as the car
    drove straight before the impact."""
    p = _params(params)
    if k >= cs[NEXT_K]:
        update(kind, feedforward, k, h, c, cs, state[0], state[1], state[2], state[3], state[4],
               state[5], p, path)
    d, f = inputs(k * h, c, cs)
    d, f = _actuate(d, f, p)
    if p[MAX_STEER_RATE] < math.inf:
        d = cs[D_ACT]
    kin = not moving(model, state[0], state[1], min_speed)
    _log_row(out, row, k * h, model, brakes, state[0], state[1], state[2], state[3], state[4],
             state[5], d, f, _brakes(brakes, cs), p, kin)


class Kernel(NamedTuple):
    """The kernels of one model and one control kind, with or without wheel brakes and the
    heuristic's feedforward, compiled for them alone (their signatures: those of the module's
    functions of the same names, less model and kind)."""

    run_steps: Callable
    log_state: Callable
    batch: Callable
    intervals: Callable


@functools.cache
def kernel(model: int, kind: int, brakes: bool = False, feedforward: bool = False) -> Kernel:
    """The kernels of kernel model number ``model`` (``models.model_id``) under control kind
    ``kind`` (``control.layout.KIND_IDS``), with the wheel brakes (DESIGN §3.10) or without,
    with the heuristic's feedforward (``control.kernel.uses_feedforward``) or without.

    All four are compile-time constants of these functions: a run compiles its model's
    equations, its tyres and its controller, not every combination, and each function compiles
    on its first call (numba caches each). The numbers are the same whatever compiles them, so
    a run is the same bit for bit as the kernels that take model and kind at run time; without
    wheel brakes no brake term is compiled in at all, without the feedforward no projection on
    the path (``scripts/bench_compile.py`` times a cold run's compile).
    """
    model, kind = int(model), int(kind)
    brakes, feedforward = bool(brakes), bool(feedforward)
    if model not in _MODEL_NUMBERS or kind not in L.KIND_IDS.values():
        raise ValueError(f"no kernel for model {model} and control kind {kind}")
    if feedforward and kind != L.HEURISTIC:
        raise ValueError(f"control kind {kind} has no feedforward")

    @njit(cache=True)
    def run_steps(state, k0, n, h, params, c, cs, path, min_speed, steps_per_log, out, row):
        return _advance(model, kind, brakes, feedforward, state, k0, n, h, params, c, cs, path,
                        min_speed, steps_per_log, out, row)

    @njit(cache=True)
    def log_state(state, k, h, params, c, cs, path, min_speed, out, row):
        _first_row(model, kind, brakes, feedforward, state, k, h, params, c, cs, path, min_speed,
                   out, row)

    @njit(cache=True, parallel=True, nogil=True)
    def batch(states, n, h, params, controls, cstates, path, min_speed, steps_per_log, out,
              first_kinematic, diverged):
        for r in prange(states.shape[0]):
            _first_row(model, kind, brakes, feedforward, states[r], 0, h, params[r], controls[r],
                       cstates[r], path, min_speed[r], out[r], 0)
            _, first_kinematic[r], diverged[r] = _advance(
                model, kind, brakes, feedforward, states[r], 0, n, h, params[r], controls[r],
                cstates[r], path, min_speed[r], steps_per_log, out[r], 1)

    @njit(cache=True)
    def intervals(state, k0, n, m, first, h, params, c, cs, path, min_speed, plan, held,
                  reach, max_steer, log, at_first, at_end, states):
        # A prediction of n intervals of m steps (a model-predictive controller's, with the
        # run's own kernel): the running state after the first ``first`` steps of each and at
        # its end, the state at its end. Interval j of ``plan`` (its rows, j < len(plan)) sets
        # the held inputs first, as a planned kind's update does: the steering ramps from
        # where it is at the rate plan[j, 0] (within ±max_steer at the interval's end, and
        # ±reach), the running state's ``held`` entries plan[j, 1:]. Returns the intervals
        # predicted: fewer where RK4 diverged.
        never = 1 << 62
        for j in range(n):
            k = k0 + j * m
            if j < plan.shape[0]:
                d = cs[L.D_U] + cs[L.RATE] * (k * h - cs[L.T_U])
                d = min(max(d, -max_steer), max_steer)
                period = m * h
                rate = min(max(plan[j, 0], -reach - d / period), reach - d / period)
                cs[L.D_U], cs[L.T_U], cs[L.RATE] = d, k * h, rate
                for i in range(held.shape[0]):
                    cs[held[i]] = plan[j, 1 + i]
            done = 0
            if first > 0:
                _, _, diverged = _advance(model, kind, brakes, feedforward, state, k, first, h,
                                          params, c, cs, path, min_speed, never, log, 0)
                at_first[j] = cs
                done = first
                if diverged >= 0:
                    return j
            _, _, diverged = _advance(model, kind, brakes, feedforward, state, k + done,
                                      m - done, h, params, c, cs, path, min_speed, never, log,
                                      0)
            if diverged >= 0:
                return j
            at_end[j] = cs
            states[j] = state
        return n

    return Kernel(run_steps, log_state, batch, intervals)


def _kernel_of(model, c) -> Kernel:
    """The kernels of a run of kernel model ``model`` under the control record ``c``."""
    return kernel(model, int(c[L.KIND]), c[L.WHEEL_BRAKES] != 0.0, uses_feedforward(c))


def run_steps(state, k0, n, h, model, params, c, cs, path, min_speed, steps_per_log, out, row):
    """Advance ``state`` (vx, vy, wz, x, y, ψ; updated in place) by n RK4 steps from global
    step k0, logging into ``out[row:]``: ``_advance`` compiled for the model and for the kind
    of the control record ``c``. Returns (next free row, first global step taken kinematically
    or -1, the step that diverged or -1)."""
    return _kernel_of(model, c).run_steps(state, k0, n, h, params, c, cs, path, min_speed,
                                          steps_per_log, out, row)


def run_intervals(state, k0, n, m, first, h, model, params, c, cs, path, min_speed, plan,
                  held, reach, max_steer, log, at_first, at_end, states):
    """A prediction of n intervals of m steps from global step k0 (``Kernel.intervals``,
    compiled for the model and the kind of ``c``)."""
    return _kernel_of(model, c).intervals(state, k0, n, m, first, h, params, c, cs, path,
                                          min_speed, plan, held, reach, max_steer, log,
                                          at_first, at_end, states)


def log_state(state, k, h, model, params, c, cs, path, min_speed, out, row):
    """Write the log row of ``state`` at global step k (``_first_row``, compiled for the model
    and the kind of ``c``)."""
    _kernel_of(model, c).log_state(state, k, h, params, c, cs, path, min_speed, out, row)


def integrate_batch(states, n, h, models, params, controls, cstates, path, min_speed,
                    steps_per_log, out, first_kinematic, diverged):
    """Integrate N independent runs from t = 0 for n steps each, in parallel; without the GIL,
    so a caller's other thread can measure the last chunk meanwhile. Every run steers along the
    same path table.

    states (N, 6) and cstates (N, N_CSTATE) are advanced in place; out (N, n // steps_per_log
    + 1, N_LOG) receives each run's log from t = 0; first_kinematic (N,) the first step taken
    kinematically, or -1; diverged (N,) the step that diverged, or -1 (the log ends before it).
    Runs of one model, control kind, wheel braking and feedforward go through that kernel
    together.
    """
    kinds = controls[:, L.KIND].astype(np.int64)
    brakes = (controls[:, L.WHEEL_BRAKES] != 0.0).astype(np.int64)
    forward = ((kinds == L.HEURISTIC) & (controls[:, L.FEEDFORWARD] != 0.0)).astype(np.int64)
    keys = np.unique(np.stack([np.asarray(models, np.int64), kinds, brakes, forward]),
                     axis=1).T
    if len(keys) == 1:
        kernel(*keys[0]).batch(states, n, h, params, controls, cstates, path, min_speed,
                               steps_per_log, out, first_kinematic, diverged)
        return
    for model, kind, braking, ahead in keys:
        rows = np.flatnonzero((models == model) & (kinds == kind) & (brakes == braking)
                              & (forward == ahead))
        s, cs, o = states[rows], cstates[rows], out[rows]
        fk, dv = first_kinematic[rows], diverged[rows]
        kernel(model, kind, braking, ahead).batch(s, n, h, params[rows], controls[rows], cs,
                                                  path, min_speed[rows], steps_per_log, o, fk,
                                                  dv)
        states[rows], cstates[rows], out[rows] = s, cs, o
        first_kinematic[rows], diverged[rows] = fk, dv


def new_log(n_rows: int) -> np.ndarray:
    return np.empty((n_rows, N_LOG), dtype=np.float64)
