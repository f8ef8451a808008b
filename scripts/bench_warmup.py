"""Benchmark of SUMO's warm-up once: ``postcrash batch`` of scenarios/experiments/
multi_event.toml cut to ``--runs`` runs (a quarter a controller), every run from SUMO's start
(``sumo.warmup = "cold"``), forked from a warm process (``"fork"``) and, with ``--modes``,
from SUMO's saved state (``"state"``), side by side on the same workers: wall time, runs per
second and their ratio to cold. With ``--compare``, each run's results row (every metric, its
collisions) against the cold run's; with ``--keep`` too, every run's collisions.parquet and
fcd.parquet rows from the impact on.

With ``--before REV`` the same cut runs first on a worktree of that commit (its own code, no
``sumo.warmup`` key: what the batch cost before), and every mode's runs per second is given
against it too.

With ``--repeat N`` every mode (and the commit before) runs N times, interleaved, so that a
shared machine's drift falls on all of them alike; their medians are compared, and each
repetition's ratio is printed too.

Run:  python scripts/bench_warmup.py [--runs 40] [--workers 2] [--modes cold,fork,state]
          [--keep] [--compare] [--before 75ac05c] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.compute as pc
import pyarrow.parquet as pq

from postcrash.batch import run_batch
from postcrash.batch.store import TIMING_COLUMNS

REPO = Path(__file__).resolve().parent.parent
EXPERIMENT = REPO / "scenarios" / "experiments" / "multi_event.toml"
BASE = REPO / "scenarios" / "sumo_multi_event.toml"
CONTROLLERS = 4  # the experiment's control.kind grid


def cut_experiment(folder: Path, runs: int, warmup: str | None, keep: bool,
                   name: str | None = None) -> Path:
    """A copy of the experiment in ``folder``: ``runs`` runs in all, its base with
    ``sumo.warmup`` set (None: no such key), the base's files by their absolute paths."""
    base = BASE.read_text().replace('"../networks/', f'"{REPO}/networks/')
    if warmup is not None:
        base = base.replace("[sumo]\n", f'[sumo]\nwarmup = "{warmup}"\n', 1)
    name = name or warmup
    (folder / f"base_{name}.toml").write_text(base)
    text = EXPERIMENT.read_text()
    text = text.replace('base = "../sumo_multi_event.toml"', f'base = "base_{name}.toml"')
    text = re.sub(r"^runs = \d+", f"runs = {max(1, runs // CONTROLLERS)}", text, flags=re.M)
    if keep:
        text = text.replace("[vary]", "keep_runs = true\n\n[vary]", 1)
    path = folder / f"experiment_{name}.toml"
    path.write_text(text)
    return path


def timed(path: Path, target: Path, workers: int) -> tuple[float, int]:
    start = time.perf_counter()
    result = run_batch(path, target, workers=workers)
    return time.perf_counter() - start, result.get("runs", 0) or _rows(target)


def timed_at(rev: str, path: Path, target: Path, workers: int) -> float:
    """The batch on a worktree of ``rev`` (its plugin/ first on the path), in a process of
    its own."""
    with tempfile.TemporaryDirectory(prefix="bench-before-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(tree),
                        rev], check=True)
        try:
            code = ("import sys; from pathlib import Path; from postcrash.batch import "
                    "run_batch; run_batch(Path(sys.argv[1]), Path(sys.argv[2]), "
                    "workers=int(sys.argv[3]))")
            env = {**os.environ, "PYTHONPATH": str(tree / "plugin")}
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code, str(path), str(target), str(workers)],
                           check=True, env=env)
            return time.perf_counter() - start
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                            str(tree)], check=True)


def _rows(target: Path) -> int:
    return pq.read_metadata(target / "results.parquet").num_rows


