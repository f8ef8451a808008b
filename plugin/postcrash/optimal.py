# Over 500 lines: the NLP's grid, constraints, two solves and checks read as one.
"""The optimal-control oracle (DESIGN §3.11): the best any controller could do for an impact,
on the scenario's own model, tyres, limits and actuators.

States (vx, vy, wz, e_y, e_ψ, δ) on the path's frame, inputs the steering rate δ', the
tractive force F and, with wheel brakes, the four B_w; trapezoidal collocation on a fixed grid
(CasADi, IPOPT), the equations those of ``models.py`` (``optimal_model``). Two solves:

1. the least peak |e_y| (an epigraph variable P, −P ≤ e_y ≤ P at every node), from the
   scenario's own controller's run as the initial guess, so that a converged optimum is never
   worse than that controller;
2. with the peak held to it (plus ``PEAK_SLACK_M``), the earliest recovery: whether the car
   can be inside the recovered thresholds (§4, each times ``THRESHOLD_MARGIN`` so that they
   hold between the nodes too) from a node to the end, by bisection on the node, on stage
   1's grid (its optimum is feasible there). (The recovery time as a free variable, two
   phases scaled by it, couples every interval and stalled IPOPT: measured, 500 iterations
   in 71 s without converging on an impact stage 1 solves in 5 s.)

It knows the whole future: a bound for the model, not a controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from postcrash.control import ControlSpec
from postcrash.metrics import as_record, recovery_metrics
from postcrash.optimal_model import (
    SMOOTH_MPS,
    Limits,
    actuator_limits,
    body_rates,
    frenet_rates,
)
from postcrash.path import ReferencePath, wrap_angle
from postcrash.runner import model_start, model_takeover
from postcrash.scenario import Scenario
from postcrash.takeover import TRAJECTORY_COLUMNS, Takeover

# The grid: stage 1 takes the duration in NODES intervals growing geometrically from
# FIRST_STEP_S (the impact's spin is fast, the drive after it slow: 20 s from 20 ms to 0.2 s);
# stage 2 takes the same grid.
NODES = 200
FIRST_STEP_S = 0.02
COARSE_NODES, COARSE_FIRST_STEP_S = 100, 0.04  # the last resort's grid (``solve``)
# Stage 2's bisection: halvings of the nodes the earliest recovery lies in, and the
# iterations a feasibility solve may take before it counts as no recovery from there (the
# feasible ones measured took 12-140, most under 60; the infeasible ones are the cost): the
# time to recovery found is an upper bound of the earliest, to within the last halving.
BISECTIONS = 3
RECOVERY_ITERATIONS = 60
PEAK_SLACK_M = 0.01  # m: stage 2 holds the peak to stage 1's plus this
THRESHOLD_MARGIN = 0.95  # stage 2's thresholds, times this: they hold between nodes too
# Inputs' squares, normalised by their limits and the duration, at this weight: it makes the
# optimum unique where the peak leaves the inputs free; it moves the peak by less than it.
REGULARISATION = 1e-3
FORCE_SCALE_N = 1000.0  # the NLP's forces in kN
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_OFF = 1e4  # how far a threshold switched off moves its bounds (m, rad, rad/s)
# IPOPT's acceptable level: 5 iterates in a row within 1e-3 of optimal and of feasible (the
# dynamics' defects, m and m/s, a millimetre's order on the peak). At 1e-4 and 10 in a row,
# measured on 40 side impacts, 4 ran out of iterations crawling (the peak 0.0558 m at
# iteration 300 where it was 0.0567 at 220, the defects bouncing between 1e-6 and 4e-2); at
# this level 3 of those 4 converge, in 8-10 s.
_IPOPT = {"print_level": 0, "sb": "yes", "max_iter": 300, "tol": 1e-6,
          "acceptable_tol": 1e-3, "acceptable_iter": 5, "acceptable_constr_viol_tol": 1e-3}
BRAKE_COLUMNS = ("brake_fl", "brake_fr", "brake_rl", "brake_rr")
# State rows of the NLP.
VX, VY, WZ, EY, EPSI, DELTA = range(6)
N_STATE = 6


def oracle_limits(scenario: Scenario) -> Limits:
    """The steering within the vehicle's limits and the controllers' own (control.max_steer_rad,
    max_steer_rate_rad_s: the paper's vehicle has none, and its linear tyres would let an
    unbounded steering hold any path); each axle's force within the vehicle's limits and, where
    it has none, the friction of the lighter-loaded axle (what a tyre can pass)."""
    c = scenario.control
    return actuator_limits(scenario.vehicle.params(), scenario.model.tyres, c.max_steer_rad,
                           c.max_steer_rate_rad_s, c.spec().brakes_wheels(),
                           scenario.model.min_speed)


def grid(duration: float, nodes: int = NODES, first_s: float = FIRST_STEP_S) -> np.ndarray:
    """Node times from 0 to ``duration``: ``nodes`` intervals growing by a constant ratio
    from ``first_s`` (even where that is already their mean)."""
    if first_s * nodes >= duration:
        return np.linspace(0.0, duration, nodes + 1)
    # The ratio r of first_s·(r^n − 1)/(r − 1) = duration, by bisection on (1, 2).
    lo, hi = 1.0, 2.0
    for _ in range(100):
        r = 0.5 * (lo + hi)
        lo, hi = (r, hi) if first_s * (r ** nodes - 1.0) / (r - 1.0) < duration else (lo, r)
    steps = first_s * r ** np.arange(nodes)
    return np.concatenate([[0.0], np.cumsum(steps * duration / steps.sum())])


@dataclass
class Solution:
    """A trajectory of the NLP: node times (N + 1), states (6, N + 1), inputs (n_u, N) held
    over each interval (the rate, F in kN, the brakes in kN)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states, inputs) at times t: the states linear between nodes (δ exactly so: its
        rate is held), the inputs of the interval t falls in."""
        x = np.array([np.interp(t, self.t, row) for row in self.x])
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.u.shape[1] - 1)
        return x, self.u[:, k]

    def peak_m(self) -> float:
        return float(np.abs(self.x[EY]).max())

    def refined(self, t: np.ndarray) -> Solution:
        """The solution on nodes t (a finer grid), as a guess: the states at the nodes, the
        inputs of each new interval's middle, the steering integrated from its rate."""
        x, _ = self.at(t)
        u = self.at(0.5 * (t[1:] + t[:-1]))[1]
        x[DELTA] = np.concatenate([[0.0], np.cumsum(u[0] * np.diff(t))])
        return Solution(t, x, u)


