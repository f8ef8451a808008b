"""The optimal-control oracle (DESIGN §3.11) measured: the paper's four cases (its law and the
feedback beside the oracle) and N side impacts of scenarios/experiments/side_impacts.toml's
envelope under its feedback controller (the first N samples, as the batch draws them).

Prints the share converged, the median and p90 solve time, and the oracle's peak lateral
deviation against the warm start's (the scenario's own controller); writes every record to
--out (JSON lines) as it goes. With --append, the side impacts --out already holds a record of
are not solved again, and the new records go after them: an interrupted run goes on where it
stopped. With --trajectories, each side impact's optimum is kept as a run's trajectory (its
wheel brakes beside): scripts/bench_mpc.py seeds the mpc's first plan with it.

    NUMBA_CACHE_DIR=/tmp/numba python scripts/bench_optimal.py --impacts 20 --out bench.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from postcrash.batch.experiment import load_experiment
from postcrash.optimal import solve
from postcrash.paper import CASES, MODELS, paper_scenario
from postcrash.scenario import validate

REPO = Path(__file__).resolve().parent.parent
ENVELOPE = REPO / "scenarios" / "experiments" / "side_impacts.toml"


def paper_cases():
    """(label, scenario) of the paper's four cases under its law, and under the feedback."""
    for case in CASES:
        for model in MODELS:
            law = paper_scenario(case, model, True)
            yield f"case{case}-{model}-heuristic", law
            data = law.model_dump(mode="json", exclude_unset=True)
            data["control"] = {"kind": "feedback"}
            data["name"] = f"{law.name}-feedback"
            yield f"case{case}-{model}-feedback", validate(data, "paper case, feedback")


def side_impacts(n: int, kind: str, first: int = 0, skip: set[str] = frozenset()):
    experiment = load_experiment(ENVELOPE)
    runs = [r for r in experiment.plan() if r.point.get("control.kind") == kind][first:first + n]
    for run in runs:
        index, run_id, data, values = experiment.item(run)
        if run_id in skip:
            continue
        data["name"] = f"side-impact-{run_id}"
        yield run_id, validate(data, str(ENVELOPE), base=experiment.base_path.parent), values


def kept(path: Path) -> list[dict]:
    """The whole records of a JSON lines file (none if it is missing), the file cut to them:
    a line a killed run left half-written goes."""
    if not path.exists():
        return []
    records, text = [], path.read_text(encoding="utf-8")
    for line in text.splitlines(keepends=True):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
        if not line.endswith("\n"):
            break
    whole = "".join(json.dumps(r) + "\n" for r in records)
    if whole != text:
        path.write_text(whole, encoding="utf-8")
    return records


def _line(label: str, record: dict) -> str:
    warm = record["warm_start"]
    ttr = record["time_to_recovery_s"]
    return (f"{label:32s} {record['status']:28s} {record['solve_s']:6.1f} s  peak "
            f"{record['peak_lateral_deviation_m']:8.3f} m (warm {warm['control']} "
            f"{warm['peak_lateral_deviation_m']:8.3f} m, recovered {warm['recovered']!s:5s}) "
            f"recoverable {record['recoverable']!s:5s} ttr "
            + (f"{ttr:5.2f} s" if ttr is not None else "  -  "))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impacts", type=int, default=20, help="side impacts (200: issue 17)")
    parser.add_argument("--first", type=int, default=0, help="the first side impact's number")
    parser.add_argument("--kind", default="feedback", help="the side impacts' controller")
    parser.add_argument("--no-paper", action="store_true", help="skip the paper's cases")
    parser.add_argument("--out", type=Path, help="JSON lines, one record a solve")
    parser.add_argument("--trajectories", type=Path, metavar="DIR",
                        help="each side impact's optimum as DIR/LABEL.parquet (a run's columns)")
    parser.add_argument("--append", action="store_true",
                        help="keep --out's records and solve only the side impacts it lacks")
    args = parser.parse_args()
    if args.append and not args.out:
        parser.error("--append needs --out")
    done = kept(args.out) if args.append else []
    out = args.out.open("a" if args.append else "w", encoding="utf-8") if args.out else None
    records = []

    def keep(label, record, values=None):
        record = {"label": label, **record, **({"impact": values} if values else {})}
        records.append(record)
        print(_line(label, record), flush=True)
        if out:
            out.write(json.dumps(record) + "\n")
            out.flush()

    if not args.no_paper:
        for label, scenario in paper_cases():
            keep(label, solve(scenario).record)
    impacts = []
    labels = {record["label"] for record in done}
    for run_id, scenario, values in side_impacts(args.impacts, args.kind, args.first,
                                                 labels):
        result = solve(scenario)
        if args.trajectories:
            args.trajectories.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.table(result.trajectory), args.trajectories / f"{run_id}.parquet")
        record = result.record
        keep(run_id, record, values)
        impacts.append(record)
    for name, group in (("paper cases", [r for r in records if r["label"].startswith("case")]),
                        ("side impacts", impacts)):
        if not group:
            continue
        solve_s = np.array([r["solve_s"] for r in group])
        converged = [r for r in group if r["converged"]]
        worse = [r for r in converged if r["peak_lateral_deviation_m"]
                 > r["warm_start"]["peak_lateral_deviation_m"] + 1e-6]
        failures = [r for r in group if not r["warm_start"]["recovered"]]
        said = [r for r in failures if r["recoverable"] is not None]
        print(f"{name}: {len(converged)}/{len(group)} converged "
              f"({len(converged) / len(group):.1%}); solve median {np.median(solve_s):.1f} s, "
              f"p90 {np.percentile(solve_s, 90):.1f} s, max {solve_s.max():.1f} s; worse than "
              f"the warm start: {len(worse)}; the controller's failures: {len(failures)}, the "
              f"oracle says whether a recovery exists for {len(said)} "
              f"({sum(bool(r['recoverable']) for r in said)} recoverable)")
        if converged:
            ratio = np.array([r["peak_lateral_deviation_m"]
                              / max(r["warm_start"]["peak_lateral_deviation_m"], 1e-9)
                              for r in converged])
            print(f"  peak deviation oracle / warm start: median {np.median(ratio):.3f}, "
                  f"max {ratio.max():.3f}")
    if out:
        out.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
