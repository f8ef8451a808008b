"""Benchmark of QP solvers on the model-predictive controller's own QPs (DESIGN §3.12): the
QPs of one run of ``scenarios/side_impact.toml`` under ``control.kind = "mpc"`` (recorded as
the planner solved them with PIQP), each solved again by every solver installed among PIQP,
Clarabel, OSQP and DAQP (dense), one at a time, on one core: per-solve median and p99 wall
time, the QPs solved, and the largest difference of each optimum from PIQP's.

PIQP is given the planner's form (equalities, two-sided inequalities, boxes) and updated in
place as the planner does; Clarabel its cones (built each solve: it takes no update); OSQP
one stacked constraint matrix, updated in place, warm-started; DAQP the dense matrices.

Run:  python scripts/bench_qp.py [--duration 10]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
import tomllib
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from postcrash.runner import model_takeover  # noqa: E402
from postcrash.scenario import validate  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def record(duration: float):
    """(the planner's constant matrices, its QPs: (c, A's data, h_l, h_u, x_l, x_u))."""
    data = tomllib.loads((REPO / "scenarios" / "side_impact.toml").read_text())
    data["duration"] = duration
    data["control"] = {"kind": "mpc"}
    takeover = model_takeover(validate(data, "bench_qp", base=REPO / "scenarios"))
    planner = takeover.planner
    planner.recorded = []
    takeover.advance_steps(round(duration / takeover.substep))
    return planner, planner.recorded


def _eq(planner, data):
    eq = planner.layout.eq.copy()
    eq.data = data
    return eq


def piqp_solve(planner, qps):
    import piqp

    lay = planner.layout
    solver, times, optima = None, [], []
    zeros = np.zeros(lay.eq.shape[0])
    for c, a, hl, hu, xl, xu in qps:
        start = time.perf_counter()
        if solver is None:
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            solver.settings.num_threads = 1  # as the planner has it
            solver.setup(planner.p_matrix, c, _eq(planner, a), zeros, lay.g, hl, hu, xl, xu)
        else:
            solver.update(c=c, A=_eq(planner, a), h_l=hl, h_u=hu, x_l=xl, x_u=xu)
        ok = solver.solve() == piqp.PIQP_SOLVED
        times.append(time.perf_counter() - start)
        optima.append(solver.result.info.primal_obj if ok else np.nan)
    return times, optima


def _stacked(planner, a, hl, hu, xl, xu):
    """One constraint matrix l ≤ M z ≤ u: equalities, inequalities, boxes (finite rows)."""
    lay = planner.layout
    box = np.isfinite(xl) | np.isfinite(xu)
    m = sp.vstack([_eq(planner, a), lay.g, sp.eye(lay.nz, format="csr")[box]]).tocsc()
    zeros = np.zeros(lay.eq.shape[0])
    return m, np.concatenate([zeros, hl, xl[box]]), np.concatenate([zeros, hu, xu[box]])


def osqp_solve(planner, qps):
    import osqp

    solver, times, optima = None, [], []
    for c, a, hl, hu, xl, xu in qps:
        m, lo, hi = _stacked(planner, a, hl, hu, xl, xu)
        start = time.perf_counter()
        if solver is None:
            solver = osqp.OSQP()
            solver.setup(P=sp.triu(planner.p_matrix, format="csc"), q=c, A=m, l=lo, u=hi,
                         verbose=False, polishing=True, eps_abs=1e-5, eps_rel=1e-5,
                         max_iter=20000, adaptive_rho_interval=25)
        else:
            solver.update(q=c, l=lo, u=hi, Ax=m.data)
        result = solver.solve()
        times.append(time.perf_counter() - start)
        optima.append(result.info.obj_val if result.info.status_val == 1 else np.nan)
    return times, optima


def clarabel_solve(planner, qps):
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    times, optima = [], []
    for c, a, hl, hu, xl, xu in qps:
        start = time.perf_counter()
        m, lo, hi = _stacked(planner, a, hl, hu, xl, xu)
        m = m.tocsr()
        eq = lo == hi
        up, down = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
        cones = sp.vstack([m[eq], m[up], -m[down]]).tocsc()
        b = np.concatenate([hi[eq], hi[up], -lo[down]])
        solution = clarabel.DefaultSolver(
            sp.triu(planner.p_matrix, format="csc"), c, cones, b,
            [clarabel.ZeroConeT(int(eq.sum())),
             clarabel.NonnegativeConeT(int(up.sum() + down.sum()))], settings).solve()
        times.append(time.perf_counter() - start)
        optima.append(solution.obj_val if str(solution.status) == "Solved" else np.nan)
    return times, optima


def daqp_solve(planner, qps):
    import daqp

    times, optima = [], []
    h = planner.p_matrix.toarray()
    for c, a, hl, hu, xl, xu in qps:
        start = time.perf_counter()
        m, lo, hi = _stacked(planner, a, hl, hu, xl, xu)
        sense = np.where(lo == hi, 5, 0).astype(np.int32)
        _, value, flag, _ = daqp.solve(h, c, m.toarray(), np.where(np.isfinite(hi), hi, 1e30),
                                       np.where(np.isfinite(lo), lo, -1e30), sense)
        times.append(time.perf_counter() - start)
        optima.append(value if flag == 1 else np.nan)
    return times, optima


SOLVERS = {"piqp": piqp_solve, "clarabel": clarabel_solve, "osqp": osqp_solve,
           "daqp (dense)": daqp_solve}
MODULES = {"piqp": "piqp", "clarabel": "clarabel", "osqp": "osqp", "daqp (dense)": "daqp"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="s of the run recorded")
    args = parser.parse_args()
    planner, qps = record(args.duration)
    print(f"{len(qps)} QPs of {planner.layout.nz} variables, {planner.layout.eq.shape[0]} "
          f"equalities, {planner.layout.m} inequalities")
    reference = None
    for name, solve in SOLVERS.items():
        if importlib.util.find_spec(MODULES[name]) is None:
            print(f"{name:14s} not installed")
            continue
        times, optima = solve(planner, qps)
        ms = 1e3 * np.array(times)
        optima = np.array(optima)
        reference = optima if reference is None else reference
        both = np.isfinite(optima) & np.isfinite(reference)
        diff = np.max(np.abs(optima[both] - reference[both])) if both.any() else np.nan
        print(f"{name:14s} solved {np.isfinite(optima).sum()}/{len(qps)}  median "
              f"{np.median(ms):.2f} ms  p99 {np.percentile(ms, 99):.2f} ms  "
              f"largest |optimum - piqp's| {diff:.2g}")


if __name__ == "__main__":
    main()
