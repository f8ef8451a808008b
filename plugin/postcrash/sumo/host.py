"""Starting and stopping SUMO: libsumo in-process by default, TraCI (and sumo-gui) on request.

libsumo and the TraCI client expose the same functions, so the rest of the adapter takes
either module as ``sim``. libsumo is one simulation per process (DESIGN §6).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from types import ModuleType

from postcrash.errors import InputError
from postcrash.scenario import Scenario

SSM_MEASURES = "TTC DRAC PET"


def binary(name: str) -> str:
    """A SUMO binary from the eclipse-sumo wheel (no system SUMO needed)."""
    import sumo

    path = Path(sumo.SUMO_HOME) / "bin" / name
    if path.exists():
        return str(path)
    found = shutil.which(name)
    if found is None:
        raise RuntimeError(f"SUMO's {name} is not installed (expected {path})")
    return found


def netconvert(nodes: Path, edges: Path, output: Path) -> None:
    """Build a SUMO network from plain-XML node and edge files with the wheel's netconvert."""
    subprocess.run([binary("netconvert"), "--node-files", str(nodes), "--edge-files", str(edges),
                    "--output-file", str(output), "--no-turnarounds", "true"],
                   check=True, capture_output=True, text=True)


def command(scenario: Scenario, folder: Path, watched: list[str], gui: bool) -> list[str]:
    """The SUMO command line of a run writing its outputs into ``folder``.

    ``watched`` are the vehicles that may be struck: each carries an SSM device, whose range
    covers the vehicles around it. The command is the same with and without the impact, so a
    baseline and an impact run are the same simulation up to the impact.
    """
    s = scenario.sumo
    cmd = [
        binary("sumo-gui" if gui else "sumo"),
        "--net-file", s.network,
        "--route-files", ",".join([s.routes] if isinstance(s.routes, str) else s.routes),
        "--step-length", repr(s.step_length),
        "--lateral-resolution", repr(s.lateral_resolution),
        "--seed", str(s.seed),
        "--scale", repr(s.scale),
        "--end", repr(s.end),
        # A moved vehicle's collisions are only detected with "warn" ("none" disables them).
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision-output", str(folder / "collisions.xml"),
        "--fcd-output", str(folder / "fcd.parquet"),
        "--fcd-output.acceleration", "true",
        "--device.ssm.explicit", ",".join(watched),
        "--device.ssm.measures", SSM_MEASURES,
        "--device.ssm.range", repr(s.ssm_range),
        "--device.ssm.file", str(folder / "ssm.xml"),
        "--log", str(folder / "sumo.log"),
        "--no-step-log", "true",
        "--duration-log.disable", "true",
    ]
    if gui:
        cmd += ["--start", "true", "--quit-on-end", "true"]
    return cmd


def start(scenario: Scenario, folder: Path, watched: list[str], source: str) -> ModuleType:
    s = scenario.sumo
    if s.gui:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise InputError(f"{source}: sumo.gui = true: expected a display, and there is none "
                             "(DISPLAY is not set); run headless with --set sumo.gui=false")
        import traci as sim
    elif s.interface == "traci":
        import traci as sim
    else:
        import libsumo as sim
    sim.start(command(scenario, folder, watched, s.gui))
    return sim
