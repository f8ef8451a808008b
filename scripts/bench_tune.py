"""Benchmark of ``control.kind = "tuned"``: the paper's law tuned at the impact.

(1) ``postcrash tune`` on each of the paper's four scenarios, each in a new process (the
    numba cache warmed first): the starting preset's cost, the tuned cost, the wall time
    (target: no worse than the preset, <= 5 s on 2 cores).
(2) Over the impact envelope at 30 m/s (vy0 in [0, 20] m/s, wz0 in [-0.4, 0.4] rad/s, random
    impacts, scenarios/paper_case2_generalized.toml): the fraction the tuned law recovers,
    run at 1 ms (target >= 95 %), beside the fixed Case 2 preset's.
(3) ``postcrash batch`` of 50 tuned runs of that envelope: the wall time a run (target
    <= 1 s on 2 cores).
With ``--mismatch``, also (4): the laws tuned on "generalized" run on "reference_3dof" at
the same impacts: the fraction that still recovers.

Run:  python scripts/bench_tune.py [--impacts 200] [--batch-runs 50] [--workers 2] [--mismatch]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from postcrash.runner import run_scenario
from postcrash.scenario import read_toml, validate

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
PAPER = [f"paper_case{c}_{m}.toml" for c in (1, 2) for m in ("generalized", "reference")]
ENVELOPE_BASE = SCENARIOS / "paper_case2_generalized.toml"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "postcrash", *map(str, args)],
                          capture_output=True, text=True, check=True)


def paper_cases(tmp: Path) -> None:
    cli("tune", SCENARIOS / PAPER[0], "-o", tmp / "warm")  # compiles into the cache if cold
    print("(1) postcrash tune on the paper's scenarios (new process each, warm numba cache)")
    for name in PAPER:
        start = time.perf_counter()
        cli("tune", SCENARIOS / name, "-o", tmp / name)
        wall = time.perf_counter() - start
        record = json.loads((tmp / name / "tune.json").read_text())
        run = record["run"]
        print(f"    {name:34s} cost {record['cost_start_s']:6.3f} s (Table 2) -> "
              f"{record['cost_s']:6.3f} s tuned; at 1 ms recovered "
              f"{'yes' if run['recovered'] else 'no'} after {run['time_to_recovery_s']} s; "
              f"search {record['wall_s']:.2f} s, command {wall:.2f} s wall")


def impacts(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.0, 20.0, n), rng.uniform(-0.4, 0.4, n)])


def envelope_data(vy0: float, wz0: float, control: dict, model: str = "generalized") -> dict:
    base = read_toml(ENVELOPE_BASE)
    return {**base, "model": {"name": model},
            "collision": {**base["collision"], "vy0": float(vy0), "wz0": float(wz0)},
            "control": control}


def envelope(n: int, mismatch: bool) -> None:
    tuned = preset = crossed = 0
    start = time.perf_counter()
    for vy0, wz0 in impacts(n):
        scenario = validate(envelope_data(vy0, wz0, {"kind": "tuned"}), "bench")
        tuned += bool(run_scenario(scenario).metrics["recovered"])
        fixed = validate(envelope_data(vy0, wz0, {"preset": "paper-case2-generalized"}),
                         "bench")
        preset += bool(run_scenario(fixed).metrics["recovered"])
        if mismatch:  # tuned on design_model, run on the scenario's model
            other = validate(envelope_data(vy0, wz0, {"kind": "tuned",
                                                      "design_model": "generalized"},
                                           "reference_3dof"), "bench")
            crossed += bool(run_scenario(other).metrics["recovered"])
    wall = (time.perf_counter() - start) / n
    print(f"(2) {n} random impacts, vy0 in [0, 20] m/s, wz0 in [-0.4, 0.4] rad/s at 30 m/s, "
          f"run at 1 ms: tuned recovers {tuned / n:.1%}, the fixed Case 2 preset {preset / n:.1%}"
          f" ({wall:.2f} s an impact here)")
    if mismatch:
        print(f"(4) the same laws tuned on generalized, run on reference_3dof: recovers "
              f"{crossed / n:.1%}")


def batch(tmp: Path, runs: int, workers: int) -> None:
    experiment = tmp / "tuned.toml"
    experiment.write_text(
        f'base = "{ENVELOPE_BASE}"\nruns = {runs}\nseed = 2024\n\n[vary]\n'
        '"control.kind" = {grid = ["tuned"]}\n'
        '"collision.vy0" = {uniform = [0.0, 20.0]}\n'
        '"collision.wz0" = {uniform = [-0.4, 0.4]}\n')
    start = time.perf_counter()
    cli("batch", experiment, "-o", tmp / "batch", "--workers", str(workers))
    wall = time.perf_counter() - start
    summary = json.loads((tmp / "batch" / "summary.json").read_text())
    print(f"(3) postcrash batch of {runs} tuned runs, --workers {workers}: {wall:.1f} s wall, "
          f"{wall / runs:.2f} s a run; recovered {summary['recovered_fraction']:.1%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impacts", type=int, default=200)
    parser.add_argument("--batch-runs", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--mismatch", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-tune-") as tmp:
        paper_cases(Path(tmp))
        batch(Path(tmp), args.batch_runs, args.workers)
    envelope(args.impacts, args.mismatch)


if __name__ == "__main__":
    main()
