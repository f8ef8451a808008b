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

from traci.exceptions import FatalTraCIError

from postcrash.errors import InputError
from postcrash.scenario import Scenario
from postcrash.sumo.config import DEFAULT_LATERAL_RESOLUTION_M, DEFAULT_SEED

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


def command(scenario: Scenario, folder: Path, watched: list[str],
            gui: bool, near: list[str] = ()) -> tuple[list[str], list[str]]:
    """The SUMO command line of a run writing its outputs into ``folder``, and what postcrash
    added to the user's configuration (for ``sumo.log``).

    With ``sumo.config`` SUMO reads the user's configuration; the ``[sumo]`` keys given
    override it, ``sumo.args`` follow, and postcrash adds only its outputs and the collision
    action (and the sublane model where asked). ``watched`` are the vehicles that may be
    struck: each carries an SSM device, whose range covers the vehicles around it. The command
    is the same with and without the impact, so a baseline and an impact run are the same
    simulation up to the impact. With ``near`` (a batch run: the vehicles postcrash drives
    from the impact) the FCD holds only them and the vehicles within ``sumo.outputs_radius_m``
    of them, from the earliest impact on (SUMO's FCD device; it does not change the traffic).
    """
    s = scenario.sumo
    given = s.model_fields_set
    own = s.config is None  # postcrash's network and routes: its defaults for the rest
    cmd = [binary("sumo-gui" if gui else "sumo")]
    if not own:
        cmd += ["--configuration-file", s.config]
    settings = [
        ("--net-file", s.network, "network" in given),
        ("--route-files", ",".join(s.route_files), "routes" in given),
        ("--step-length", repr(s.step), "step_length" in given),
        ("--lateral-resolution",
         repr(s.lateral_resolution or DEFAULT_LATERAL_RESOLUTION_M), "lateral_resolution" in given),
        ("--seed", str(s.seed if s.seed is not None else DEFAULT_SEED), "seed" in given),
        ("--scale", repr(s.scale or 1.0), "scale" in given),
        ("--end", repr(s.end_s) if s.end_s is not None else None, "end" in given),
    ]
    for option, value, asked in settings:
        if value is not None and (own or asked):
            cmd += [option, value]
    overridden = cmd[3 if not own else 1:]
    added = [
        # A moved vehicle's collisions are only detected with "warn" ("none" disables them).
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision-output", str(folder / "collisions.xml"),
        "--fcd-output", str(folder / "fcd.parquet"),
        "--fcd-output.acceleration", "true",
        *_near_fcd(scenario, near),
        "--device.ssm.explicit", ",".join(watched),
        "--device.ssm.measures", SSM_MEASURES,
        "--device.ssm.range", repr(s.ssm_range),
        "--device.ssm.file", str(folder / "ssm.xml"),
        "--log", str(folder / "sumo.log"),
        # SUMO's warnings (its lane-based collision warnings for the vehicles postcrash
        # drives among them: not postcrash's contacts) into the log only, not the console
        # nor a batch's progress bar; the error log, the log's own file, takes them.
        "--no-warnings", "true",
        "--error-log", str(folder / "sumo.log"),
        "--no-step-log", "true",
        "--duration-log.disable", "true",
    ]
    cmd += [*added, *s.args]
    if gui:
        cmd += ["--start", "true", "--quit-on-end", "true"]
    if own:
        return cmd, []
    notes = [f"postcrash: configuration {s.config}"]
    if overridden:
        notes.append("postcrash: the scenario's [sumo] keys override: " + " ".join(overridden))
    # The run folder is written under a temporary name: its outputs by their names in it.
    notes.append("postcrash: added " + " ".join(added).replace(f"{folder}{os.sep}", ""))
    if s.args:
        notes.append("postcrash: sumo.args: " + " ".join(s.args))
    return cmd, notes


def _near_fcd(scenario: Scenario, near: list[str]) -> list[str]:
    """SUMO's options for an FCD of only ``near`` and the vehicles within the radius of
    them, from the earliest impact's step on; none for the full FCD."""
    if not near:
        return []
    begin = min(e.time for e in scenario.collisions())
    return ["--device.fcd.explicit", ",".join(near),
            "--device.fcd.radius", repr(scenario.sumo.outputs_radius_m),
            "--device.fcd.begin", repr(begin)]


# SUMO heads each XML output with its options, the run folder's files among them.
_HEADER_END = b"-->"
_HEADER_BYTES = 1 << 16


def name_outputs_in(folder: Path) -> None:
    """After SUMO closes: its outputs' headers name the run's files by their names in the
    run folder, not by the temporary folder the run was written in."""
    prefix = f"{folder}{os.sep}".encode()
    for path in sorted(folder.glob("*.xml")):
        with open(path, "rb") as f:
            head = f.read(_HEADER_BYTES)
            end = head.find(_HEADER_END)
            if end < 0 or prefix not in head[:end]:
                continue
            tmp = path.with_name(f".{path.name}.tmp")
            with open(tmp, "wb") as out:
                out.write(head[:end].replace(prefix, b""))
                out.write(head[end:])
                shutil.copyfileobj(f, out)
        os.replace(tmp, path)


def start(scenario: Scenario, folder: Path, watched: list[str], source: str,
          extra: list[str] = (), near: list[str] = ()) -> ModuleType:
    """SUMO started on the run's command line, ``extra`` options after it (a state to load,
    say); ``near``: the FCD of only these vehicles and those around them (``command``)."""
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
    cmd, notes = command(scenario, folder, watched, s.gui, near)
    cmd += list(extra)
    try:
        sim.start(cmd)
    except (sim.TraCIException, FatalTraCIError) as e:
        raise InputError(f"{source}: SUMO did not start with this [sumo] section: {e} (see "
                         f"its log: {folder / 'sumo.log'})") from None
    for note in notes:
        sim.simulation.writeMessage(note)
    return sim
