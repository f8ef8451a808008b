"""The properties every impact of a batch must have (DESIGN §3.9), checked on its records.

Reads an experiment's ``results.parquet`` (its runs' ``collisions_json``) and prints, over every
impact of every run:

- linear and angular momentum (about the world's origin) before and after the first impulse, the
  largest relative change (target: 1e-9);
- the energy each impact takes out: none may add any;
- ``scene.check``: each record against ``impact.solve`` recomputed on the two vehicles' states as
  the record gives them (target: 1e-9 m/s);
- the distribution of the runs' deepest overlap between two vehicles (``max_penetration_m``,
  target: at most 0.15 m), the runs' outcomes, and runs per second of the batch (its workers'
  wall time, and the whole batch's when ``--wall`` gives it).

Exit status 1 when a target is missed.

Run:  python scripts/check_impacts.py RESULTS_FOLDER [--wall SECONDS]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from postcrash.scene import check, momentum

MOMENTUM_TOLERANCE = 1e-9
SOLVE_TOLERANCE = 1e-9
PENETRATION_M = 0.15


def relative(before: float, after: float, scale: float) -> float:
    return abs(after - before) / max(abs(before), scale)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--wall", type=float, help="the batch's wall time, s")
    args = parser.parse_args()
    rows = pq.read_table(args.folder / "results.parquet").to_pylist()
    finished = [r for r in rows if r["status"] != "error"]
    records = [c for r in finished for c in json.loads(r["collisions_json"] or "[]")]
    linear = angular = solve = 0.0
    gained = 0
    for r in records:
        (px0, py0, l0), (px1, py1, l1) = momentum(r, False), momentum(r, True)
        scale = (r["a_mass_kg"] + r["b_mass_kg"]) * 1.0  # a 1 m/s momentum
        linear = max(linear, relative(px0, px1, scale), relative(py0, py1, scale))
        lever = max(abs(r["a_x"]), abs(r["a_y"]), 1.0)
        angular = max(angular, relative(l0, l1, scale * lever))
        solve = max(solve, check(r))
        gained += r["energy_loss_j"] < 0.0 or r["total_energy_loss_j"] < 0.0
    depth = np.array([r["max_penetration_m"] for r in finished if r["max_penetration_m"]
                      is not None])
    ok = (linear <= MOMENTUM_TOLERANCE and angular <= MOMENTUM_TOLERANCE and gained == 0
          and solve <= SOLVE_TOLERANCE and (not len(depth) or depth.max() <= PENETRATION_M))
    print(f"{args.folder}: {len(rows)} runs ({len(rows) - len(finished)} errors), "
          f"{len(records)} impacts ({sum(r['impact'] == 'secondary' for r in records)} "
          "secondary)")
    print(f"  linear momentum, largest relative change:  {linear:.2e} (<= {MOMENTUM_TOLERANCE})")
    print(f"  angular momentum, largest relative change: {angular:.2e} (<= {MOMENTUM_TOLERANCE})")
    print(f"  impacts that gained energy: {gained}")
    print(f"  records against impact.solve on their states: {solve:.2e} m/s "
          f"(<= {SOLVE_TOLERANCE})")
    if len(depth):
        p50, p90, p99 = np.percentile(depth, [50, 90, 99])
        print(f"  deepest overlap a run [m]: median {p50:.4f}, p90 {p90:.4f}, p99 {p99:.4f}, "
              f"max {depth.max():.4f} (<= {PENETRATION_M}); "
              f"{int((depth == 0).sum())} runs none")
    print(f"  outcomes of the egos: {dict(Counter(r['outcome'] for r in finished))}")
    print(f"  statuses: {dict(Counter(r['status'] for r in rows))}")
    wall = sum(r["wall_s"] for r in rows)
    print(f"  runs per second: {len(rows) / wall:.3f} a worker (mean run {wall / len(rows):.1f} s)"
          + (f", {len(rows) / args.wall:.3f} the whole batch" if args.wall else ""))
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
