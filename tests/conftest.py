import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The real command line in a child process, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "postcrash", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture
def cli():
    return run_cli


def snapshot(folder: Path) -> dict[str, tuple[int, bytes | None]]:
    """Every entry under ``folder`` (hidden ones too): its mode and, for a file, its bytes; a
    folder postcrash must leave alone is the same before and after."""
    entries = {}
    for path in sorted(Path(folder).rglob("*")):
        st = path.lstat()
        entries[str(path.relative_to(folder))] = (
            st.st_mode, path.read_bytes() if path.is_file() else None, st.st_mtime_ns)
    return entries
