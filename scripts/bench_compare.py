"""A benchmark of this tree against a baseline's, side by side in one run.

Runs ``scripts/bench_kernel.py`` (``--bench kernel``, the default) or ``scripts/bench_sumo.py``
(``--bench sumo``: libsumo, with and without the takeover), this tree's script, on the
baseline's sources and on this tree's in turn, ``--rounds`` times each, alternating, each in a
fresh process with its own numba cache (warmed before the first timed round, so no round pays a
compile). Every figure is the best over the rounds; the table gives both, their ratio as a
speed (above 1: this tree is faster) and whether this tree is within ``--tolerance`` of the
baseline. The machine may be shared and noisy: alternating rounds give both trees the same
noise.

Run:  python scripts/bench_compare.py BASELINE [--bench kernel|sumo] [--rounds 3] [--runs 1024]
          [--repeats 3]

BASELINE is a git revision (checked out into a temporary worktree, removed afterwards) or a
folder holding a postcrash checkout (its ``plugin/``).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHES = {"kernel": ROOT / "scripts" / "bench_kernel.py",
           "sumo": ROOT / "scripts" / "bench_sumo.py"}
# A figure of bench_kernel.py's table: "label (38 columns) figure unit ...".
_FIGURE = re.compile(r"^   (?P<label>.{35})\s(?P<value>[0-9.]+) (?P<unit>M sub-steps/s|M/s|ms)\b")
_SECTION = re.compile(r"^(?P<n>\d)\. ")


# bench_sumo.py's libsumo row: "libsumo  baseline  no-contacts  ratio  takeover  ratio ...".
_SUMO_ROW = re.compile(r"^libsumo\s+(?P<base>[0-9.]+)\s+(?P<ghost>[0-9.]+)\s+[0-9.]+\s+"
                       r"(?P<take>[0-9.]+)")


def sumo_figures(text: str) -> dict[str, tuple[float, str]]:
    """{label: (value, unit)} of one bench_sumo.py output (wall times: lower is faster)."""
    m = next(m for line in text.splitlines() if (m := _SUMO_ROW.match(line)))
    return {"SUMO alone (collision.enabled=false)": (float(m["base"]), "s"),
            "takeover, contacts off": (float(m["ghost"]), "s"),
            "takeover": (float(m["take"]), "s")}


def figures(text: str) -> dict[str, tuple[float, str]]:
    """{section. label: (value, unit)} of one bench_kernel.py output."""
    out, section = {}, "?"
    for line in text.splitlines():
        if m := _SECTION.match(line):
            section = m["n"]
        elif (m := _FIGURE.match(line)) and "RK45" not in line:  # scipy's time is no kernel's
            out[f"{section}. {m['label'].strip()}"] = (float(m["value"]), m["unit"])
    return out


def bench(tree: Path, cache: Path, args: argparse.Namespace) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree / "plugin"), "XDG_CACHE_HOME": str(cache),
           "PYTHONWARNINGS": "ignore"}
    env.pop("NUMBA_CACHE_DIR", None)
    script = BENCHES[args.bench]
    options = (["--runs", str(args.runs), "--repeats", str(args.repeats)] if args.bench == "kernel"
               else ["--libsumo-only", "--repeats", str(args.repeats)])
    run = subprocess.run([sys.executable, str(script), *options], env=env, capture_output=True,
                         text=True)
    if run.returncode != 0:
        raise SystemExit(f"{script.name} on {tree} failed:\n{run.stderr}")
    return run.stdout


LOWER_IS_FASTER = ("ms", "s")


def best(runs: list[dict[str, tuple[float, str]]]) -> dict[str, tuple[float, str]]:
    out = {}
    for run in runs:
        for key, (value, unit) in run.items():
            better = min if unit in LOWER_IS_FASTER else max
            out[key] = (better(out[key][0], value), unit) if key in out else (value, unit)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("baseline", help="a git revision or a postcrash checkout's folder")
    ap.add_argument("--bench", choices=sorted(BENCHES), default="kernel")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=1024, help="bench_kernel.py's batch size")
    ap.add_argument("--repeats", type=int, default=3, help="the benchmark's own rounds")
    ap.add_argument("--tolerance", type=float, default=0.10)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="postcrash-bench-") as tmp:
        tmp = Path(tmp)
        base = Path(args.baseline)
        worktree = None
        if not (base / "plugin" / "postcrash").is_dir():
            worktree = tmp / "baseline"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                            str(worktree), args.baseline], check=True)
            base = worktree
        try:
            trees = {"baseline": base, "this tree": ROOT}
            caches = {name: tmp / f"cache-{i}" for i, name in enumerate(trees)}
            for name, tree in trees.items():  # compile once, untimed
                bench(tree, caches[name], argparse.Namespace(bench=args.bench, runs=8, repeats=1))
            results: dict[str, list] = {name: [] for name in trees}
            for r in range(args.rounds):
                for name, tree in trees.items():
                    print(f"round {r + 1}/{args.rounds}: {name}", file=sys.stderr, flush=True)
                    parse = figures if args.bench == "kernel" else sumo_figures
                    results[name].append(parse(bench(tree, caches[name], args)))
        finally:
            if worktree is not None:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(worktree)], check=False)
    old, new = best(results["baseline"]), best(results["this tree"])
    print(f"{BENCHES[args.bench].name}, best of {args.rounds} alternating rounds (each the best of "
          f"{args.repeats}); baseline {args.baseline}")
    print(f"{'figure':<44} {'baseline':>14} {'this tree':>14} {'speed':>7}  within "
          f"{args.tolerance:.0%}")
    worst = None
    for key, (value, unit) in old.items():
        if key not in new:
            continue
        mine = new[key][0]
        speed = value / mine if unit in LOWER_IS_FASTER else mine / value
        worst = speed if worst is None else min(worst, speed)
        ok = "yes" if speed >= 1.0 - args.tolerance else "NO"
        print(f"{key:<44} {value:>9.3g} {unit:<4} {mine:>9.3g} {unit:<4} {speed:>6.2f}x  {ok}")
    print(f"slowest section: {worst:.2f}x the baseline's speed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
