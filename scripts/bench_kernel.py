"""Benchmark of the compiled RK4 kernel against itself and against scipy.

Measures, side by side in one run, on the paper's Case 1 (vehicle "paper", generalized model,
control preset "paper-case1-generalized", vx0 = 30 m/s, vy0 = 20 m/s, wz0 = 0, 1 ms sub-step,
a log row every 10 sub-steps):

1. RK4 sub-steps per second of one run on one core (``integrate.run_steps``), for 20 s and for
   200 s (a long run must not slow down: the kernel flushes states before they turn subnormal);
2. sub-steps per second of a batch of runs on all numba threads (``integrate.integrate_batch``)
   and its ratio to the single run;
3. wall time of the same 20 s run through ``scipy.integrate.solve_ivp`` (RK45) against the
   kernel's;
4. position error at t = 20 s of the kernel and of RK45 against a DOP853 reference integrated
   piecewise between the control law's window edges.

The machine may be shared and noisy, so the measurements are interleaved in rounds and each
figure is the best of ``--repeats`` rounds; compare them as ratios within one run. The targets are
printed next to the figures with PASS/FAIL; the exit status is 0 either way.

Run:  /work/venv/bin/python scripts/bench_kernel.py [--runs 1024] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
import scipy
from scipy.integrate import solve_ivp

from postcrash import control, integrate, models, vehicle
from postcrash.path import ReferencePath
from postcrash.takeover import steps_in

# The paper's Case 1 on the generalized model (DESIGN §3, Table 2).
VEHICLE = "paper"
MODEL = "generalized"
CONTROL = "paper-case1-generalized"
VX0, VY0, WZ0 = 30.0, 20.0, 0.0
SUBSTEP = 1e-3  # s
STEPS_PER_LOG = 10
MIN_SPEED = 1.0  # m/s, the default of DESIGN §3.5
STRAIGHT = ReferencePath.straight().table()  # the paper's path Y = 0
SHORT_S, LONG_S = 20.0, 200.0
STATE_X, STATE_Y = 3, 4  # in the state vector (vx, vy, wz, x, y, psi)

# Batch: each run's impact is perturbed a little around Case 1.
BATCH_SEED = 20240601
BATCH_DVY0 = 1.0  # m/s, vy0 uniform in VY0 ± this
BATCH_DWZ0 = 0.05  # rad/s, wz0 uniform in WZ0 ± this

# scipy settings.
RK45_RTOL, RK45_ATOL = 1e-8, 1e-8
REF_RTOL, REF_ATOL = 1e-10, 1e-10
# A tighter DOP853 run, only to show how accurate the reference itself is.
CHECK_RTOL, CHECK_ATOL = 1e-13, 1e-13

# Targets.
SINGLE_TARGET = 5e6  # sub-steps/s, one run on one core
BATCH_PER_THREAD = 0.8  # batch/single >= 0.8 per thread: 1.6x on 2 cores
LONG_SHORT_TARGET = 0.8  # 200 s rate / 20 s rate (this benchmark's own bar for "no slow-down")
SPEEDUP_TARGET = 10.0  # kernel vs solve_ivp RK45, wall time of the 20 s run
TYRE_TARGET = 0.6  # fiala's sub-steps per second / the linear tyres'
TYRES = ("linear", "fiala", "pacejka")


@dataclass(frozen=True)
class Case:
    model: int
    params: np.ndarray  # (N_PARAMS,)
    params_tuple: tuple[float, ...]
    control: np.ndarray  # (N_CONTROL,)
    law: control.RecoveryLaw
    start: np.ndarray  # (6,) vx, vy, wz, x, y, psi


def case1(tyres: str = "linear") -> Case:
    veh = vehicle.PRESETS[VEHICLE]
    law = control.PRESETS[CONTROL]
    return Case(model=models.model_id(MODEL, tyres), params=veh.as_array(),
                params_tuple=veh.as_tuple(), control=law.as_array(veh.k_d, VX0), law=law,
                start=np.array([VX0, VY0, WZ0, 0.0, 0.0, 0.0], dtype=np.float64))


# ---------------------------------------------------------------- kernel, one run on one core


@dataclass
class SingleRun:
    """Buffers of one kernel run of n sub-steps, reused between repeats."""

    case: Case
    n: int
    state: np.ndarray
    out: np.ndarray

    @classmethod
    def make(cls, case: Case, n: int) -> SingleRun:
        out = integrate.new_log(n // STEPS_PER_LOG + 1)
        out.fill(np.nan)  # touch the pages before timing
        return cls(case, n, case.start.copy(), out)

    def time_once(self) -> float:
        self.state[:] = self.case.start
        c = self.case
        t0 = time.perf_counter()
        integrate.run_steps(self.state, 0, self.n, SUBSTEP, c.model, c.params, c.control,
                            np.zeros(control.N_CSTATE), STRAIGHT, MIN_SPEED, STEPS_PER_LOG,
                            self.out, 0)
        return time.perf_counter() - t0


# ---------------------------------------------------------------- kernel, batch on all threads


@dataclass
class Batch:
    n: int
    start: np.ndarray  # (N, 6)
    states: np.ndarray
    models: np.ndarray
    params: np.ndarray
    controls: np.ndarray
    min_speed: np.ndarray
    out: np.ndarray
    first_kinematic: np.ndarray

    @classmethod
    def make(cls, case: Case, runs: int, n: int) -> Batch:
        rng = np.random.default_rng(BATCH_SEED)
        start = np.tile(case.start, (runs, 1))
        start[:, 1] = VY0 + rng.uniform(-BATCH_DVY0, BATCH_DVY0, runs)
        start[:, 2] = WZ0 + rng.uniform(-BATCH_DWZ0, BATCH_DWZ0, runs)
        out = np.empty((runs, n // STEPS_PER_LOG + 1, integrate.N_LOG), dtype=np.float64)
        # Fresh pages are expensive on first touch (VMs return freed memory to the host).
        out.fill(np.nan)
        return cls(n=n, start=start, states=start.copy(),
                   models=np.full(runs, case.model, dtype=np.int64),
                   params=np.tile(case.params, (runs, 1)),
                   controls=np.tile(case.control, (runs, 1)),
                   min_speed=np.full(runs, MIN_SPEED, dtype=np.float64), out=out,
                   first_kinematic=np.empty(runs, dtype=np.int64))

    @property
    def runs(self) -> int:
        return self.states.shape[0]

    def time_once(self) -> float:
        self.states[:] = self.start
        t0 = time.perf_counter()
        integrate.integrate_batch(self.states, self.n, SUBSTEP, self.models, self.params,
                                  self.controls, np.zeros((self.runs, control.N_CSTATE)),
                                  STRAIGHT, self.min_speed, STEPS_PER_LOG, self.out,
                                  self.first_kinematic, np.empty(self.runs, dtype=np.int64))
        return time.perf_counter() - t0


# ---------------------------------------------------------------- scipy


def make_rhs(case: Case) -> Callable[[float, np.ndarray], np.ndarray]:
    """The ODE right-hand side from the package's compiled model and law, called from Python."""
    model, p, c = case.model, case.params_tuple, case.control

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        d, f = control.law(t, c)
        return np.array(models.derivative(model, y, d, f, p))

    return rhs