class Oracle:
    """The oracle's NLP for one scenario (model backend): its equations, limits and start."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.model, self.tyres = scenario.model.name, scenario.model.tyres
        self.params = scenario.vehicle.params().as_tuple()
        self.limits = oracle_limits(scenario)
        self.brakes = self.limits.wheel_brake_n is not None
        self.n_u = 6 if self.brakes else 2
        start = model_start(scenario)
        self.start = np.array([start.vx, start.vy, start.wz, start.y, start.psi, 0.0])
        self.duration = scenario.duration
        self.thresholds = scenario.metrics.thresholds()
        x, u = ca.SX.sym("x", N_STATE), ca.SX.sym("u", self.n_u)
        self.rhs = ca.Function("rhs", [x, u], [self._rhs(x, u, SMOOTH_MPS, fade=False)])

    def _rhs(self, x, u, smooth_mps: float, fade: bool):
        vx, vy, wz, e_y, e_psi, d = (x[i] for i in range(N_STATE))
        brakes = [FORCE_SCALE_N * u[2 + i] for i in range(4)] if self.brakes else None
        dvx, dvy, dwz = body_rates(self.model, self.tyres, vx, vy, wz, d, FORCE_SCALE_N * u[1],
                                   self.params, brakes, self.scenario.vehicle.params().track_m,
                                   smooth_mps, fade)
        _, dey, depsi = frenet_rates(vx, vy, wz, e_y, e_psi)
        return ca.vertcat(dvx, dvy, dwz, dey, depsi, u[0])

    def guess(self, trajectory: dict[str, np.ndarray], t: np.ndarray) -> Solution:
        """A run's log (``Takeover.trajectory``) as a guess on nodes t: the steering's rate
        from its nodes, the force at each interval's middle, no wheel brakes; inside the
        limits and the dynamic model's domain."""
        lim = self.limits
        log_t = trajectory["t"]
        rows = {VX: "vx", VY: "vy", WZ: "wz", EY: "lateral_error", EPSI: "psi", DELTA: "steer"}
        x = np.array([np.interp(t, log_t, trajectory[rows[i]]) for i in range(N_STATE)])
        x[DELTA] = np.clip(x[DELTA], -lim.max_steer_rad, lim.max_steer_rad)
        x[VX] = np.maximum(x[VX], lim.min_speed_mps) if self.tyres == "linear" else x[VX]
        x[:, 0] = self.start
        rate = np.clip(np.diff(x[DELTA]) / np.diff(t), -lim.max_steer_rate_rad_s,
                       lim.max_steer_rate_rad_s)
        x[DELTA] = np.concatenate([[0.0], np.cumsum(rate * np.diff(t))])
        middle = 0.5 * (t[1:] + t[:-1])
        force = np.clip(np.interp(middle, log_t, trajectory["force"]), lim.min_force_n,
                        lim.max_force_n) / FORCE_SCALE_N
        u = np.zeros((self.n_u, len(t) - 1))
        u[0], u[1] = rate, force
        return Solution(t, x, u)

    def _phase(self, opti: ca.Opti, n: int, length, first=None, widths=None):
        """States and inputs of one phase of n intervals of total ``length`` (a number or an
        NLP variable), even, or of ``widths``; with the trapezoidal collocation of the
        dynamics and the limits."""
        lim = self.limits
        x = opti.variable(N_STATE, n + 1)
        u = opti.variable(self.n_u, n)
        h = length / n if widths is None else ca.DM(widths).T
        f = self.rhs.map(n)
        step = ca.repmat(h, N_STATE, 1) if widths is not None else h
        opti.subject_to(x[:, 1:] == x[:, :-1] + step / 2.0 * (f(x[:, :-1], u) + f(x[:, 1:], u)))
        opti.subject_to(opti.bounded(-lim.max_steer_rad, x[DELTA, :], lim.max_steer_rad))
        if math.isfinite(lim.max_steer_rate_rad_s):
            opti.subject_to(opti.bounded(-lim.max_steer_rate_rad_s, u[0, :],
                                         lim.max_steer_rate_rad_s))
        opti.subject_to(opti.bounded(lim.min_force_n / FORCE_SCALE_N, u[1, :],
                                     lim.max_force_n / FORCE_SCALE_N))
        if self.tyres == "linear":
            opti.subject_to(x[VX, :] >= lim.min_speed_mps)
        else:
            opti.subject_to(x[VX, :] ** 2 + x[VY, :] ** 2 >= lim.min_speed_mps ** 2)
        if self.brakes:
            front, rear = (w / FORCE_SCALE_N for w in lim.wheel_brake_n)
            b = u[2:, :]
            opti.subject_to(ca.vec(b) >= 0.0)
            for i, wheel in enumerate((front, front, rear, rear)):
                # Each wheel's longitudinal force F/2 − B_w inside its friction circle.
                opti.subject_to(opti.bounded(-wheel, u[1, :] / 2.0 - b[i, :], wheel))
            if math.isfinite(lim.max_brake_n):  # each axle's two, as the kernel's ESC has it
                opti.subject_to(b[0, :] + b[1, :] <= lim.max_brake_n / FORCE_SCALE_N)
                opti.subject_to(b[2, :] + b[3, :] <= lim.max_brake_n / FORCE_SCALE_N)
        if first is None:
            opti.subject_to(x[:, 0] == self.start)
        else:
            opti.subject_to(x[:, 0] == first)
        return x, u, h

    def _effort(self, u, h):
        """The regularisation: the inputs' squares over their scales, per second."""
        lim = self.limits
        scales = [lim.max_steer_rate_rad_s if math.isfinite(lim.max_steer_rate_rad_s) else 1.0,
                  max(abs(lim.min_force_n), lim.max_force_n) / FORCE_SCALE_N]
        if self.brakes:
            scales += [w / FORCE_SCALE_N for w in lim.wheel_brake_n for _ in range(2)]
        weights = ca.DM([1.0 / s ** 2 for s in scales])
        return REGULARISATION / self.duration * ca.sum2(h * ca.mtimes(weights.T, u ** 2))

    def least_peak(self, guesses) -> tuple[Solution, float, list[dict]]:
        """Stage 1: (the solution, its peak P, each attempt's stats) from the first of
        ``guesses`` ((name, Solution) pairs, on one grid, made as they are needed) it
        converges from; the last attempt's where none converges. One NLP, solved again from
        each guess."""
        opti, attempts = None, []
        for name, guess in guesses:
            if opti is None:
                opti = ca.Opti()
                x, u, h = self._phase(opti, len(guess.t) - 1, self.duration,
                                      widths=np.diff(guess.t))
                peak = opti.variable()
                opti.subject_to(opti.bounded(-peak, x[EY, :], peak))
                opti.minimize(peak + self._effort(u, h))
                _configure(opti)
            opti.set_initial(x, guess.x)
            opti.set_initial(u, guess.u)
            opti.set_initial(peak, guess.peak_m())
            value, stats = _solve(opti)
            attempts.append({"guess": name, **stats})
            if stats["converged"]:
                break
        return Solution(guess.t, value(x), value(u)), float(value(peak)), attempts

    def _recovered_from(self, x) -> tuple[list, float]:
        """(the bounds the recovered thresholds put on (e_y, e_ψ, wz) rows of states x, each
        times THRESHOLD_MARGIN, as (row, low, high)) for the turn of the path nearest ψ at
        x's end (a car that spun a whole turn is back on its heading)."""
        th, m = self.thresholds, THRESHOLD_MARGIN
        turns = 2.0 * math.pi * round(float(x[EPSI, -1]) / (2.0 * math.pi))
        heading = m * math.radians(th.heading_error_deg)
        return [(EY, -m * th.lateral_error_m, m * th.lateral_error_m),
                (EPSI, turns - heading, turns + heading),
                (WZ, -m * th.yaw_rate_rad_s, m * th.yaw_rate_rad_s)]

    def first_recovered_node(self, solution: Solution) -> int | None:
        """The first node from which the solution stays inside the thresholds (times the
        margin) to the end, with the hold left; None if there is none."""
        inside = np.ones(len(solution.t), dtype=bool)
        for row, low, high in self._recovered_from(solution.x):
            inside &= (solution.x[row] >= low) & (solution.x[row] <= high)
        outside = np.flatnonzero(~inside)
        k = int(outside[-1]) + 1 if len(outside) else 0
        latest = self.duration - self.thresholds.hold_s
        return k if k < len(solution.t) and solution.t[k] <= latest + 1e-9 else None

    def earliest_recovery(self, guess: Solution,
                          peak_m: float) -> tuple[Solution | None, list[dict]]:
        """Stage 2: (the solution recovered earliest, each probe's stats) by bisection on the
        nodes before the first the guess (stage 1's optimum) recovers from, or before the
        last that leaves the hold; (None, ...) where no recovery is found from there.

        A probe asks whether the car can recover from node k on: the recovered thresholds
        from there to the end, |e_y| ≤ ``peak_m`` throughout, the least effort. One NLP, the
        thresholds switched on from node k by a parameter, solved again for each k."""
        opti = ca.Opti()
        x, u, h = self._phase(opti, len(guess.t) - 1, self.duration, widths=np.diff(guess.t))
        bound = opti.parameter()  # the peak held, or none (_OFF)
        opti.subject_to(opti.bounded(-bound, x[EY, :], bound))
        off = opti.parameter(1, len(guess.t))  # 1 before node k, 0 from it on
        for row, low, high in self._recovered_from(guess.x):
            opti.subject_to(opti.bounded(low - _OFF * off, x[row, :], high + _OFF * off))
        opti.minimize(self._effort(u, h))

        def probe(k: int, start: Solution, max_iter: int,
                  peak: float = peak_m) -> tuple[Solution, dict]:
            opti.set_value(bound, peak)
            opti.set_value(off, (np.arange(len(guess.t)) < k).astype(float))
            opti.set_initial(x, start.x)
            opti.set_initial(u, start.u)
            value, stats = _solve(opti)
            tried.append({"t_s": float(guess.t[k]), "max_iter": max_iter,
                          "peak_held": peak < _OFF, **stats})
            return Solution(guess.t, value(x), value(u)), stats

        tried: list[dict] = []
        solution = guess
        k_hi = self.first_recovered_node(guess)
        if k_hi is None:  # whether a recovery exists at all: full solves
            latest = self.duration - self.thresholds.hold_s
            k_hi = int(np.searchsorted(guess.t, latest + 1e-9)) - 1
            _configure(opti)
            solution, stats = probe(k_hi, guess, _IPOPT["max_iter"])
            if not stats["converged"]:
                # None holding the least peak: any recovery, the peak free (it is the
                # earliest of those that the bisection then finds, at a larger peak).
                solution, stats = probe(k_hi, guess, _IPOPT["max_iter"], _OFF)
                peak_m = _OFF
                if not stats["converged"]:
                    return None, tried
        _configure(opti, RECOVERY_ITERATIONS)
        k_lo = 0
        for _ in range(BISECTIONS):
            if k_hi - k_lo <= 1:
                break
            mid = (k_lo + k_hi) // 2
            candidate, stats = probe(mid, solution, RECOVERY_ITERATIONS, peak_m)
            if stats["converged"]:
                solution, k_hi = candidate, mid
            else:
                k_lo = mid
        return solution, tried

    def log(self, solution: Solution) -> dict[str, np.ndarray]:
        """The solution as a run's trajectory (``takeover.TRAJECTORY_COLUMNS``, every
        log_interval from t = 0; on the path Y = 0, x the distance along it), the four wheel
        brakes' forces beside, with wheel brakes."""
        step = self.scenario.log_interval
        t = np.arange(round(self.duration / step) + 1) * step
        x, u = solution.at(t)
        dx = x[VX] * np.cos(x[EPSI]) - x[VY] * np.sin(x[EPSI])
        along = np.concatenate([[0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]) * np.diff(t))])
        columns = {"t": t, "x": along, "y": x[EY], "psi": x[EPSI], "vx": x[VX], "vy": x[VY],
                   "wz": x[WZ], "steer": x[DELTA], "force": FORCE_SCALE_N * u[1],
                   "lateral_error": x[EY], "heading_error": wrap_angle(x[EPSI])}
        trajectory = {name: columns[name] for name in TRAJECTORY_COLUMNS}
        if self.brakes:
            trajectory.update({name: FORCE_SCALE_N * u[2 + i]
                               for i, name in enumerate(BRAKE_COLUMNS)})
        return trajectory

    def unfaded_impulse_ns(self, trajectory: dict[str, np.ndarray]) -> float:
        """How far leaving the brakes' fade out of the NLP moves it from the kernel: the
        braking impulse (N·s, all wheels) the kernel's ``braking`` would have faded, at
        wheels moving slower than 0.5 m/s along themselves (or backwards)."""
        from postcrash.models import _BRAKE_FADE_MPS
        from postcrash.vehicle import LF

        tr = trajectory
        d = tr["steer"]
        front = tr["vx"] * np.cos(d) + (tr["vy"] + self.params[LF] * tr["wz"]) * np.sin(d)
        speeds = (front, front, tr["vx"], tr["vx"])
        brakes = [tr[name] for name in BRAKE_COLUMNS] if self.brakes else [0.0] * 4
        faded = np.zeros_like(d)
        for u, b in zip(speeds, brakes, strict=True):
            braked = np.minimum(tr["force"] / 2.0 - b, 0.0)
            faded += -braked * (1.0 - np.clip(u / _BRAKE_FADE_MPS, -1.0, 1.0))
        return float(np.sum(0.5 * (faded[1:] + faded[:-1]) * np.diff(tr["t"])))

    def metrics(self, trajectory: dict[str, np.ndarray]) -> dict[str, object]:
        tr = trajectory
        return as_record(recovery_metrics(tr["t"], tr["vx"], tr["vy"], tr["wz"], tr["steer"],
                                          tr["force"], tr["lateral_error"],
                                          tr["heading_error"], self.thresholds))


