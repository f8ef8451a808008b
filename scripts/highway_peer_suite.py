"""highway-env's own environment tests, bare and with every ``gymnasium.make`` wrapped in
CollisionInjection: the wrapper changes nothing they test (issue 26, item 6).

    git --git-dir=/path/to/HighwayEnv.git archive v1.12.1 tests | tar -x -C /tmp/hwtests
    .venv/bin/python scripts/highway_peer_suite.py /tmp/hwtests/tests

It fetches nothing: give it the ``tests`` folder of highway-env's repository at the version
the lock pins. It runs tests/envs' test_gym, test_actions, test_observations and test_time
twice with pytest, bare and wrapped, and prints both counts and every test whose outcome
differs. Wrapped, each environment is
``CollisionInjection(env, collision={"time": 1.0, "vy0": 1.0}, control={"kind": "feedback"},
duration=3.0)``; one the wrapper refuses (several controlled vehicles, a policy step of no
frame) stays bare, one whose episode is too short for the impact at 1 s (the wrapper refuses
that too) has it at 0 s; all are listed. The same file is the pytest plugin that wraps
(``POSTCRASH_PEER_WRAP=1``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

FILES = ("test_gym.py", "test_actions.py", "test_observations.py", "test_time.py")
SCENARIO = {"collision": {"time": 1.0, "vy0": 1.0}, "control": {"kind": "feedback"},
            "duration": 3.0}
_WRAPPED: list[str] = []
_REFUSED: list[str] = []
_EARLIER: list[str] = []


def pytest_configure(config) -> None:
    """As a plugin: every gymnasium.make from here on wraps what it makes."""
    if os.environ.get("POSTCRASH_PEER_WRAP") != "1":
        return
    import gymnasium

    from postcrash.errors import InputError
    from postcrash.highway import CollisionInjection

    make = gymnasium.make

    def wrapped_make(env_id, *args, **kwargs):
        env = make(env_id, *args, **kwargs)
        name = getattr(env_id, "id", env_id)
        try:
            wrapped = CollisionInjection(env, **SCENARIO)
            _WRAPPED.append(name)
            return wrapped
        except InputError as e:
            if "collision.time" not in str(e):
                # A config it cannot run: policy_frequency 5 Hz over 2 Hz frames (a policy
                # step of no frame, in which no impact can happen).
                _REFUSED.append(f"{name}: {str(e).split(': ', 1)[1]}")
                return env
            # An episode of 1 s (the tests' config={"duration": 1}): the impact at 1 s is past
            # its end, which the wrapper refuses; the impact at its start instead.
            _EARLIER.append(name)
            _WRAPPED.append(name)
            return CollisionInjection(env, **{**SCENARIO, "collision": {
                **SCENARIO["collision"], "time": 0.0}})
        except ValueError:  # several controlled vehicles: no ego to take over
            _REFUSED.append(f"{name}: several controlled vehicles")
            return env

    gymnasium.make = wrapped_make


def pytest_terminal_summary(terminalreporter) -> None:
    if os.environ.get("POSTCRASH_PEER_WRAP") == "1":
        terminalreporter.write_line(f"wrapped: {len(_WRAPPED)} makes of "
                                    f"{len(set(_WRAPPED))} environments")
        terminalreporter.write_line(f"left bare (the wrapper refuses them): {len(_REFUSED)} "
                                    "makes")
        for refusal in sorted(set(_REFUSED)):
            terminalreporter.write_line(f"  {refusal}")
        terminalreporter.write_line(f"the impact at 0 s (a 1 s episode): {len(_EARLIER)} makes"
                                    f" of {sorted(set(_EARLIER))}")


def run(tests: Path, wrapped: bool, report: Path) -> dict[str, str]:
    """pytest on the files, bare or wrapped: each test's outcome by its id."""
    env = {**os.environ, "POSTCRASH_PEER_WRAP": "1" if wrapped else "0",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).parent),
                                                       os.environ.get("PYTHONPATH")]))}
    files = [str(tests / "envs" / name) for name in FILES]
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p",
               Path(__file__).stem, f"--junitxml={report}", *files]
    done = subprocess.run(command, cwd=tests.parent, env=env, capture_output=True, text=True)
    lines = done.stdout.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("wrapped: ")), -1)
    print("\n".join(lines[start:] if start >= 0 else lines[-2:]))
    outcomes = {}
    for case in ET.parse(report).getroot().iter("testcase"):
        kinds = [child.tag for child in case]
        outcome = next((k for k in ("failure", "error", "skipped") if k in kinds), "passed")
        outcomes[f"{case.get('classname')}::{case.get('name')}"] = outcome
    return outcomes


def counts(outcomes: dict[str, str]) -> str:
    kinds = ("passed", "failure", "error", "skipped")
    return ", ".join(f"{sum(v == k for v in outcomes.values())} {k}" for k in kinds)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tests", type=Path, help="highway-env's tests folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        print("bare:")
        bare = run(args.tests.resolve(), False, Path(tmp) / "bare.xml")
        print("wrapped:")
        wrapped = run(args.tests.resolve(), True, Path(tmp) / "wrapped.xml")
    print(f"\nbare:    {counts(bare)}\nwrapped: {counts(wrapped)}")
    differ = sorted(k for k in bare.keys() | wrapped.keys() if bare.get(k) != wrapped.get(k))
    for test in differ:
        print(f"  differs: {test}: bare {bare.get(test)}, wrapped {wrapped.get(test)}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