def rk45(case: Case, rhs: Callable[[float, np.ndarray], np.ndarray]) -> tuple[float, np.ndarray,
                                                                             int]:
    """(wall time, state at SHORT_S, RHS evaluations) of RK45 over [0, SHORT_S] in one span."""
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, SHORT_S), case.start, method="RK45", rtol=RK45_RTOL,
                    atol=RK45_ATOL)
    wall = time.perf_counter() - t0
    if not sol.success or not math.isclose(sol.t[-1], SHORT_S):
        raise RuntimeError(f"solve_ivp RK45 failed: {sol.message}")
    return wall, sol.y[:, -1].copy(), int(sol.nfev)


def window_edges(law: control.RecoveryLaw, t_end: float) -> list[float]:
    """0, the law's kinks (tau0..tau3, tau_c1, tau_c2) inside (0, t_end), and t_end."""
    kinks = (law.tau0, law.tau1, law.tau2, law.tau3, law.tau_c1, law.tau_c2)
    return sorted({0.0, t_end, *(t for t in kinks if 0.0 < t < t_end)})


def dop853_piecewise(case: Case, rhs: Callable[[float, np.ndarray], np.ndarray], rtol: float,
                     atol: float) -> np.ndarray:
    """State at SHORT_S by DOP853, restarted at each window edge of the control law."""
    y = case.start.copy()
    edges = window_edges(case.law, SHORT_S)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp DOP853 failed on [{a}, {b}]: {sol.message}")
        y = sol.y[:, -1].copy()
    return y


