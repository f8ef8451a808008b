"""The traffic before an impact, simulated once and copied for every run that shares it.

Up to its impact a SUMO run depends only on the network, routes, SUMO's options, seed and the
impact's time (``warmup.state_key``). A process that has started SUMO as such a run would, and
stepped it to the start of the impact's step (``warm_up``), can ``fork()`` a child for each
run of the key: the child is that process from there on, the same calls on the same memory, so
it goes on exactly as the run from SUMO's start would, bit for bit, the sublane model's state
and SUMO's random number generators included (SUMO's saved state holds less: warmup.py).

The warm process runs in a folder of its own and gives SUMO its outputs by names relative to
it. Before a child steps, ``Warm.take`` gives each of SUMO's open output files a new file of
the same name in the run's folder, holding what SUMO had written to it so far (SUMO's buffered
bytes follow, in the child's memory), and makes the run folder the child's working folder
until SUMO closes, so that an output SUMO opens later lands there too. Children of one warm
process run side by side, each in its own folder; the warm process's files stay as they were.
"""

from __future__ import annotations

import os
import shutil
import stat
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

from postcrash.scenario import Scenario
from postcrash.sumo import host, warmup
from postcrash.sumo.window import step_label, step_on


def vehicles(scenario: Scenario) -> tuple[list[str], list[str]]:
    """The vehicles a run watches (each may be struck: an SSM device each) and those it drives
    from its impacts (they and the vehicles around them are a batch run's FCD)."""
    events = sorted(scenario.collisions(), key=lambda e: e.time)
    watched = [e.vehicle for e in events]
    driven = [*watched, *(e.striker.vehicle for e in events
                          if e.striker is not None and e.striker.vehicle is not None)]
    return watched, driven


def key_of(scenario: Scenario) -> str | None:
    """The key of the traffic a batch run of ``scenario`` shares with others: None where
    there is nothing to warm up (no impact, or one in SUMO's first step)."""
    time = warmup.warmup_time(scenario)
    if time is None:
        return None
    watched, driven = vehicles(scenario)
    folder = Path("/nonexistent-run-folder")
    command, _ = host.command(scenario, folder, watched, gui=False, near=driven)
    return warmup.state_key(scenario, command, folder, time)


@dataclass
class Warm:
    """SUMO started as a batch run of the key starts it and stepped to the start of the
    impact's step, in ``folder``: its output files open (``files``, by descriptor), the
    watched vehicles that arrived on the way (as a ``Recovery`` notes them) and whether the
    simulation ended before (no vehicle left, or its end)."""

    sim: ModuleType
    folder: Path
    files: dict[int, str] = field(default_factory=dict)
    arrived: dict[str, float] = field(default_factory=dict)
    ended: bool = False
    _present: set[str] = field(default_factory=set)
    _cwd: str = ""

    def take(self, folder: Path) -> None:
        """In a forked child, before its first step: SUMO's outputs into ``folder`` (an
        absolute path), this process's working folder until ``collect``."""
        folder.mkdir(parents=True, exist_ok=True)
        for fd, name in self.files.items():
            # SUMO's descriptor is write-only: its file is read through /proc.
            with open(f"/proc/self/fd/{fd}", "rb") as f:
                written = f.read()
            path = Path(name)
            target = folder / path.name if path.parent == self.folder else path
            new = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                view = memoryview(written)
                while view:
                    view = view[os.write(new, view):]
                os.dup2(new, fd)
            finally:
                os.close(new)
        self._cwd = os.getcwd()
        os.chdir(folder)

    def collect(self, folder: Path) -> None:
        """After SUMO closed: back in the working folder ``take`` left, and the files the warm
        process wrote and closed before the fork copied into ``folder``."""
        os.chdir(self._cwd)
        for name in sorted(self._present):
            shutil.copy2(self.folder / name, folder / name)


def warm_up(scenario: Scenario, source: str) -> Warm:
    """SUMO started as a batch run of ``scenario`` starts it, its outputs by relative names in
    the working folder, and stepped as that run steps it to the start of its earliest
    impact's step."""
    time = warmup.warmup_time(scenario)
    if time is None:
        raise ValueError(f"{source}: nothing to warm up (no impact after SUMO's first step)")
    watched, driven = vehicles(scenario)
    before = _open_files()
    sim = host.start(scenario, Path(), watched, source, near=driven)
    folder = Path.cwd()
    warm = Warm(sim, folder)
    dt = scenario.sumo.step

    def note_arrivals() -> None:  # as a Recovery does before its impact
        arrived = sim.simulation.getArrivedIDList()
        for vid in watched:
            if vid in arrived:
                warm.arrived.setdefault(vid, step_label(sim, dt))

    warm.ended = step_on(sim, scenario, None, until=time, each=note_arrivals)
    warm.files = {fd: name for fd, name in _open_files().items() if fd not in before}
    held = {Path(name).name for name in warm.files.values() if Path(name).parent == folder}
    warm._present = {p.name for p in folder.iterdir() if p.is_file()} - held
    return warm


def _open_files() -> dict[int, str]:
    """This process's descriptors open for writing on regular files, and their paths."""
    files = {}
    for entry in os.scandir("/proc/self/fd"):
        fd = int(entry.name)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                continue
            flags = int(Path(f"/proc/self/fdinfo/{fd}").read_text().split("flags:")[1].split()[0],
                        8)
            if flags & os.O_ACCMODE in (os.O_WRONLY, os.O_RDWR):
                files[fd] = os.readlink(f"/proc/self/fd/{fd}")
        except (OSError, IndexError, ValueError):
            continue  # closed meanwhile (scandir's own descriptor among them)
    return files


# In a child forked from a warm process: the simulation it goes on with (``run_sumo``).
_inherited: Warm | None = None


def inherit(warm: Warm) -> None:
    """This process is a child forked from ``warm``'s process: its next SUMO run goes on from
    there."""
    global _inherited
    _inherited = warm


def take(folder: Path) -> Warm | None:
    """The simulation this process was forked with, once, its outputs into ``folder``."""
    global _inherited
    warm, _inherited = _inherited, None
    if warm is not None:
        warm.take(folder.resolve())
    return warm
