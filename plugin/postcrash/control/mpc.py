"""Model-predictive control (DESIGN §3.12, ``control.kind = "mpc"``): the oracle's problem
(§3.11) solved again at every update over a finite horizon, as a QP.

At the first update that plans, the impact's search (``control.search``, ``search_s``) may
choose an open-loop manoeuvre to drive first: a spun car's first tenths of a second decide
more than a horizon of 2.5 s sees. It drives where its prediction beats that update's plan's
(``search_against``). After it (``after_search``), and otherwise at each
update, from the measured state and the steering the actuator holds:

1. the last plan's inputs, shifted to start now (the first update: the steering held, no
   brakes, the holding force), are rolled out on the run's own model and tyres
   (``optimal_model.body_rates``, RK4) along the path, its curvature at the predicted
   stations: the nominal trajectory (x̄, ū);
2. the model is linearised about it, interval by interval (LTV: A_k, B_k of the RK4 step);
3. a QP in the deviations (δx, δu) from it: the dynamics A_k, B_k; the steering, its rate,
   the force's and each wheel's brake limits, each wheel's longitudinal force within its
   friction circle (as the oracle's: the lateral force the circle leaves is in the model);
   the peak |e_y| over the horizon and the past as an epigraph variable P; cost
   ``peak_weight``·P plus the return to the path (e_y, e_ψ, wz to zero, the speed to the
   impact's) and the inputs' squares;
4. up to ``iterations`` such QPs about each new plan (sequential QP; ``first_iterations`` at
   the first update), each step tried on the nonlinear rollout and halved, five times at most,
   where that does not find it cheaper.

States x = (e_y, e_ψ, vx, vy, wz, δ) on the path's frame, inputs u = (δ', B_fl, B_fr, B_rl,
B_rr, F) (the brakes and F in kN in the QP; without wheel brakes u = (δ', F)). The first
input of the plan is held until the next update, as the kernel holds a closed-loop kind's
inputs (``control.kernel.inputs``): the steering ramps at δ', F and the brakes held.

The QP is solved by PIQP (``scripts/bench_qp.py`` measured it against Clarabel, OSQP and
DAQP on these QPs), on one thread, its data updated in place; the plan it starts from is the
last one, shifted. A solve that fails or reaches ``max_iterations`` keeps the last plan's
next input (counted: ``mpc_fallbacks``). Its iteration count, not a clock, bounds a solve, so
the run is the same on every attempt, bit for bit; the solve times are reported, not used.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import piqp
import scipy.sparse as sp

from postcrash.control import layout as L
from postcrash.control import search
from postcrash.optimal_model import (
    SMOOTH_MPS,
    Limits,
    body_rates,
    frenet_rates,
)
from postcrash.path import ReferencePath, frenet_speed, wrap_angle
from postcrash.vehicle import TRACK, VehicleParams

KN = 1000.0  # the QP's forces in kN
EY, EPSI, VX, VY, WZ, DELTA = range(6)
N_X = 6
RK4_STEPS = 2  # RK4 steps an interval of the plan's rollout
# RK4 steps an interval of its linearisation: one halves its cost (1.23 → 0.67 ms) and
# leaves the plan as good (the line search and the base judge a step on the rollout).
JACOBIAN_RK4_STEPS = 1
# A QP's step, tried on the nonlinear rollout, is halved this often at most where the rollout
# does not find it cheaper. Measured on the first 200 side impacts (peak_weight 1000): twice,
# 87.0 % within 3.2 m, the peak over the oracle's 1.115 at the median; five times, 87.5 %,
# 1.110; eight times, 87.0 %, 1.114.
LINE_SEARCH_HALVINGS = 5
LINE_SEARCH_STEPS = tuple(0.5 ** i for i in range(LINE_SEARCH_HALVINGS + 1))


@dataclass(frozen=True)
class MpcSpec:
    """The planner's horizon, weights and solver budget: ``[control.mpc]``, whose section
    (``scenario.controller.MpcSection``) gives the defaults."""

    horizon_s: float  # s
    dt_s: float | None  # s, an interval of the plan; None: the update period
    peak_weight: float  # per m of the peak |e_y| (the epigraph P)
    lateral_weight: float  # per m² of e_y, per s
    heading_weight: float  # per rad² of e_ψ, per s
    yaw_rate_weight: float  # per (rad/s)² of wz, per s
    speed_weight: float  # per (m/s)² of vx off the impact's speed, per s
    input_weight: float  # per s, on each input's square over its limit's
    terminal_factor: float  # the last state's weights, times this (as many seconds)
    iterations: int  # QPs an update at most, each about the last one's plan
    tolerance: float  # fewer where a QP moves no input by this share of its limit
    first_iterations: int  # at the first update (no plan to start from)
    max_iterations: int  # PIQP's, a solve's budget
    guide: str = "none"  # "feedback" | "first" | "none": a plan to start from (its docs)
    base_below_mps: float = 0.0  # m/s: slower (the CG's speed), the feedback law drives
    tail_s: float = 2.5  # s: the law's drive after a plan's horizon, in judging the plan
    # The terminal band around the path, inside which the feedback law drives (0 m: none).
    terminal_lateral_m: float = 0.0  # m
    terminal_heading_deg: float = 2.0  # deg
    terminal_yaw_rate_rad_s: float = 0.05  # rad/s, off the path's own turning
    terminal_lateral_speed_mps: float = 0.5  # m/s, |e_y'|: not sliding across the path
    # The impact's search (control.search): its prediction (0 s: none), the manoeuvres'
    # holds, how many are predicted again at the run's sub-step, the law's peak to beat by.
    search_s: float = 0.0  # s
    search_holds_s: tuple[float, ...] = (0.1, 0.2, 0.3, 0.5)  # s
    search_exact: int = 3
    search_margin_m: float = 0.3  # m
    after_search: str = "plan"  # "plan" | "law": what drives after the search's manoeuvre
    search_against: str = "plan"  # "plan" | "law": what the manoeuvre must beat


@lru_cache(maxsize=16)
def _nominal(model: str, tyres: str, n_params: int, brakes: bool, dt: float,
             n: int) -> ca.Function:
    """The rollout of n intervals and its linearisation, one function: (x_0, U (n_u × n),
    κ (1 × n), the vehicle's parameters (``VehicleParams.as_array``)) → (x_1 … x_n (6 × n),
    A_0 … A_n−1 (6 × 6n), B_0 … B_n−1 (6 × n_u·n), each interval's advance along the path
    (1 × n)); an interval RK4_STEPS RK4 steps of the
    single-track model on the path's frame, its curvature held, A_k and B_k those of
    JACOBIAN_RK4_STEPS steps from x_k. With it the rollout alone (the states and the
    advances), a fifth of its cost, for the line search."""
    x, kappa = ca.SX.sym("x", N_X), ca.SX.sym("kappa")
    n_u = 6 if brakes else 2
    u = ca.SX.sym("u", n_u)
    # The vehicle's parameters are an input, not constants: one function serves every
    # vehicle, friction and track (building one takes seconds; an experiment may vary them).
    p = ca.SX.sym("p", n_params)
    params = [p[i] for i in range(n_params)]

    def rhs(x):
        e_y, e_psi, vx, vy, wz, d = (x[i] for i in range(N_X))
        b = [KN * u[1 + i] for i in range(4)] if brakes else None
        dvx, dvy, dwz = body_rates(model, tyres, vx, vy, wz, d, KN * u[n_u - 1], params, b,
                                   params[TRACK], SMOOTH_MPS, fade=False)
        s_dot, dey, depsi = frenet_rates(vx, vy, wz, e_y, e_psi, kappa)
        return ca.vertcat(dey, depsi, dvx, dvy, dwz, u[0]), s_dot

    def rk4(steps):
        h = dt / steps
        xk, s = x, 0.0
        for _ in range(steps):
            k1, s1 = rhs(xk)
            k2, s2 = rhs(xk + h / 2 * k1)
            k3, s3 = rhs(xk + h / 2 * k2)
            k4, s4 = rhs(xk + h * k3)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            s = s + h / 6 * (s1 + 2 * s2 + 2 * s3 + s4)
        return xk, s

    xk, s = rk4(RK4_STEPS)
    move = ca.Function("move", [x, u, kappa, p], [xk, s])
    xj, _ = rk4(JACOBIAN_RK4_STEPS)
    slope = ca.Function("slope", [x, u, kappa, p], [ca.jacobian(xj, x), ca.jacobian(xj, u)])
    x0, us, ks = ca.MX.sym("x0", N_X), ca.MX.sym("u", n_u, n), ca.MX.sym("kappa", 1, n)
    pm = ca.MX.sym("p", n_params)
    states, a_st, b_in, ds = [], [], [], []
    xi = x0
    for k in range(n):  # unrolled: one function of the whole horizon
        a, b = slope(xi, us[:, k], ks[0, k], pm)
        xi, d = move(xi, us[:, k], ks[0, k], pm)
        states.append(xi), a_st.append(a), b_in.append(b), ds.append(d)
    nominal = _shared(ca.Function("nominal", [x0, us, ks, pm],
                                  [ca.horzcat(*states), ca.horzcat(*a_st), ca.horzcat(*b_in),
                                   ca.horzcat(*ds)]))
    states, ds = [], []
    xi = x0
    for k in range(n):
        xi, d = move(xi, us[:, k], ks[0, k], pm)
        states.append(xi), ds.append(d)
    return nominal, _shared(ca.Function("rollout", [x0, us, ks, pm],
                                        [ca.horzcat(*states), ca.horzcat(*ds)]))


def _shared(function: ca.Function) -> ca.Function:
    """``function`` expanded to SX with its common subexpressions computed once: the same
    results bit for bit, in about half the time (the horizon's rollout and linearisation
    1.56 → 0.84 ms, the rollout 0.22 → 0.14 ms)."""
    expanded = function.expand()
    inputs = expanded.sx_in()
    return ca.Function(function.name(), inputs, expanded.call(inputs), {"cse": True})


class Layout:
    """The QP's structure for N intervals and n_u inputs, in PIQP's form (min ½zᵀPz + cᵀz,
    A z = b, h_l ≤ G z ≤ h_u, x_l ≤ z ≤ x_u): z = (δx_1 … δx_N, δu_0 … δu_N−1, P); A the
    dynamics (6N rows), whose A_k, B_k fill fixed places of its data (``dynamics``); G (fixed)
    the peak (2N rows), and with wheel brakes each wheel's longitudinal force (4N) and, with
    ``axles`` (a finite ``max_brake_n``), each axle's two brakes (2N)."""

    def __init__(self, n: int, n_u: int, brakes: bool, axles: bool) -> None:
        self.n, self.n_u, self.brakes = n, n_u, brakes
        nx, nu = N_X * n, n_u * n
        self.nz = nx + nu + 1
        self.x0, self.u0, self.p = 0, nx, nx + nu
        rows, cols, vals, tags = [], [], [], []
        # δx_{k+1} − A_k δx_k − B_k δu_k = 0. Tags: the entry's place in the stacked
        # (A_0 … A_N−1, B_0 … B_N−1) data, for ``dynamics``.
        for k in range(n):
            for i in range(N_X):
                r = k * N_X + i
                rows.append(r), cols.append(self._x(k + 1, i)), vals.append(1.0), tags.append(-1)
                for j in range(N_X if k > 0 else 0):
                    rows.append(r), cols.append(self._x(k, j)), vals.append(0.0)
                    tags.append((k * N_X + j) * N_X + i)
                for j in range(n_u):
                    rows.append(r), cols.append(self._u(k, j)), vals.append(0.0)
                    tags.append(n * N_X * N_X + (k * n_u + j) * N_X + i)
        order = sp.csc_matrix((np.arange(1.0, len(vals) + 1.0), (rows, cols)),
                              shape=(N_X * n, self.nz))
        order.sort_indices()
        entry = order.data.astype(np.int64) - 1  # CSC data index → entry number
        self.eq = order.copy()
        self.eq.data = np.array(vals)[entry]
        tag = np.array(tags)[entry]
        self.tagged = np.flatnonzero(tag >= 0)
        self.tag_source = tag[self.tagged]
        g_rows, g_cols, g_vals = [], [], []

        def g(row, col, val):
            g_rows.append(row), g_cols.append(col), g_vals.append(val)

        r = 0
        for k in range(1, n + 1):  # δe_y − P ≤ −ē_y, then δe_y + P ≥ −ē_y: |ē_y + δe_y| ≤ P
            g(r, self._x(k, EY), 1.0), g(r, self.p, -1.0)
            g(r + 1, self._x(k, EY), 1.0), g(r + 1, self.p, 1.0)
            r += 2
        self.wheel_row = self.axle_row = r
        if brakes:
            for k in range(n):  # F/2 − B_w, each wheel
                for w in range(4):
                    g(r, self._u(k, n_u - 1), 0.5), g(r, self._u(k, 1 + w), -1.0)
                    r += 1
            self.axle_row = r
            for k in range(n if axles else 0):
                for a in range(2):
                    g(r, self._u(k, 1 + 2 * a), 1.0), g(r, self._u(k, 2 + 2 * a), 1.0)
                    r += 1
        self.m = r
        self.g = sp.csc_matrix((g_vals, (g_rows, g_cols)), shape=(r, self.nz))

    def _x(self, k: int, i: int) -> int:  # δx_k, k = 1 … N
        return self.x0 + (k - 1) * N_X + i

    def _u(self, k: int, j: int) -> int:
        return self.u0 + k * self.n_u + j

    def dynamics(self, a_blocks: np.ndarray, b_blocks: np.ndarray) -> sp.csc_matrix:
        """The dynamics' matrix with −A_k, −B_k in place (blocks (N, 6, 6) and (N, 6, n_u),
        row i column j at [k, i, j])."""
        source = np.concatenate([np.transpose(a_blocks, (0, 2, 1)).ravel(),
                                 np.transpose(b_blocks, (0, 2, 1)).ravel()])
        eq = self.eq.copy()
        eq.data[self.tagged] = -source[self.tag_source]
        return eq