def _configure(opti: ca.Opti, max_iter: int | None = None) -> None:
    """IPOPT for the problem (its derivatives are generated here, once: a second or two)."""
    options = dict(_IPOPT) if max_iter is None else {**_IPOPT, "max_iter": max_iter}
    opti.solver("ipopt", {"expand": True, "print_time": False}, options)


def _solve(opti: ca.Opti):
    """IPOPT on the problem from its initial values; (the value of an expression at its last
    iterate, its stats)."""
    try:
        sol = opti.solve()
        value = sol.value
    except RuntimeError:  # not converged: the last iterate, IPOPT's status says why
        value = opti.debug.value
    stats = opti.stats()
    return value, {"status": stats["return_status"], "iterations": stats["iter_count"],
                   "converged": stats["return_status"] in CONVERGED}


@dataclass
class OracleResult:
    scenario: Scenario
    record: dict[str, object]  # optimal.json
    trajectory: dict[str, np.ndarray]  # the optimum's, a run's columns (+ wheel brakes)
    warm_start: dict[str, np.ndarray]  # the scenario's own controller's run
    warm_metrics: dict[str, object]


# Initial guesses after the scenario's own controller's run, where a solve from it does not
# converge: a fast spin under a feedback that loses the car is a poor one (measured: a run
# that spins five turns and slides 106 m).
FALLBACK_GUESSES = ("none", "brake")


