"""Benchmark of the whole ``postcrash run`` process: a SUMO scenario with its impact against the
same with ``--set collision.enabled=false``, each a fresh process timed from outside (imports,
the simulation, the run folder's outputs and run.png included), interleaved in rounds so that a
busy spell on a shared machine hits both alike. Prints the best and the median wall time of
each and their ratios side by side (target: at most 1.2), and the same for the processes' CPU
time (user + system), which a busy machine disturbs less.

Run:  python scripts/bench_process.py [--scenario scenarios/sumo_case1.toml] [--rounds 5]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
POSTCRASH = Path(sys.executable).with_name("postcrash")
TARGET_RATIO = 1.2
VARIANTS = {"baseline": ["--set", "collision.enabled=false"], "impact": []}


def _cpu_s() -> float:
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


def timed_run(scenario: Path, extra: list[str], folder: Path) -> tuple[float, float]:
    """Wall and CPU time of one fresh ``postcrash run`` process writing ``folder``."""
    command = [str(POSTCRASH), "run", str(scenario), "-o", str(folder), *extra]
    cpu, start = _cpu_s(), time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")
    return wall, _cpu_s() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "sumo_case1.toml")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench_process_"))
    times: dict[str, list[tuple[float, float]]] = {v: [] for v in VARIANTS}
    try:
        # One untimed run of each first: numba's cache and the OS's file cache warm.
        for variant, extra in VARIANTS.items():
            timed_run(args.scenario, extra, scratch / f"warm_{variant}")
        for k in range(args.rounds):
            # Alternate which goes first, so neither always follows the other.
            order = list(VARIANTS) if k % 2 == 0 else list(VARIANTS)[::-1]
            for variant in order:
                folder = scratch / f"{variant}_{k}"
                times[variant].append(timed_run(args.scenario, VARIANTS[variant], folder))
                shutil.rmtree(folder)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"postcrash run, whole process: {args.scenario.name}, {args.rounds} interleaved "
          "rounds (fresh processes)\n")
    print(f"{'':11s} {'baseline [s]':>12s} {'impact [s]':>11s} {'ratio':>7s}  target")
    for clock, which in (("wall", 0), ("CPU", 1)):
        for name, pick in (("best", min), ("median", statistics.median)):
            base = pick(t[which] for t in times["baseline"])
            impact = pick(t[which] for t in times["impact"])
            verdict = "PASS" if impact / base <= TARGET_RATIO else "FAIL"
            print(f"{clock + ' ' + name:11s} {base:12.2f} {impact:11.2f} {impact / base:7.3f}  "
                  f"<= {TARGET_RATIO} {verdict}")
    print("\nwall time a round, baseline/impact [s]: "
          + "  ".join(f"{b[0]:.2f}/{i[0]:.2f}"
                      for b, i in zip(times["baseline"], times["impact"], strict=True)))


if __name__ == "__main__":
    main()
