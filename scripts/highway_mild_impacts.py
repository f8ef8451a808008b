"""A mild impact under the feedback on every highway-env environment registered with
gymnasium, two seeds each: recovered, or why not, as a table (issue 26, item 3).

    .venv/bin/python scripts/highway_mild_impacts.py [--json out.json] [--compact] [env_id ...]

The impact: 1.5 m/s across the ego and 0.1 rad/s at 1 s, then 6 s of recovery under
``control.kind = "feedback"``, contacts on. An environment with several controlled vehicles,
or one that imports a package that is not installed (random-road-v0 without noise), is listed
with the reason it is not run.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings

import gymnasium as gym
import numpy as np

import postcrash  # noqa: F401  (registers postcrash/CollisionRecovery-v0)
from postcrash.errors import InputError
from postcrash.highway import CollisionInjection, making
from postcrash.highway.injection import env_idle_action

SEEDS = (1, 2)
IMPACT = {"time": 1.0, "vy0": 1.5, "wz0": 0.1}
DURATION_S = 6.0


def highway_env_ids() -> list[str]:
    """Every highway-env environment gymnasium's registry holds."""
    import highway_env  # noqa: F401  (registers its environments)

    return sorted(k for k, spec in gym.registry.items() if "highway_env" in str(spec.entry_point))


def mild_impact(env_id: str, seed: int, duration: float = DURATION_S) -> dict:
    """One run: the row of the table (recovered None where the record gives a reason)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            base = making.make(env_id, "mild impacts")
    except InputError as e:
        return {"env": env_id, "seed": seed, "ran": False, "reason": str(e)}
    if len(base.unwrapped.controlled_vehicles) != 1 or "multi-agent" in env_id:
        return {"env": env_id, "seed": seed, "ran": False,
                "reason": "several controlled vehicles: the wrapper takes over one ego"}
    env = CollisionInjection(base, collision=IMPACT, control={"kind": "feedback"},
                             duration=duration)
    np.random.seed(seed)  # vehicles without a route pick their next road with numpy's
    env.reset(seed=seed)
    action = env_idle_action(env.unwrapped)
    while True:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    r = info["recovery"]
    return {"env": env_id, "seed": seed, "ran": True, "recovered": r["recovered"],
            "time_to_recovery_s": r["time_to_recovery_s"],
            "final_lateral_error_m": r["final_lateral_error_m"],
            "final_heading_error_rad": r["final_heading_error_rad"],
            "peak_lateral_deviation_m": r["peak_lateral_deviation_m"],
            "status": r["status"], "secondary_impacts": r.get("secondary_impacts"),
            "speed_before_impact_mps": r.get("speed_before_impact_mps"),
            "reason": r.get("recovered_reason")}


def table(rows: list[dict]) -> str:
    lines = ["| env | seed | recovered | final e_y (m) | reason |", "|---|---|---|---|---|"]
    for row in rows:
        if not row["ran"]:
            lines.append(f"| {row['env']} | {row['seed']} | not run | | {row['reason']} |")
            continue
        recovered = {True: "yes", False: "no", None: "null"}[row["recovered"]]
        if row["recovered"]:
            recovered += f" ({row['time_to_recovery_s']:.2f} s)"
        e_y = row["final_lateral_error_m"]
        lines.append(f"| {row['env']} | {row['seed']} | {recovered} | "
                     f"{e_y:+.3f} | {row['reason'] or ''} |")
    return "\n".join(lines)


def compact(rows: list[dict]) -> str:
    """The table with a column a seed (docs/highway.md's)."""
    def cell(row: dict) -> str:
        if not row["ran"]:
            return "not run"
        if row["recovered"]:
            return f"yes, {row['time_to_recovery_s']:.2f} s"
        reason = row["reason"] or ""
        if reason.startswith("inside the thresholds for the last"):
            reason = f"held {reason.split()[6]} s"
        elif reason.startswith("struck again at"):
            reason = f"struck at {reason.split()[3]} s"
        return f"{'null' if row['recovered'] is None else 'no'}: {reason}"

    envs = list(dict.fromkeys(row["env"] for row in rows))
    lines = [f"| env | {' | '.join(f'seed {s}' for s in SEEDS)} |",
             "|---|" + "---|" * len(SEEDS)]
    for env_id in envs:
        mine = [row for row in rows if row["env"] == env_id]
        if not mine[0]["ran"]:
            reason = ("several controlled vehicles" if "several" in mine[0]["reason"]
                      else "needs noise, not installed")
            lines.append(f"| {env_id} | not run: {reason} |" + " |" * (len(SEEDS) - 1))
            continue
        lines.append(f"| {env_id} | " + " | ".join(cell(row) for row in mine) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env_ids", nargs="*", help="environments (default: every one)")
    parser.add_argument("--json", help="write the rows here too")
    parser.add_argument("--compact", action="store_true",
                        help="a column a seed, the short reasons (docs/highway.md's table)")
    args = parser.parse_args()
    rows = []
    for env_id in args.env_ids or highway_env_ids():
        for seed in SEEDS:
            start = time.perf_counter()
            row = mild_impact(env_id, seed)
            row["wall_s"] = time.perf_counter() - start
            rows.append(row)
            if not row["ran"]:
                break  # the same reason for every seed
    print(compact(rows) if args.compact else table(rows))
    ran = [r for r in rows if r["ran"]]
    undecided = [r for r in ran if r["recovered"] is None]
    failed = [r for r in ran if r["recovered"] is False]
    print(f"\n{len(ran)} runs: {sum(bool(r['recovered']) for r in ran)} recovered, "
          f"{len(undecided)} undecided, {len(failed)} not recovered")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=lambda v: None if isinstance(v, float)
                      and not math.isfinite(v) else float(v))


if __name__ == "__main__":
    main()