def controller_run(scenario: Scenario, kind: str | None = None):
    """The model backend's run of the scenario (under control ``kind`` if given): its
    trajectory and metrics."""
    if kind is not None and kind != scenario.control.kind:
        data = scenario.model_dump(mode="json", exclude_unset=True)
        data["control"] = {**data.get("control", {}), "kind": kind}
        scenario = Scenario.model_validate(data)
    run = model_takeover(scenario)
    run.advance(scenario.duration)
    return run.trajectory(), run.metrics()


def solve(scenario: Scenario) -> OracleResult:
    """The oracle for a model-backend scenario: both stages, from its controller's run."""
    started = time.perf_counter()
    oracle = Oracle(scenario)
    nodes = grid(scenario.duration)
    warm, warm_metrics = controller_run(scenario)

    runs = {scenario.control.kind: warm}

    def guesses():
        for kind in (scenario.control.kind,
                     *(k for k in FALLBACK_GUESSES if k != scenario.control.kind)):
            if kind not in runs:
                runs[kind] = controller_run(scenario, kind)[0]
            yield kind, oracle.guess(runs[kind], nodes)

    solution, peak_m, attempts = oracle.least_peak(guesses())
    if not attempts[-1]["converged"]:
        # The last resort: the first fallback guess on a coarse grid, its optimum (or last
        # iterate) refined onto the grid (measured: two of three impacts no guess converged
        # from on 200 nodes converge so).
        coarse = grid(scenario.duration, COARSE_NODES, COARSE_FIRST_STEP_S)
        start, start_peak, tried = oracle.least_peak(
            [(f"{FALLBACK_GUESSES[0]}, coarse", oracle.guess(runs[FALLBACK_GUESSES[0]],
                                                             coarse))])
        solution, peak_m, refined = oracle.least_peak([("coarse, refined",
                                                        start.refined(nodes))])
        attempts += tried + refined
        if not refined[-1]["converged"] and tried[-1]["converged"]:
            # The coarse grid's optimum itself, where its refinement does not converge
            # (measured: one of 40 side impacts); ``grid`` in optimal.json says which.
            solution, peak_m = start, start_peak
            attempts.append({"guess": "coarse", **tried[-1]})
    stats = attempts[-1]
    converged = stats["converged"]
    peak_solve_s = time.perf_counter() - started
    recovery, recovery_stats = None, None
    if converged:
        recovery, recovery_stats = oracle.earliest_recovery(solution, peak_m + PEAK_SLACK_M)
    least = oracle.metrics(oracle.log(solution))
    trajectory = oracle.log(recovery if recovery is not None else solution)
    metrics = oracle.metrics(trajectory)
    warm_peak = warm_metrics["peak_lateral_deviation_m"]
    # A local optimum from another guess may be worse than the warm start: then the warm start
    # is the better bound (it is feasible: within the same limits).
    better = converged and least["peak_lateral_deviation_m"] <= warm_peak
    found = converged and bool(metrics["recovered"])
    recoverable = found or bool(warm_metrics["recovered"])
    warm_ttr = warm_metrics["time_to_recovery_s"]
    ttr = metrics["time_to_recovery_s"] if found else None
    record = {
        "scenario": scenario.name,
        "converged": converged,
        "peak_lateral_deviation_m": least["peak_lateral_deviation_m"] if better else warm_peak,
        # Whether a recovery exists within the duration: found (by the oracle or the
        # controller), or not found by a converged oracle (a local solver's answer); None
        # where it did not converge.
        "recoverable": recoverable if converged or recoverable else None,
        "time_to_recovery_s": min(t for t in (ttr, warm_ttr) if t is not None)
        if ttr is not None or warm_ttr is not None else None,
        # The peak of the trajectory written: the least one, unless no recovery holds it.
        "recovery_peak_lateral_deviation_m": metrics["peak_lateral_deviation_m"],
        "status": stats["status"],
        "recovery_solves": recovery_stats,
        "solve_s": time.perf_counter() - started,
        "peak_solve_s": peak_solve_s,  # the warm start's run and stage 1, of solve_s
        "source": "oracle" if better else "warm start",
        "attempts": attempts,
        "nlp_peak_m": peak_m,
        "unfaded_brake_impulse_ns": oracle.unfaded_impulse_ns(trajectory)
        if oracle.tyres != "linear" else 0.0,
        "replay": replay(scenario, trajectory) if not oracle.brakes else None,
        "warm_start": {"control": scenario.control.kind, "peak_lateral_deviation_m": warm_peak,
                       "recovered": warm_metrics["recovered"],
                       "time_to_recovery_s": warm_metrics["time_to_recovery_s"],
                       "status": warm_metrics["status"]},
        "limits": asdict(oracle.limits),
        "wheel_brakes": oracle.brakes,
        "grid": {"nodes": len(solution.t) - 1, "first_step_s": float(solution.t[1]),
                 "smooth_mps": SMOOTH_MPS},
        "metrics": metrics,
    }
    return OracleResult(scenario, _finite(record), trajectory, warm, warm_metrics)


