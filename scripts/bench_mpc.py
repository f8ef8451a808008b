"""The mpc beside the feedback and the oracle on the first N impacts of side_impacts.toml, with
``[control.mpc]`` keys set: the share within 3.2 m, the median peak and, impact by impact, the
median of the mpc's peak over the feedback's and over the oracle's.

    python scripts/bench_mpc.py --impacts 200 --workers 2 --set iterations=2
    python scripts/bench_mpc.py --samples 73,137 --seed-oracle DIR --hold-oracle 0.3
    python scripts/bench_mpc.py --impacts 200 --workers 2 --peaks peaks.json

The oracle's records are those of scripts/docs_figures.py (docs/figures/side_impacts_oracle.jsonl,
made by scripts/bench_optimal.py); impacts without one are left out of the oracle's columns.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from docs_figures import LANE_M, oracle_peaks

REPO = Path(__file__).resolve().parent.parent
ENVELOPE = REPO / "scenarios" / "experiments" / "side_impacts.toml"


def _run(job: tuple[int, str, dict, Path | None, float]) -> tuple[int, str, dict]:
    from postcrash.batch.experiment import load_experiment
    from postcrash.control import mpc
    from postcrash.runner import run_scenario
    from postcrash.scenario import validate

    sample, kind, keys, seeds, hold = job
    experiment = load_experiment(ENVELOPE)

    def item(kind):
        return experiment.item(next(r for r in experiment.plan()
                                    if r.point.get("control.kind") == kind
                                    and r.sample == sample))

    _, _, data, _ = item(kind)
    if kind == "mpc":
        # A key "control.K" is [control]'s own (rate_hz), the others [control.mpc]'s.
        own = {k.removeprefix("control."): v for k, v in keys.items() if k.startswith("control.")}
        keys = {k: v for k, v in keys.items() if not k.startswith("control.")}
        data["control"].update(own)
        # Seeded, the first update starts from the oracle's plan, not the impact's search.
        data["control"]["mpc"] = {"search_s": 0.0, **keys} if seeds else keys
    update = mpc.Planner.update
    optimum = seeds / f"{item('feedback')[1]}.parquet" if seeds and kind == "mpc" else None
    if optimum is not None and optimum.exists():
        mpc.Planner.update = _seeded(update, pq.read_table(optimum).to_pydict(), hold)
    try:
        with tempfile.TemporaryDirectory() as folder:
            metrics = run_scenario(validate(data, str(ENVELOPE),
                                            base=experiment.base_path.parent),
                                   Path(folder), str(ENVELOPE), plot=False).metrics
    finally:
        mpc.Planner.update = update
    metrics["seeded"] = optimum is not None and optimum.exists()
    return sample, kind, metrics


def _seeded(update, optimum: dict, hold: float):
    """``Planner.update`` whose first update starts from the oracle's plan (its steering's
    rate, wheel brakes and force over the horizon, from its trajectory) as the last plan,
    shifted: the bound on what a better first plan would give. With ``hold`` (s), the oracle's
    inputs are driven that long, as the impact's search drives its manoeuvre, then the law."""
    from postcrash.control import mpc
    from postcrash.optimal import BRAKE_COLUMNS

    t_o = np.array(optimum["t"])

    def inputs(self, t, n):  # the oracle's, interval by interval, in N
        ts = t + np.arange(n + 1) * self.dt
        mid = ts[:-1] + self.dt / 2
        columns = [np.diff(np.interp(ts, t_o, optimum["steer"])) / self.dt]
        if self.brakes:
            columns += [np.interp(mid, t_o, optimum[c]) for c in BRAKE_COLUMNS]
        columns.append(np.interp(mid, t_o, optimum["force"]))
        return np.stack(columns, 1)

    def seeded(self, t, state, cs):
        if self.plan is None and not self.searched:
            u = inputs(self, t, self.n)
            u[:, 1:] /= mpc.KN
            self.plan = mpc.Plan(t, np.clip(u, self.u_lo, self.u_hi))
            if hold > 0.0:
                self.searched = True
                self.manoeuvre = (t, inputs(self, t, max(1, round(hold / self.dt))))
        return update(self, t, state, cs)

    return seeded


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impacts", type=int, default=20, help="the first N side impacts")
    parser.add_argument("--samples", type=lambda text: [int(v) for v in text.split(",")],
                        metavar="I,J,...", help="these impacts instead, each one's peaks shown")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed-oracle", type=Path, metavar="DIR",
                        help="start the mpc's first update from the oracle's plan, where DIR "
                             "(bench_optimal.py --trajectories) has it")
    parser.add_argument("--hold-oracle", type=float, default=0.0, metavar="S",
                        help="with --seed-oracle: drive the oracle's inputs for S seconds, "
                             "then the feedback law")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a [control.mpc] key, e.g. iterations=2, or control.rate_hz=10")
    parser.add_argument("--peaks", type=Path, metavar="FILE",
                        help="write each impact's peaks (feedback, mpc, the oracle) as JSON")
    args = parser.parse_args()
    keys = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item}: expected KEY=VALUE")
        keys[key] = _value(value)
    if args.hold_oracle and not args.seed_oracle:
        parser.error("--hold-oracle needs --seed-oracle")
    samples = args.samples or list(range(args.impacts))
    n = max(samples) + 1
    jobs = [(s, kind, keys, args.seed_oracle, args.hold_oracle) for s in samples
            for kind in ("feedback", "mpc")]
    peaks: dict[str, np.ndarray] = {k: np.full(n, np.nan) for k in ("feedback", "mpc")}
    updates = []
    seeded = np.zeros(n, dtype=bool)
    start = time.perf_counter()
    with Pool(args.workers) as pool:
        for sample, kind, metrics in pool.imap_unordered(_run, jobs):
            peaks[kind][sample] = metrics["peak_lateral_deviation_m"]
            if kind == "mpc":
                if metrics["mpc_solve_ms_p50"] > 0.0:  # (a run the search drove plans none)
                    updates.append([metrics[f"mpc_{w}_ms_{q}"] for w in ("solve", "qp")
                                    for q in ("p50", "p99")])
                seeded[sample] = metrics["seeded"]
    ran = np.zeros(n, dtype=bool)
    ran[samples] = True
    oracle = oracle_peaks(n)
    oracle[~ran] = np.nan
    fb, mpc = peaks["feedback"][ran], peaks["mpc"][ran]
    print(f"[control.mpc] {keys or 'defaults'}: {len(samples)} impacts in "
          f"{time.perf_counter() - start:.0f} s")
    if args.samples:
        for s in samples:
            print(f"  impact {s}: feedback {peaks['feedback'][s]:.3f} m, mpc "
                  f"{peaks['mpc'][s]:.3f} m, the oracle {oracle[s]:.3f} m")
    print(f"  within {LANE_M:g} m: feedback {np.mean(fb <= LANE_M):.1%}, mpc "
          f"{np.mean(mpc <= LANE_M):.1%}; median peak {np.median(fb):.3f} / {np.median(mpc):.3f} "
          f"m; mpc over feedback, median {np.median(mpc / fb):.3f}")
    if updates:  # the medians over the runs that planned of each run's p50 and p99
        update, update_99, qp, qp_99 = np.median(updates, axis=0)
        print(f"  an update's median {update:.2f} ms (p99 {update_99:.2f}), a QP's {qp:.2f} ms "
              f"(p99 {qp_99:.2f}), over {len(updates)} runs that planned")
    mpc = peaks["mpc"]
    fb = peaks["feedback"]
    have = np.isfinite(oracle)
    if have.any():
        print(f"  on the {have.sum()} with the oracle's record: oracle within {LANE_M:g} m "
              f"{np.mean(oracle[have] <= LANE_M):.1%}, mpc {np.mean(mpc[have] <= LANE_M):.1%}; "
              f"mpc over the oracle, median {np.median(mpc[have] / oracle[have]):.3f}")
    if args.peaks:
        columns = {name: [None if np.isnan(v) else float(v) for v in values[samples]]
                   for name, values in (("feedback", fb), ("mpc", mpc), ("oracle", oracle))}
        args.peaks.write_text(json.dumps({"samples": samples, **columns}))
    if seeded.any():
        both = seeded & have
        print(f"  seeded with the oracle's plan: {seeded.sum()} impacts, mpc within "
              f"{LANE_M:g} m {np.mean(mpc[seeded] <= LANE_M):.1%} (feedback "
              f"{np.mean(fb[seeded] <= LANE_M):.1%}, oracle {np.mean(oracle[both] <= LANE_M):.1%}"
              f"); mpc over the oracle, median {np.median(mpc[both] / oracle[both]):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
