"""The cold first run of this tree against a commit's, side by side in one run.

Times ``postcrash run SCENARIO -o <tmp>`` on the commit's sources (a ``git worktree add
--detach`` in a temporary folder, removed afterwards) and on this tree's, alternating A/B each
round, each with an empty numba cache (``NUMBA_CACHE_DIR`` and ``XDG_CACHE_HOME`` new empty
folders): what a new user's first run costs. Both run on this interpreter (the same venv, the
same installed dependencies) with ``PYTHONPATH`` at the tree's ``plugin/``, each from its own
tree with its own scenario file. Right after each cold run the same command runs again on the
cache it filled: the cold run less that warm one is the compile's share. Prints each round,
then the medians (the machine may be shared and noisy: alternating rounds give both trees the
same noise) and their ratio; CPU time (user + system of the run's process) beside the wall
clock, as the less noisy of the two on a loaded machine.

Run:  python scripts/bench_compile.py [COMMIT] [--rounds 5] [--tree REV]
        [--scenario scenarios/paper_case1_generalized.toml]

COMMIT defaults to 2a245f0, the commit whose cold run issue 26 measured (21.2 s there,
25.9 s on main at the time). ``--tree REV`` times a worktree of REV in place of this working
tree (a shared checkout's uncommitted edits left out).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_COMMIT = "2a245f0"
SCENARIO = "scenarios/paper_case1_generalized.toml"


def _children_cpu() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def run(tree: Path, scenario: str, cache: Path, out: Path) -> tuple[float, float]:
    """(wall clock s, CPU s) of one ``postcrash run`` of ``tree`` on the numba cache ``cache``."""
    env = {**os.environ, "PYTHONPATH": str(tree / "plugin"),
           "NUMBA_CACHE_DIR": str(cache / "numba"), "XDG_CACHE_HOME": str(cache / "xdg"),
           "PYTHONWARNINGS": "ignore"}
    cpu0, t0 = _children_cpu(), time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "postcrash", "run", scenario, "-o", str(out)],
                          cwd=tree, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if done.returncode != 0:
        raise SystemExit(f"postcrash run on {tree} failed ({done.returncode}):\n{done.stderr}")
    return wall, cpu


def short(rev: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev],
                          capture_output=True, text=True, check=True).stdout.strip()


def imports_from(tree: Path) -> Path:
    """Where ``postcrash`` is imported from with the tree's PYTHONPATH (must be the tree)."""
    env = {**os.environ, "PYTHONPATH": str(tree / "plugin")}
    found = subprocess.run([sys.executable, "-c", "import postcrash; print(postcrash.__file__)"],
                           env=env, capture_output=True, text=True, check=True)
    return Path(found.stdout.strip()).resolve()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("commit", nargs="?", default=DEFAULT_COMMIT,
                    help=f"the git revision to compare with ({DEFAULT_COMMIT})")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--scenario", default=SCENARIO, help="relative to each tree")
    ap.add_argument("--no-warm", action="store_true", help="skip the warm runs")
    ap.add_argument("--tree", help="a git revision to time in place of this working tree")
    args = ap.parse_args(argv)
    head = short(args.commit)
    if args.tree:
        names = (head, short(args.tree))
    else:
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "plugin"],
                               capture_output=True, text=True).stdout.strip()
        names = (head, f"this tree ({short('HEAD')}{' + edits' if dirty else ''})")
    with tempfile.TemporaryDirectory(prefix="postcrash-compile-") as tmp:
        tmp = Path(tmp)
        worktrees = [tmp / "commit"] + ([tmp / "tree"] if args.tree else [])
        for worktree, rev in zip(worktrees, (args.commit, args.tree), strict=False):
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                            str(worktree), rev], check=True)
        try:
            trees = (worktrees[0], worktrees[1] if args.tree else ROOT)
            for tree in trees:
                found = imports_from(tree)
                if not found.is_relative_to(tree.resolve()):
                    raise SystemExit(f"postcrash imports from {found}, not from {tree}")
            cold = {name: [] for name in names}
            warm = {name: [] for name in names}
            print(f"postcrash run {args.scenario}: cold (empty numba cache) and warm (its "
                  f"cache) runs, s of wall clock / CPU")
            print(f"{'round':<7}{'tree':<34}{'cold wall':>10}{'cpu':>8}{'warm wall':>11}"
                  f"{'cpu':>8}{'compile':>9}")
            for r in range(args.rounds):
                for name, tree in zip(names, trees, strict=True):
                    cache = Path(tempfile.mkdtemp(dir=tmp))
                    cold[name].append(run(tree, args.scenario, cache, cache / "cold"))
                    line = (f"{r + 1:<7}{name:<34}{cold[name][-1][0]:>10.2f}"
                            f"{cold[name][-1][1]:>8.2f}")
                    if not args.no_warm:
                        warm[name].append(run(tree, args.scenario, cache, cache / "warm"))
                        line += (f"{warm[name][-1][0]:>11.2f}{warm[name][-1][1]:>8.2f}"
                                 f"{cold[name][-1][0] - warm[name][-1][0]:>9.2f}")
                    print(line, flush=True)
        finally:
            for worktree in worktrees:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(worktree)], check=False)

    def median(runs, i):
        return statistics.median(x[i] for x in runs)

    print(f"\nmedians of {args.rounds} alternating rounds (ratio: {names[1]} / {head}; below "
          f"1: faster than {head})")
    print(f"{'':<30}{head:>12}{names[1] if args.tree else 'this tree':>12}{'ratio':>8}")
    a, b = names
    rows = [("cold, wall clock s", cold, 0), ("cold, CPU s", cold, 1)]
    if not args.no_warm:
        rows += [("warm, wall clock s", warm, 0), ("warm, CPU s", warm, 1)]
    for label, runs, i in rows:
        old, new = median(runs[a], i), median(runs[b], i)
        print(f"{label:<30}{old:>12.2f}{new:>12.2f}{new / old:>8.3f}")
    if not args.no_warm:
        for label, i in (("compile (cold - warm), wall", 0), ("compile (cold - warm), CPU", 1)):
            old = statistics.median(c[i] - w[i] for c, w in zip(cold[a], warm[a], strict=True))
            new = statistics.median(c[i] - w[i] for c, w in zip(cold[b], warm[b], strict=True))
            print(f"{label:<30}{old:>12.2f}{new:>12.2f}{new / old:>8.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