def position_error(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance in (x, y) of two states (vx, vy, wz, x, y, psi)."""
    return math.hypot(a[STATE_X] - b[STATE_X], a[STATE_Y] - b[STATE_Y])


# ---------------------------------------------------------------- report


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def row(label: str, figure: str, target: str = "", result: str = "") -> None:
    print(f"{label:<38} {figure:<22} {target:<30} {result}".rstrip())


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=positive_int, default=1024,
                    help="batch size for the all-cores measurement (default 1024; "
                         "~144 kB of log per run)")
    ap.add_argument("--repeats", type=positive_int, default=5,
                    help="rounds of measurements; each figure is the best round (default 5)")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    case = case1()
    n_short = steps_in(SHORT_S, SUBSTEP, "the short run")
    n_long = steps_in(LONG_S, SUBSTEP, "the long run")
    threads = numba.get_num_threads()

    short = SingleRun.make(case, n_short)
    long = SingleRun.make(case, n_long)
    batch = Batch.make(case, args.runs, n_short)
    rhs = make_rhs(case)

    tyred = {t: (SingleRun.make(case1(t), n_short), Batch.make(case1(t), args.runs, n_short))
             for t in TYRES}

    # Warm-up: compile (or load from numba's cache) every function with the timed argument types.
    t0 = time.perf_counter()
    SingleRun.make(case, 10).time_once()
    Batch.make(case, 2, 10).time_once()
    rhs(0.0, case.start)
    warmup = time.perf_counter() - t0
    tyre_best = {(t, kind): math.inf for t in TYRES for kind in ("single", "batch")}

    # Interleaved rounds, so that a burst of load on a shared machine hits all figures alike.
    best = {"short": math.inf, "long": math.inf, "batch": math.inf, "rk45": math.inf}
    rk45_state, rk45_nfev = case.start, 0
    for _ in range(args.repeats):
        best["short"] = min(best["short"], short.time_once())
        best["long"] = min(best["long"], long.time_once())
        best["batch"] = min(best["batch"], batch.time_once())
        wall, rk45_state, rk45_nfev = rk45(case, rhs)
        best["rk45"] = min(best["rk45"], wall)
        for t, (single, many) in tyred.items():
            tyre_best[t, "single"] = min(tyre_best[t, "single"], single.time_once())
            tyre_best[t, "batch"] = min(tyre_best[t, "batch"], many.time_once())

    t0 = time.perf_counter()
    reference = dop853_piecewise(case, rhs, REF_RTOL, REF_ATOL)
    check = dop853_piecewise(case, rhs, CHECK_RTOL, CHECK_ATOL)
    reference_wall = time.perf_counter() - t0

    rate_short = n_short / best["short"]
    rate_long = n_long / best["long"]
    rate_batch = args.runs * n_short / best["batch"]
    long_over_short = rate_long / rate_short
    batch_over_single = rate_batch / rate_short
    batch_target = BATCH_PER_THREAD * threads
    speedup = best["rk45"] / best["short"]
    err_kernel = position_error(short.state, reference)
    err_rk45 = position_error(rk45_state, reference)
    err_reference = position_error(reference, check)
    err_kernel_check = position_error(short.state, check)
    went_kinematic = int(np.count_nonzero(batch.first_kinematic >= 0))
    finite = bool(np.isfinite(batch.states).all())
    edges = window_edges(case.law, SHORT_S)

    print(f"postcrash kernel benchmark: Case 1 ({VEHICLE} vehicle, {MODEL} model, {CONTROL}),")
    print(f"  vx0 {VX0:g} m/s, vy0 {VY0:g} m/s, wz0 {WZ0:g} rad/s; RK4 sub-step "
          f"{SUBSTEP * 1e3:g} ms, log row every {STEPS_PER_LOG} sub-steps")
    print(f"  best of {args.repeats} interleaved rounds; warm-up (compile or cache load) "
          f"{warmup:.2f} s")
    print(f"  python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"numba {numba.__version__}, {threads} numba threads, {os.cpu_count()} CPUs")
    print()
    row("measurement", "figure", "target", "result")
    row("-" * 38, "-" * 22, "-" * 30, "------")
    print("1. one run on one core (run_steps)")
    row(f"   {SHORT_S:g} s run, {n_short} sub-steps", f"{rate_short / 1e6:.2f} M sub-steps/s",
        f">= {SINGLE_TARGET / 1e6:g} M sub-steps/s", verdict(rate_short >= SINGLE_TARGET))
    row(f"   {LONG_S:g} s run, {n_long} sub-steps", f"{rate_long / 1e6:.2f} M sub-steps/s")
    row(f"   rate {LONG_S:g} s / {SHORT_S:g} s", f"{long_over_short:.2f}",
        f">= {LONG_SHORT_TARGET:g} (no slow-down)", verdict(long_over_short >= LONG_SHORT_TARGET))
    row(f"   |vy|, |wz| at {LONG_S:g} s (flushed)",
        f"{abs(long.state[1]):.3g}, {abs(long.state[2]):.3g}")
    print(f"2. batch on all threads (integrate_batch; vy0 {VY0:g} ± {BATCH_DVY0:g} m/s, "
          f"wz0 {WZ0:g} ± {BATCH_DWZ0:g} rad/s)")
    row(f"   {args.runs} runs x {SHORT_S:g} s, {threads} threads",
        f"{rate_batch / 1e6:.2f} M sub-steps/s")
    row("   batch / single", f"{batch_over_single:.2f}x",
        f">= {batch_target:.1f}x ({BATCH_PER_THREAD:g} x threads)",
        verdict(batch_over_single >= batch_target))
    row("   runs all finite / went kinematic", f"{'yes' if finite else 'NO'} / {went_kinematic}")
    print(f"3. wall time of the {SHORT_S:g} s run: scipy solve_ivp (one span) vs the kernel")
    row(f"   RK45 rtol {RK45_RTOL:g}, atol {RK45_ATOL:g}",
        f"{best['rk45'] * 1e3:.2f} ms, {rk45_nfev} RHS")
    row(f"   kernel RK4, {SUBSTEP * 1e3:g} ms (run_steps)", f"{best['short'] * 1e3:.2f} ms")
    row("   speed-up kernel / solve_ivp", f"{speedup:.1f}x", f">= {SPEEDUP_TARGET:g}x",
        verdict(speedup >= SPEEDUP_TARGET))
    print(f"4. position error at {SHORT_S:g} s against DOP853 rtol {REF_RTOL:g} atol {REF_ATOL:g},")
    print(f"   restarted at t = {', '.join(f'{t:g}' for t in edges)}")
    row(f"   kernel RK4, {SUBSTEP * 1e3:g} ms", f"{err_kernel:.2e} m")
    row(f"   solve_ivp RK45, rtol {RK45_RTOL:g}", f"{err_rk45:.2e} m", "kernel error smaller",
        verdict(err_kernel < err_rk45))
    row(f"   reference vs DOP853 rtol {CHECK_RTOL:g}", f"{err_reference:.2e} m",
        "(the reference's own error)")
    row(f"   kernel vs DOP853 rtol {CHECK_RTOL:g}", f"{err_kernel_check:.2e} m")
    if err_kernel <= 2.0 * err_reference:
        print(f"   note: the kernel's error against the rtol {REF_RTOL:g} reference is that "
              f"reference's own error,\n   an upper bound only (both references took "
              f"{reference_wall:.2f} s)")
    print(f"5. tyres (model.tyres; the same {SHORT_S:g} s Case 1 run, friction 1): sub-steps/s "
          "and the ratio to the paper's linear tyres")
    for kind, runs in (("single", 1), ("batch", args.runs)):
        linear = tyre_best["linear", kind]
        for t in TYRES:
            rate = runs * n_short / tyre_best[t, kind]
            ratio = linear / tyre_best[t, kind]
            target = f">= {TYRE_TARGET:g}x linear" if t == "fiala" else ""
            result = verdict(ratio >= TYRE_TARGET) if t == "fiala" else ""
            row(f"   {t}, {'one run' if kind == 'single' else f'batch of {runs}'}",
                f"{rate / 1e6:.2f} M/s, {ratio:.2f}x", target, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
