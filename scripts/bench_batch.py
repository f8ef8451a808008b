"""Benchmark of model-backend batches: the whole ``postcrash batch`` against the kernel alone.

In one run: (1) the batch kernel's own rate, ``integrate.integrate_batch`` on the same 10,000
runs (20 s at 1 ms: 2e8 RK4 sub-steps) in the same chunks, nothing else; (2) ``postcrash batch``
of an experiment of those 10,000 runs (scenarios/experiments/impacts_case2.toml with runs =
10000), sampling, validation, metrics, Parquet parts, the merge, summary and figures included.
The batch runs twice: ``run_batch`` in this process, warm like the kernel before it (the rate
ratio, target >= 0.8), and the command in a new process (the wall time, target <= 30 s on 2
cores).

With ``--sumo``: instead, scenarios/experiments/sumo_density.toml (40 SUMO runs) with one
worker process and with two, side by side (target: two >= 1.7x faster).

Run:  python scripts/bench_batch.py [--runs 10000] [--workers 2] [--sumo]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba

from postcrash.batch import run_batch
from postcrash.batch.experiment import load_experiment
from postcrash.batch.runs import integrate_chunk, prepare_chunk

REPO = Path(__file__).resolve().parent.parent
EXPERIMENT = REPO / "scenarios" / "experiments" / "impacts_case2.toml"


def kernel_only(experiment_path: Path, workers: int) -> tuple[float, int]:
    """The kernel on the experiment's runs, in the batch's chunks (laid out as the batch lays
    them out, before the clock starts); returns (wall s, steps)."""
    experiment = load_experiment(experiment_path)
    numba.set_num_threads(workers)
    items = [experiment.item(r) for r in experiment.plan()]
    s0 = experiment.base
    steps = round(s0.duration / s0.substep)
    chunk = experiment.spec.chunk_size
    base = str(experiment.base_path.parent)
    warm = prepare_chunk(items[:1], "bench", base)
    integrate_chunk(warm)  # compile or load the kernel
    chunks = [prepare_chunk(items[i:i + chunk], "bench", base)
              for i in range(0, len(items), chunk)]
    start = time.perf_counter()
    for c in chunks:
        integrate_chunk(c)
        for g in c.groups:
            g.out = None
    return time.perf_counter() - start, steps * len(items)


def sumo_scaling() -> None:
    experiment = REPO / "scenarios" / "experiments" / "sumo_density.toml"
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "postcrash", "batch", str(experiment), "-o",
                            str(Path(tmp) / f"w{workers}"), "--workers", str(workers)],
                           check=True, stderr=subprocess.DEVNULL)
            walls[workers] = time.perf_counter() - start
    speedup = walls[1] / walls[2]
    print(f"postcrash batch, SUMO backend: {experiment.name} (40 runs)\n")
    print(f"1 worker   {walls[1]:8.1f} s")
    print(f"2 workers  {walls[2]:8.1f} s   speed-up {speedup:.2f}x  target >= 1.7: "
          f"{'PASS' if speedup >= 1.7 else 'FAIL'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sumo", action="store_true")
    args = parser.parse_args()
    if args.sumo:
        sumo_scaling()
        return
    with tempfile.TemporaryDirectory() as tmp:
        text = EXPERIMENT.read_text().replace("runs = 2000", f"runs = {args.runs}")
        text = text.replace('base = "../', f'base = "{EXPERIMENT.parent.parent}/')
        experiment = Path(tmp) / "bench.toml"
        experiment.write_text(text)
        kernel_s, steps = kernel_only(experiment, args.workers)
        start = time.perf_counter()
        run_batch(experiment, Path(tmp) / "in_process", args.workers)
        in_process_s = time.perf_counter() - start
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "postcrash", "batch", str(experiment), "-o",
                        str(Path(tmp) / "out"), "--workers", str(args.workers)], check=True,
                       stderr=subprocess.DEVNULL)
        batch_s = time.perf_counter() - start
    print(f"postcrash batch benchmark: {args.runs} runs of 20 s at 1 ms ({steps:.3g} RK4 "
          f"sub-steps), {args.workers} workers\n")
    print(f"kernel alone         {kernel_s:7.2f} s   {steps / kernel_s / 1e6:6.2f} M sub-steps/s")
    print(f"run_batch            {in_process_s:7.2f} s   {steps / in_process_s / 1e6:6.2f} M "
          "sub-steps/s  (this process: sampling, validation, metrics, Parquet, figures)")
    print(f"postcrash batch      {batch_s:7.2f} s   {steps / batch_s / 1e6:6.2f} M sub-steps/s  "
          "(the command: a new process, its imports and kernel load too)")
    ratio = kernel_s / in_process_s
    verdict = "PASS" if ratio >= 0.8 else "FAIL"
    print(f"run_batch / kernel   {ratio:7.2f}     target >= 0.8: {verdict}  "
          f"(the command: {kernel_s / batch_s:.2f})")
    print(f"batch wall           {batch_s:7.2f} s   target <= 30 s: "
          f"{'PASS' if batch_s <= 30 else 'FAIL'}")


if __name__ == "__main__":
    main()