def compare(cold: Path, warm: Path) -> dict:
    """Each run's results row warm against cold (every metric and its collisions_json; not
    its timings): how many runs differ, in which columns, the largest numeric difference;
    where the run folders were kept, their collisions.parquet and fcd.parquet from the
    impact on."""
    rows = {}
    for name, target in (("cold", cold), ("warm", warm)):
        table = pq.read_table(target / "results.parquet").drop_columns(list(TIMING_COLUMNS))
        rows[name] = {r["run_id"]: r for r in table.to_pylist()}
    differing, columns, largest = [], set(), 0.0
    for run_id, a in rows["cold"].items():
        b = rows["warm"].get(run_id, {})
        bad = []
        for key, x in a.items():
            y = b.get(key)
            if isinstance(x, float) and isinstance(y, float):
                largest = max(largest, abs(x - y))
                if abs(x - y) > 1e-9:
                    bad.append(key)
            elif x != y:
                bad.append(key)
        for table in ("collisions.parquet", "fcd.parquet"):
            a_path, b_path = cold / "runs" / run_id / table, warm / "runs" / run_id / table
            if a_path.exists() or b_path.exists():
                difference = _table_difference(a_path, b_path, rows["cold"][run_id]["time"]
                                               if "time" in a else None)
                if difference is None or difference > 1e-9:
                    bad.append(table)
                else:
                    largest = max(largest, difference)
        if bad:
            differing.append(run_id)
            columns.update(bad)
    return {"runs": len(rows["cold"]), "differing_runs": differing,
            "differing_columns": sorted(columns), "largest_difference": largest}


def _table_difference(a: Path, b: Path, since: float | None) -> float | None:
    """The largest difference of two tables' numeric cells from ``since`` on (a ``time``
    column), None if their rows or other cells differ."""
    if not (a.exists() and b.exists()):
        return None
    x, y = pq.read_table(a), pq.read_table(b)
    if since is not None and "time" in x.column_names:
        x = x.filter(pc.greater_equal(x["time"], since - 1e-9))
        y = y.filter(pc.greater_equal(y["time"], since - 1e-9))
    if x.schema != y.schema or x.num_rows != y.num_rows:
        return None
    largest = 0.0
    for name in x.column_names:
        p, q = x[name].to_pylist(), y[name].to_pylist()
        for u, v in zip(p, q, strict=True):
            if isinstance(u, float) and isinstance(v, float):
                largest = max(largest, abs(u - v))
            elif u != v:
                return None
    return largest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--modes", default="cold,fork", help="sumo.warmup values, cold first")
    parser.add_argument("--keep", action="store_true", help="keep_runs: run folders, FCD")
    parser.add_argument("--compare", action="store_true")
    parser.add_argument("-o", type=Path, default=None, help="folder (default: a temporary one)")
    parser.add_argument("--before", metavar="REV", help="the same batch on this commit first")
    parser.add_argument("--repeat", type=int, default=1,
                        help="interleaved repetitions of every mode; medians are compared")
    args = parser.parse_args()
    folder = args.o or Path(tempfile.mkdtemp(prefix="bench-warmup-"))
    folder.mkdir(parents=True, exist_ok=True)
    modes = args.modes.split(",")
    names = (["before"] if args.before else []) + modes
    walls: dict[str, list[float]] = {name: [] for name in names}
    counts: dict[str, int] = {}
    for rep in range(args.repeat):  # interleaved: the machine's drift falls on every mode
        suffix = "" if rep == 0 else f"_{rep}"
        for name in names:
            target = folder / f"{name}{suffix}"
            if name == "before":
                path = cut_experiment(folder, args.runs, None, args.keep, name="before")
                wall = timed_at(args.before, path, target, args.workers)
            else:
                path = cut_experiment(folder, args.runs, name, args.keep)
                wall, _ = timed(path, target, args.workers)
            counts[name] = _rows(target)
            walls[name].append(wall)
            label = f"before ({args.before})" if name == "before" else name
            print(f"{label}: {counts[name]} runs in {wall:.1f} s on {args.workers} workers, "
                  f"{counts[name] / wall:.3f} runs/s", flush=True)
    wall = {name: statistics.median(w) for name, w in walls.items()}
    if args.repeat > 1:
        print(f"medians of {args.repeat} interleaved repetitions:")
        for name in names:
            print(f"  {name}: {wall[name]:.1f} s, {counts[name] / wall[name]:.3f} runs/s "
                  f"({', '.join(f'{w:.1f}' for w in walls[name])})")
    rate = {name: counts[name] / wall[name] for name in names}
    for mode in modes[1:]:
        print(f"{mode} / {modes[0]} runs per second: {rate[mode] / rate[modes[0]]:.2f}x")
        if args.compare:
            print(mode, json.dumps(compare(folder / modes[0], folder / mode), indent=1))
    if args.before:
        for mode in modes:
            each = [f"{(counts[mode] / m) / (counts['before'] / b):.2f}x"
                    for b, m in zip(walls["before"], walls[mode], strict=True)]
            print(f"{mode} / before runs per second: {rate[mode] / rate['before']:.2f}x"
                  + (f" (each repetition: {', '.join(each)})" if args.repeat > 1 else ""))
    print(f"folder: {folder}")


if __name__ == "__main__":
    main()