def replay(scenario: Scenario, trajectory: dict[str, np.ndarray]) -> dict[str, object]:
    """The optimum's inputs run through the kernel (RK4 at the scenario's sub-step, the
    steering and force of each log interval's middle held over it, an "external" law): how
    far the NLP's discretisation and smoothing are from the scenario's own equations."""
    run = Takeover(vehicle=scenario.vehicle.params(), model=scenario.model.name,
                   control=ControlSpec(kind="external"), start=model_start(scenario),
                   substep=scenario.substep, log_interval=scenario.log_interval,
                   duration=scenario.duration, reference=ReferencePath.straight(),
                   thresholds=scenario.metrics.thresholds(),
                   min_speed=scenario.model.min_speed, tyres=scenario.model.tyres)
    t = trajectory["t"]
    middle = t[:-1] + 0.5 * np.diff(t)
    steer = np.interp(middle, t, trajectory["steer"])
    force = trajectory["force"][:-1]
    for k in range(len(middle)):
        run.set_input(float(steer[k]), float(force[k]) - run.initial_force_n)
        run.advance(scenario.log_interval)
    m = run.metrics()
    ey = run.trajectory()["lateral_error"]
    return {"peak_lateral_deviation_m": m["peak_lateral_deviation_m"],
            "recovered": m["recovered"], "time_to_recovery_s": m["time_to_recovery_s"],
            "max_lateral_difference_m": float(np.abs(ey - trajectory["lateral_error"]).max()),
            "status": m["status"]}


def _finite(record):
    """JSON has no inf: an absent limit is None."""
    if isinstance(record, dict):
        return {k: _finite(v) for k, v in record.items()}
    if isinstance(record, list | tuple):
        return [_finite(v) for v in record]
    if isinstance(record, float) and not math.isfinite(record):
        return None
    return record



def write_optimal(result: OracleResult, target, overwrite: bool = False) -> None:
    """``trajectory.parquet`` (a run's columns, the wheel brakes beside), ``optimal.json`` and
    ``optimal.png`` (the optimum beside the scenario's own controller), all or nothing."""
    from postcrash.outputs import output_dir, write_json, write_table
    from postcrash.plots import plot_optimal

    record = result.record
    with output_dir(target, "optimal", overwrite) as folder:
        write_table(folder / "trajectory.parquet", result.trajectory)
        write_json(folder / "optimal.json", record)
        warm = record["warm_start"]
        plot_optimal(result.trajectory, result.warm_start, warm["control"],
                     f"{result.scenario.name}: the oracle (peak |e_y| "
                     f"{record['peak_lateral_deviation_m']:.3g} m, {record['status']}) beside "
                     f"{warm['control']} ({warm['peak_lateral_deviation_m']:.3g} m)",
                     folder / "optimal.png")
