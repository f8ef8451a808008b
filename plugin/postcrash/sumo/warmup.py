"""The traffic before an impact, simulated once: SUMO's saved state at the step before the
earliest impact, cached by a hash of what that traffic depends on, and loaded by every run
of the same key (DESIGN §6).

Up to the impact a run depends only on the network, routes, SUMO's options, seed and the
impact's time, never on the impact or the controller; so a batch's runs of one seed and time
share one state file. The file is written under a temporary name and renamed when complete
(an interrupted warm-up leaves nothing that looks complete); a lock on the key makes a second
worker wait for the first rather than compute it again.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
from pathlib import Path

from postcrash.scenario import Scenario
from postcrash.sumo import host
from postcrash.sumo.config import read_sumocfg

# Every value of SUMO's state to the last bit (its default is 2 decimals), and its random
# number generators, so that the draws after the load are those of the run that saved it.
SAVE_OPTIONS = ["--save-state.rng", "true", "--save-state.precision", "17"]
STATE_SUFFIX = ".xml.gz"


def warmup_time(scenario: Scenario) -> float | None:
    """SUMO's time of the state a run loads: the start of the step its earliest impact is
    labelled with; None without an impact, or with one in SUMO's first step."""
    events = scenario.collisions()
    if not events:
        return None
    first = min(e.time for e in events)
    begin = scenario.sumo.begin or 0.0
    return first if first > begin + 0.5 * scenario.sumo.step else None


def _input_files(scenario: Scenario) -> list[Path]:
    """The files the traffic is read from: the network, the routes, the configuration and
    every existing file its options name (additional files, say)."""
    s = scenario.sumo
    files = [Path(s.net_file), *map(Path, s.route_files)]
    if s.config is not None:
        config = Path(s.config)
        files.append(config)
        for value in read_sumocfg(config).values():
            for name in value.split(","):
                candidate = config.parent / name.strip()
                if name.strip() and candidate.is_file():
                    files.append(candidate)
    return files


def state_key(scenario: Scenario, command: list[str], folder: Path, time: float) -> str:
    """The hash of what the traffic up to ``time`` depends on: SUMO's version, its options
    (the run folder's paths taken out), the input files' bytes and the time."""
    import libsumo

    digest = hashlib.sha256()
    digest.update(libsumo.getVersion()[1].encode())
    prefix = f"{folder}{os.sep}"
    for part in command[1:]:
        digest.update(b"\0" + part.replace(prefix, "").encode())
    for path in _input_files(scenario):
        digest.update(b"\0" + path.read_bytes())
    digest.update(f"\0{time!r}".encode())
    return digest.hexdigest()[:32]


def state_for(scenario: Scenario, cache: Path, watched: list[str], source: str) -> Path | None:
    """The state file a run of ``scenario`` starts from, simulated now if the cache has none;
    None where there is nothing to warm up."""
    time = warmup_time(scenario)
    if time is None:
        return None
    with tempfile.TemporaryDirectory(prefix="postcrash-warmup-") as tmp:
        folder = Path(tmp)
        command, _ = host.command(scenario, folder, watched, gui=False)
        key = state_key(scenario, command, folder, time)
        cache.mkdir(parents=True, exist_ok=True)
        path = cache / f"{key}{STATE_SUFFIX}"
        if path.exists():
            return path
        with open(cache / f".{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not path.exists():  # another worker may have made it while this one waited
                _simulate(scenario, folder, watched, source, time, path)
        return path


def _simulate(scenario: Scenario, folder: Path, watched: list[str], source: str, time: float,
              path: Path) -> None:
    """SUMO from its start to ``time``, its state saved to ``path`` (renamed when whole)."""
    sim = host.start(scenario, folder, watched, source, extra=SAVE_OPTIONS)
    partial = path.with_name(f".{path.name[:-len(STATE_SUFFIX)]}.{os.getpid()}{STATE_SUFFIX}")
    try:
        dt = scenario.sumo.step
        while sim.simulation.getTime() < time - 0.5 * dt:
            sim.simulationStep()
        sim.simulation.saveState(str(partial))
    finally:
        sim.close()
    os.replace(partial, path)
