"""Benchmark of what a batch's SUMO run writes and where its time goes: ``postcrash batch`` of
scenarios/experiments/multi_event.toml cut to ``--runs`` runs (every run from SUMO's start):
wall time, each run's mean ``wall_s`` and the shares of it in SUMO, the kernel, the contacts
and the adapter, and with ``--keep`` the bytes of a run folder and of its FCD.

Run:  python scripts/bench_batch_outputs.py [--runs 8] [--workers 2] [--keep] [-o DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

from bench_warmup import cut_experiment
from postcrash.batch import run_batch

COSTS = ("sumo_s", "kernel_s", "contacts_s", "adapter_s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--keep", action="store_true", help="keep_runs: run folders, FCD")
    parser.add_argument("-o", type=Path, default=None, help="folder (default: a temporary one)")
    args = parser.parse_args()
    folder = args.o or Path(tempfile.mkdtemp(prefix="bench-outputs-"))
    folder.mkdir(parents=True, exist_ok=True)
    path = cut_experiment(folder, args.runs, warmup=False, keep=args.keep)
    start = time.perf_counter()
    run_batch(path, folder / "batch", workers=args.workers)
    wall = time.perf_counter() - start
    rows = pq.read_table(folder / "batch" / "results.parquet").to_pylist()
    n = len(rows)
    print(f"{n} runs in {wall:.1f} s on {args.workers} workers; mean wall_s "
          f"{sum(r['wall_s'] for r in rows) / n:.2f} s")
    for key in COSTS:
        if rows[0].get(key) is not None:
            share = sum(r[key] / r["wall_s"] for r in rows) / n
            print(f"  {key}: mean {sum(r[key] for r in rows) / n:.2f} s, {share:.1%} of wall_s")
    runs = sorted((folder / "batch" / "runs").glob("*"))
    if runs:
        total = sum(f.stat().st_size for d in runs for f in d.iterdir()) / len(runs)
        fcd = sum((d / "fcd.parquet").stat().st_size for d in runs) / len(runs)
        print(f"  a run folder {total / 1e6:.2f} MB, its fcd.parquet {fcd / 1e6:.2f} MB")
    print(f"folder: {folder}")


if __name__ == "__main__":
    main()
