"""Benchmark of the control kinds in the batch kernel, side by side in one run.

The same 1000 impacts of the envelope (vy0 in [0, 20] m/s, wz0 in [-0.4, 0.4] rad/s at 30 m/s;
20 s at 1 ms, the paper's vehicle and generalized model, ``--tyres``) through
``integrate.integrate_batch`` once a kind, best of interleaved rounds (these machines are shared
and noisy). Prints runs a second and the ratio to the paper's heuristic law (target for
feedback: >= 0.5), and feedback and brake with their wheel brakes (ESC, DESIGN §3.10) against
without (target for feedback: >= 0.7).

Run:  python scripts/bench_control.py [--runs 1000] [--rounds 3] [--tyres fiala]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from postcrash import integrate, models
from postcrash.control import PRESETS, ControlSpec, pack
from postcrash.path import ReferencePath
from postcrash.vehicle import PRESETS as VEHICLES

# A kind, and "+wb" with its wheel brakes; without, none.
KINDS = ("none", "heuristic", "brake", "brake+wb", "feedback", "feedback+wb")
SUBSTEP, DURATION, PER_LOG = 1e-3, 20.0, 10
FEEDBACK_TARGET = 0.5
WHEEL_BRAKES_TARGET = 0.7


def arrays(kind: str, runs: int, tyres: str) -> tuple:
    rng = np.random.default_rng(2024)
    vehicle = VEHICLES["paper"]
    path = ReferencePath.straight()
    name, _, brakes = kind.partition("+")
    spec = ControlSpec(kind=name, law=PRESETS["paper-case2-generalized"],
                       wheel_brakes=bool(brakes) if name in ("brake", "feedback") else None)
    c, cs = pack(spec, vehicle=vehicle, model="generalized", vx0=30.0, substep=SUBSTEP,
                 path=path, tyres=tyres)
    start = np.zeros((runs, 6))
    start[:, 0] = 30.0
    start[:, 1] = rng.uniform(0.0, 20.0, runs)
    start[:, 2] = rng.uniform(-0.4, 0.4, runs)
    return (start, np.full(runs, models.model_id("generalized", tyres), dtype=np.int64),
            np.tile(vehicle.as_array(), (runs, 1)), np.tile(c, (runs, 1)),
            np.tile(cs, (runs, 1)), path.table(), np.ones(runs))


def time_kind(a: tuple, steps: int, out: np.ndarray) -> float:
    start, model_ids, params, controls, cstates, path, min_speed = a
    states, cs = start.copy(), cstates.copy()
    first = np.empty(len(states), dtype=np.int64)
    diverged = np.empty(len(states), dtype=np.int64)
    t0 = time.perf_counter()
    integrate.integrate_batch(states, steps, SUBSTEP, model_ids, params, controls, cs, path,
                              min_speed, PER_LOG, out, first, diverged)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--tyres", choices=list(models.TYRE_IDS), default="linear")
    args = parser.parse_args()
    steps = round(DURATION / SUBSTEP)
    out = np.empty((args.runs, steps // PER_LOG + 1, integrate.N_LOG))
    out.fill(0.0)
    data = {kind: arrays(kind, args.runs, args.tyres) for kind in KINDS}
    for kind in KINDS:  # compile or load, and warm
        a = data[kind]
        time_kind(tuple(x[:2] if isinstance(x, np.ndarray) and x.ndim and x is not a[5]
                        else x for x in a), 100, out[:2, :11])
    best = dict.fromkeys(KINDS, float("inf"))
    for _ in range(args.rounds):
        for kind in KINDS:
            best[kind] = min(best[kind], time_kind(data[kind], steps, out))
    print(f"{args.runs} runs x {DURATION:g} s at {SUBSTEP * 1e3:g} ms, {args.tyres} tyres, "
          f"{numba.get_num_threads()} numba threads, best of {args.rounds} interleaved rounds")
    print(f"{'kind':10s} {'wall s':>8s} {'runs/s':>9s} {'M sub-steps/s':>14s} {'/ heuristic':>12s}")
    for kind in KINDS:
        rate = args.runs / best[kind]
        ratio = best["heuristic"] / best[kind]
        print(f"{kind:10s} {best[kind]:8.3f} {rate:9.1f} {rate * steps / 1e6:14.2f} "
              f"{ratio:12.2f}")
    ratio = best["heuristic"] / best["feedback"]
    verdict = "PASS" if ratio >= FEEDBACK_TARGET else "FAIL"
    print(f"feedback / heuristic runs per second: {ratio:.2f} (target >= {FEEDBACK_TARGET}) "
          f"{verdict}")
    for kind in ("brake", "feedback"):
        ratio = best[kind] / best[f"{kind}+wb"]
        verdict = "PASS" if ratio >= WHEEL_BRAKES_TARGET else "FAIL"
        print(f"{kind} with wheel brakes / without, runs per second: {ratio:.2f} "
              f"(target >= {WHEEL_BRAKES_TARGET}) " + (verdict if kind == "feedback" else ""))


if __name__ == "__main__":
    main()