@dataclass(frozen=True)
class Plan:
    """A plan: its start time (s since the impact) and its inputs u_0 … u_N−1 (N, n_u), each
    held over its interval."""

    t0: float
    u: np.ndarray


class Planner:
    """The MPC of one run (a Takeover's): its model, limits, path and last plan."""

    def __init__(self, spec: MpcSpec, *, vehicle: VehicleParams, model: str, tyres: str,
                 limits: Limits, reference: ReferencePath, period_s: float,
                 vx_ref: float, hold_force_n: float) -> None:
        self.spec = spec
        self.limits = limits
        self.reference = reference
        self.curved = bool(reference.curvature.any())
        self.period = period_s
        self.dt = spec.dt_s or period_s
        self.n = max(1, round(spec.horizon_s / self.dt))
        self.tail = max(0, round(spec.tail_s / self.dt))
        self.brakes = limits.wheel_brake_n is not None
        self.n_u = 6 if self.brakes else 2
        self.vx_ref = vx_ref
        self.hold = hold_force_n / KN
        self.params = vehicle.as_array()
        self.nominal, self.rollout = _nominal(model, tyres, len(self.params), self.brakes,
                                              self.dt, self.n)
        self.layout = _layout(self.n, self.n_u, self.brakes,
                              self.brakes and math.isfinite(limits.max_brake_n))
        self._bounds()
        self._costs()
        self.solver: piqp.SparseSolver | None = None
        self.recorded: list | None = None
        self.plan: Plan | None = None
        self.guide = None  # the feedback law's inputs from a state (takeover.FeedbackGuide)
        self.peak = 0.0  # the largest |e_y| measured at an update so far
        self.fallbacks = 0
        self.handed = 0  # updates that handed their period over to the feedback law
        self.terminal = 0  # updates inside the terminal band: the law drove, unplanned
        self.solve_s: list[float] = []  # each update's planning: rollouts, linearisations, QPs
        self.searched = False  # the impact's search made (control.search)
        self.search_ms = 0.0  # its wall time
        self.search_hold_s = 0.0  # how long the manoeuvre it chose holds (0: none)
        # The manoeuvre it chose: (its start, its inputs interval by interval); after it the
        # planner, or the law (``law_after``: ``after_search = "law"``).
        self.manoeuvre: tuple[float, np.ndarray] | None = None
        self.law_after = False
        self.followed = 0  # updates that drove the manoeuvre, or the law after it
        self.qp_s: list[float] = []  # each QP's solve

    def _bounds(self) -> None:
        """Each input's (low, high), in the QP's units."""
        lim = self.limits
        rate = lim.max_steer_rate_rad_s
        lo = [-rate if math.isfinite(rate) else -10.0]
        hi = [rate if math.isfinite(rate) else 10.0]
        if self.brakes:
            front, rear = (w / KN for w in lim.wheel_brake_n)
            lo += [0.0] * 4
            hi += [front, front, rear, rear]
        lo.append(lim.min_force_n / KN if math.isfinite(lim.min_force_n) else -100.0)
        hi.append(lim.max_force_n / KN if math.isfinite(lim.max_force_n) else 100.0)
        self.u_lo, self.u_hi = np.array(lo), np.array(hi)
        self.u_scale = np.maximum(np.maximum(np.abs(self.u_lo), np.abs(self.u_hi)), 1e-6)

    def _costs(self) -> None:
        """The QP's quadratic weights (constant) and each state's and input's weight."""
        s, dt = self.spec, self.dt
        w = np.zeros(N_X)
        w[EY], w[EPSI], w[WZ], w[VX] = (s.lateral_weight, s.heading_weight, s.yaw_rate_weight,
                                        s.speed_weight)
        self.w_x = np.tile(w * dt, (self.n, 1))
        self.w_x[-1] += w * s.terminal_factor
        self.w_u = np.tile(s.input_weight * dt / self.u_scale ** 2, (self.n, 1))
        # A small weight on every state keeps the QP's Hessian positive definite.
        diag = np.concatenate([2.0 * self.w_x.ravel() + 1e-8, 2.0 * self.w_u.ravel(), [1e-8]])
        self.p_matrix = sp.diags(diag, format="csc")

    # The update --------------------------------------------------------------------------

    def update(self, t: float, state: np.ndarray, cs: np.ndarray) -> bool:
        """The update at t (s since the impact) from ``state`` (vx, vy, wz, x, y, ψ): the
        plan's first input into the running state ``cs``, as the kernel holds it. True where
        it hands the period over to the feedback law instead (``guide``): its closed loop
        from now costs no more over the horizon than the plan's prediction."""
        vx, vy, wz, x, y, psi = (float(v) for v in state)
        e_y, e_psi, station = self.reference.along(np.array([x]), np.array([y]),
                                                   np.array([psi]))
        steer = cs[L.D_U] + cs[L.RATE] * (t - cs[L.T_U]) if self.plan is not None else 0.0
        steer = min(max(steer, -self.limits.max_steer_rad), self.limits.max_steer_rad)
        x0 = np.array([e_y[0], wrap_angle(e_psi[0]), vx, vy, wz, steer])
        self.peak = max(self.peak, abs(float(e_y[0])))
        if self.manoeuvre is not None and self._manoeuvre_on(t):  # the search's manoeuvre
            return self._drive(t, steer, cs)
        if self.law_after:
            self.followed += 1
            return True
        start = time.perf_counter()
        kappa = self._curvature(float(station[0]), None)
        if self.guide is not None and self.spec.guide == "feedback":
            # Back on its path (dual-mode MPC), the law, which holds the car there, drives:
            # an update that plans is timed, not this one. Slow, the horizon sees no way back
            # that does not first move off the path: the plan would stop the car where it
            # is, across the road. The law drives on.
            terminal = self._terminal(x0, float(kappa[0]))
            if terminal or math.hypot(vx, vy) < self.spec.base_below_mps:
                self.plan = None if self.plan is None else Plan(t, self._shifted(t))
                if terminal:
                    self.terminal += 1
                else:
                    self.handed += 1
                    self.solve_s.append(time.perf_counter() - start)
                return True
        k = round(t / self.guide.substep) if self.guide is not None else 0
        if self.guide is not None and self.spec.search_s > 0.0 and not self.searched:
            # The first update that plans: the impact's search (control.search).
            self.searched = True
            begun = time.perf_counter()
            found = search.search(self, k, state, cs, steer)
            self.search_ms = 1e3 * (time.perf_counter() - begun)
            if found is not None and self.spec.search_against == "law":
                return self._begin_manoeuvre(t, found[0], steer, cs)
            start = time.perf_counter()  # the search is timed apart (mpc_search_ms)
        else:
            found = None
        u = self._shifted(t)
        cost = self._cost(self._rolled(x0, u, kappa)[0], u)
        guided = None
        if self.guide is not None and (self.plan is None or self.spec.guide == "feedback"):
            # The law's closed loop over the horizon and a horizon's tail after it: the plan
            # is held only where its prediction, with the law's tail, does better.
            guided, closed = self.guide.rollout(k, state, cs, steer, None, 0.0, self.tail)
            guided[:, 1:] /= KN
            guided = np.clip(guided, self.u_lo, self.u_hi)
            closed_score = self._score(closed)
            guided_cost = self._cost(self._rolled(x0, guided, kappa)[0], guided)
            if guided_cost < cost or self.plan is None:
                u, cost = guided, guided_cost
        u, cost, solved = self._iterate(x0, u, kappa, station, cost)
        reach = self.limits.max_steer_rad / self.period
        scaled = u.copy()
        scaled[:, 1:] *= KN
        if found is not None:
            # The search's manoeuvre against this plan, each followed by the law, as far
            # ahead: the one whose peak is lower drives (and the plan is not judged against
            # the law). The prediction is the search's time; where the manoeuvre drives, the
            # plan's too.
            judged = time.perf_counter()
            total = max(1, round(self.spec.search_s / self.dt))
            planned_peak = self.guide.peak(k, state, cs, steer, scaled, reach, total, True)
            if found[1] < planned_peak:
                self.search_ms += 1e3 * (time.perf_counter() - start)
                return self._begin_manoeuvre(t, found[0], steer, cs)
            self.search_ms += 1e3 * (time.perf_counter() - judged)
            start += time.perf_counter() - judged
        if guided is not None:
            _, planned = self.guide.rollout(k, state, cs, steer, scaled, reach, self.tail)
            handed = closed_score <= self._score(planned)
        else:
            handed = False
        self.solve_s.append(time.perf_counter() - start)
        if not solved:
            self.fallbacks += 1
        if handed:
            self.plan = Plan(t, guided)
            self.handed += 1
            return True
        self.plan = Plan(t, u)
        first = u[0]
        # The steering ramps for an update period: within its limit at the period's end too
        # (a step the line search shortened, or a fallback, may not be).
        reach = self.limits.max_steer_rad / self.period
        rate = min(max(float(first[0]), -reach - steer / self.period), reach - steer / self.period)
        cs[L.D_U], cs[L.T_U], cs[L.RATE] = steer, t, rate
        cs[L.F_U] = KN * float(first[-1])
        if self.brakes:
            cs[L.B_FL], cs[L.B_FR], cs[L.B_RL], cs[L.B_RR] = (KN * float(b) for b in first[1:5])
        return False

    def _iterate(self, x0, u, kappa, station, cost):
        """(the plan, its cost, whether a QP solved) of up to ``iterations`` QPs from inputs
        u of cost ``cost`` (``first_iterations`` at the first update), each about the last
        one's plan."""
        xs, a_blocks, b_blocks, ds = self._linearised(x0, u, kappa)
        iterations = self.spec.first_iterations if self.plan is None else self.spec.iterations
        solved = False
        for it in range(iterations):
            du = self._solve(xs, u, a_blocks, b_blocks)
            if du is None:
                break
            solved = True
            # A step the nonlinear rollout does not find better is halved (LINE_SEARCH_HALVINGS):
            # the QP's model holds near its plan only.
            kappa = self._curvature(float(station[0]), ds)
            for step in LINE_SEARCH_STEPS:
                trial = np.clip(u + step * du, self.u_lo, self.u_hi)
                moved, moved_ds = self._rolled(x0, trial, kappa)
                trial_cost = self._cost(moved, trial)
                if trial_cost < cost:
                    break
            else:
                break  # no step improves the plan: it stands
            u, cost, ds = trial, trial_cost, moved_ds
            if np.max(np.abs(step * du) / self.u_scale) < self.spec.tolerance:
                break  # the plan moved by less than the tolerance: converged
            if it + 1 < iterations:  # another QP: about the new plan
                xs, a_blocks, b_blocks, ds = self._linearised(x0, u, kappa)
        return u, cost, solved

    def _begin_manoeuvre(self, t: float, rows: np.ndarray, steer: float,
                         cs: np.ndarray) -> bool:
        """The search's manoeuvre ``rows`` driven from t."""
        self.manoeuvre = (t, rows)
        self.search_hold_s = len(rows) * self.dt
        # No plan is made after it: the plan only says that the steering is in cs.
        self.plan = Plan(t, self._shifted(t))
        return self._drive(t, steer, cs)

    def _manoeuvre_on(self, t: float) -> bool:
        """Whether the search's manoeuvre still drives at t; at its end, ``after_search``
        says what drives from then on: the planner, or the law for the rest of the run."""
        t0, rows = self.manoeuvre
        if (t - t0) / self.dt + 1e-6 < len(rows):
            return True
        self.manoeuvre = None
        self.law_after = self.spec.after_search == "law"
        return False

    def _drive(self, t: float, steer: float, cs: np.ndarray) -> bool:
        """An update inside the search's manoeuvre: at each of its intervals' start its inputs
        into ``cs``, as its prediction held them (the steering's rate within the same reach)."""
        t0, rows = self.manoeuvre
        j = (t - t0) / self.dt  # intervals since its start (an update period may be a part)
        i = math.floor(j + 1e-6)
        self.followed += 1
        if j - i < 1e-6:  # an interval's start
            reach = self.limits.max_steer_rad / self.dt
            cs[L.D_U], cs[L.T_U] = steer, t
            cs[L.RATE] = min(max(float(rows[i, 0]), -reach - steer / self.dt),
                             reach - steer / self.dt)
            cs[L.F_U] = float(rows[i, -1])
            if self.brakes:
                cs[L.B_FL], cs[L.B_FR], cs[L.B_RL], cs[L.B_RR] = (float(b) for b in rows[i, 1:5])
        return False

    def _terminal(self, x0: np.ndarray, kappa: float) -> bool:
        """Whether the state is inside the terminal band around the path (``MpcSpec``): its
        e_y, e_ψ, its speed across the path e_y' and its yaw rate off the path's turning at
        its speed along the path. On the path, aligned with it and not yawing, a car may
        still slide across it (the paper's impacts): that is not the law's to hold."""
        s = self.spec
        if s.terminal_lateral_m <= 0.0:
            return False
        e_y, e_psi, vx, vy, wz = (float(v) for v in x0[:5])
        along = float(frenet_speed(kappa, e_y, e_psi, vx, vy))
        across = vx * math.sin(e_psi) + vy * math.cos(e_psi)
        return (abs(e_y) <= s.terminal_lateral_m
                and abs(e_psi) <= math.radians(s.terminal_heading_deg)
                and abs(across) <= s.terminal_lateral_speed_mps
                and abs(wz - kappa * along) <= s.terminal_yaw_rate_rad_s)

    def _cost(self, xs: np.ndarray, u: np.ndarray) -> float:
        """The QP's cost of a plan on the nonlinear rollout xs: the peak |e_y| (the past's
        too), the states' and inputs' weighted squares; a rollout that diverged costs
        infinitely much (not NaN, which no comparison would rank)."""
        if not np.all(np.isfinite(xs)):
            return math.inf
        dev = xs[1:].copy()
        dev[:, VX] -= self.vx_ref
        dev[:, EPSI] -= 2.0 * math.pi * np.round(xs[1:, EPSI] / (2.0 * math.pi))
        peak = max(self.peak, float(np.max(np.abs(xs[1:, EY]))))
        return (self.spec.peak_weight * peak + float(np.sum(self.w_x * dev * dev))
                + float(np.sum(self.w_u * u * u)))

    def _score(self, xs: np.ndarray) -> float:
        """A predicted outcome's cost (states x_0 … x_M at the plan's intervals, beyond its
        horizon too): the peak |e_y| (the past's too), the states' weighted squares per
        second, the last state's terminal weights; infinite where the prediction diverged."""
        if not np.all(np.isfinite(xs)):
            return math.inf
        dev = xs[1:].copy()
        dev[:, VX] -= self.vx_ref
        dev[:, EPSI] -= 2.0 * math.pi * np.round(xs[1:, EPSI] / (2.0 * math.pi))
        w = self.w_x[0]
        peak = max(self.peak, float(np.max(np.abs(xs[1:, EY]))))
        return (self.spec.peak_weight * peak + float(np.sum(w * dev * dev))
                + float(np.sum((self.w_x[-1] - w) * dev[-1] * dev[-1])))

    def _shifted(self, t: float) -> np.ndarray:
        """The last plan's inputs from t on, on the new grid (its last held beyond its end);
        without a plan the steering held, no brakes, the holding force."""
        if self.plan is None:
            u = np.zeros((self.n, self.n_u))
            u[:, -1] = self.hold
            return np.clip(u, self.u_lo, self.u_hi)
        k = np.floor((t - self.plan.t0) / self.dt + np.arange(self.n) + 1e-9).astype(int)
        return self.plan.u[np.clip(k, 0, self.n - 1)]

    def _curvature(self, station: float, ds: np.ndarray | None) -> np.ndarray:
        """Each interval's curvature: at the stations of the last rollout (``ds``, each
        interval's advance), or the station now held, on a straight path none."""
        if not self.curved:
            return np.zeros(self.n)
        if ds is None:
            return np.full(self.n, float(self.reference.curvature_along(np.array([station]))[0]))
        s = station + np.concatenate([[0.0], np.cumsum(ds)[:-1]])
        return self.reference.curvature_along(s)

    def _linearised(self, x0, u, kappa):
        """(states x_0 … x_N, A_k, B_k, each interval's advance along the path) of inputs u
        from x0: the rollout and its linearisation, one call."""
        xs, a_st, b_in, ds = self.nominal(x0, u.T, kappa.reshape(1, -1), self.params)
        xs = np.vstack([x0, np.asarray(xs).T])
        a_blocks = np.asarray(a_st).reshape(N_X, self.n, N_X).transpose(1, 0, 2)
        b_blocks = np.asarray(b_in).reshape(N_X, self.n, self.n_u).transpose(1, 0, 2)
        return xs, a_blocks, b_blocks, np.asarray(ds).ravel()

    def _rolled(self, x0, u, kappa):
        """(states x_0 … x_N, each interval's advance along the path) of inputs u from x0."""
        xs, ds = self.rollout(x0, u.T, kappa.reshape(1, -1), self.params)
        return np.vstack([x0, np.asarray(xs).T]), np.asarray(ds).ravel()

    def _solve(self, xs, u, a_blocks, b_blocks) -> np.ndarray | None:
        """The QP about (xs, u): δu (N, n_u), or None where it fails or runs out of
        iterations."""
        if not np.all(np.isfinite(xs)):  # the nominal rollout diverged: no QP about it
            return None
        lay, lim, n, n_u = self.layout, self.limits, self.n, self.n_u
        inf = np.inf
        x_lo = np.full(lay.nz, -inf)
        x_hi = np.full(lay.nz, inf)
        d = xs[1:, DELTA]
        x_lo[DELTA:lay.u0:N_X] = -lim.max_steer_rad - d
        x_hi[DELTA:lay.u0:N_X] = lim.max_steer_rad - d
        x_lo[lay.u0:lay.p] = (self.u_lo - u).ravel()
        x_hi[lay.u0:lay.p] = (self.u_hi - u).ravel()
        x_lo[lay.p] = self.peak
        g_lo = np.full(lay.m, -inf)
        g_hi = np.full(lay.m, inf)
        ey = xs[1:, EY]
        g_hi[0:2 * n:2] = -ey  # ē_y + δe_y ≤ P
        g_lo[1:2 * n:2] = -ey  # −(ē_y + δe_y) ≤ P
        if self.brakes:
            front, rear = (w / KN for w in lim.wheel_brake_n)
            wheel = np.tile([front, front, rear, rear], n)
            now = (0.5 * u[:, -1:] - u[:, 1:5]).ravel()
            r = lay.wheel_row
            g_lo[r:r + 4 * n], g_hi[r:r + 4 * n] = -wheel - now, wheel - now
            if math.isfinite(lim.max_brake_n):
                axle = np.stack([u[:, 1] + u[:, 2], u[:, 3] + u[:, 4]], axis=1).ravel()
                r = lay.axle_row
                g_hi[r:r + 2 * n] = lim.max_brake_n / KN - axle
        # The linear cost: the weights' gradient at the nominal trajectory, and P's.
        dev = xs[1:].copy()
        dev[:, VX] -= self.vx_ref
        dev[:, EPSI] -= 2.0 * math.pi * np.round(xs[1:, EPSI] / (2.0 * math.pi))
        c = np.concatenate([(2.0 * self.w_x * dev).ravel(), (2.0 * self.w_u * u).ravel(),
                            [self.spec.peak_weight]])
        eq = lay.dynamics(a_blocks, b_blocks)
        if not (np.all(np.isfinite(eq.data)) and np.all(np.isfinite(c))):
            return None
        if self.recorded is not None:  # scripts/bench_qp.py: the QPs as solved
            self.recorded.append((c, eq.data.copy(), g_lo, g_hi, x_lo, x_hi))
        start = time.perf_counter()
        zeros = np.zeros(N_X * n)
        if self.solver is None:
            self.solver = piqp.SparseSolver()
            self.solver.settings.verbose = False
            # One thread: the same sums in the same order every run, and a process that may
            # fork (a SUMO batch's warm process) keeps to one.
            self.solver.settings.num_threads = 1
            self.solver.settings.max_iter = self.spec.max_iterations
            self.solver.setup(self.p_matrix, c, eq, zeros, lay.g, g_lo, g_hi, x_lo, x_hi)
        else:
            self.solver.update(c=c, A=eq, h_l=g_lo, h_u=g_hi, x_l=x_lo, x_u=x_hi)
        status = self.solver.solve()
        self.qp_s.append(time.perf_counter() - start)
        if status != piqp.PIQP_SOLVED:
            return None
        du = np.array(self.solver.result.x[lay.u0:lay.p]).reshape(n, n_u)
        return du if np.all(np.isfinite(du)) else None

    # A run's record ------------------------------------------------------------------------

    def save(self) -> tuple:
        return (self.plan, self.peak, self.fallbacks, self.handed, self.terminal,
                len(self.solve_s), len(self.qp_s), self.searched, self.search_ms,
                self.search_hold_s, self.manoeuvre, self.law_after, self.followed)

    def restore(self, saved: tuple) -> None:
        (self.plan, self.peak, self.fallbacks, self.handed, self.terminal, solves, qps,
         self.searched, self.search_ms, self.search_hold_s, self.manoeuvre,
         self.law_after, self.followed) = saved
        del self.solve_s[solves:]
        del self.qp_s[qps:]

    def metrics(self) -> dict[str, object]:
        """``mpc_solve_ms_p50``, ``mpc_solve_ms_p99`` (an update's planning, wall time: not
        the same on two machines; the updates inside the terminal band plan nothing and are
        not among them), ``mpc_qp_ms_p50``/``p99`` (a QP's solve), ``mpc_updates`` (all),
        ``mpc_terminal``, ``mpc_handed``, ``mpc_fallbacks``, and the impact's search's
        ``mpc_search_ms`` (its wall time) and ``mpc_search_hold_s`` (its manoeuvre's hold, 0:
        none)."""
        def ms(values: list[float], q: float) -> float:
            return float(np.percentile(1e3 * np.array(values), q)) if values else 0.0

        return {"mpc_solve_ms_p50": ms(self.solve_s, 50), "mpc_solve_ms_p99": ms(self.solve_s, 99),
                "mpc_qp_ms_p50": ms(self.qp_s, 50), "mpc_qp_ms_p99": ms(self.qp_s, 99),
                "mpc_updates": len(self.solve_s) + self.terminal + self.followed,
                "mpc_terminal": self.terminal,
                "mpc_fallbacks": self.fallbacks, "mpc_handed": self.handed,
                "mpc_search_ms": self.search_ms, "mpc_search_hold_s": self.search_hold_s}


@lru_cache(maxsize=8)
def _layout(n: int, n_u: int, brakes: bool, axles: bool) -> Layout:
    return Layout(n, n_u, brakes, axles)
