"""Small experiments of our own for the batch tests."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

from ..conftest import SCENARIOS

HIGHWAY_BASE = """
name = "short-highway"
backend = "highway"
duration = 4.0
[highway]
seed = 3
vehicles_count = 10
[collision]
time = 1.0
vy0 = 20.0
[control]
preset = "paper-case1-generalized"
"""


def write_experiment(folder: Path, body: str, base: str | None = None) -> Path:
    if base is None:
        (folder / "base.toml").write_text(HIGHWAY_BASE)
        base = "base.toml"
    path = folder / "experiment.toml"
    path.write_text(f'base = "{base}"\n' + body)
    return path


def _interruptible() -> None:
    # A job a non-interactive shell starts in the background ignores SIGINT, and Python keeps
    # it ignored; a user's postcrash in a terminal does not.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_batch(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "postcrash", "batch", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_interruptible)


def wait_for_parts(folder: Path, count: int, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if len(list((folder / "parts").glob("part-*.parquet"))) >= count:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {count} parts in {folder} after {timeout_s} s")


def rows(folder: Path) -> list[dict]:
    return pq.read_table(folder / "results.parquet").to_pylist()


def children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except FileNotFoundError:
        return ""


__all__ = ["SCENARIOS", "children", "cmdline", "rows", "start_batch", "wait_for_parts",
           "write_experiment"]
