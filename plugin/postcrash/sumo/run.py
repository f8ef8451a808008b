"""A scenario in SUMO, as ``postcrash run`` runs it: SUMO started on the scenario's
configuration, a ``Recovery`` attached for each impact (the object ``attach`` gives a user's
own loop), and the simulation stepped to its end."""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from pathlib import Path

from postcrash import costs
from postcrash.errors import InputError
from postcrash.scenario import Scenario
from postcrash.sumo import forked, host, warmup
from postcrash.sumo.blocking import BLOCKER_PREFIX, is_blocker
from postcrash.sumo.recovery import Recovery
from postcrash.sumo.window import check_windows, end_named, step_on


def run_sumo(scenario: Scenario, folder: Path, source: str,
             warm_cache: Path | None = None, near: bool = False,
             whole: bool = True) -> list[Recovery]:
    """Run the whole simulation, writing SUMO's outputs into ``folder``; the recoveries that
    started, in the order of their impacts. With ``warm_cache`` (and ``sumo.warmup``) the run
    starts from the saved state of its traffic at its earliest impact (warmup.py): SUMO's
    outputs then start there. ``near`` (a batch run): the FCD of only the vehicles around
    those postcrash drives, from the impact on (host.command). ``whole`` false (a batch run
    whose folder is not kept): SUMO stops once nothing of the run's results can change
    (``settled``), not at its end."""
    events = sorted(scenario.collisions(), key=lambda e: e.time)
    check_windows(scenario, scenario.sumo.end_s, scenario.sumo.step, end_named(scenario), source)
    # A vehicle struck at a contact later is in the FCD while it is within the radius of one
    # of the driven and SUMO has it on a lane (SUMO 1.28 finds the vehicles around by their
    # lanes).
    watched, driven = forked.vehicles(scenario)
    clock = costs.active
    warm = forked.take(folder)  # forked from a warm process: SUMO is at the impact
    if warm is None:
        state = None
        if warm_cache is not None and scenario.sumo.warmup == "state":
            state = warmup.state_for(scenario, warm_cache, watched, source)
        extra = [] if state is None else ["--load-state", str(state)]
        start = time.perf_counter()
        sim = host.start(scenario, folder, watched, source, extra, near=driven if near else ())
        if clock is not None:
            clock.sumo_s += time.perf_counter() - start
    else:
        sim = warm.sim
    recoveries = [Recovery(sim, scenario, e, source, scenario.sumo.route_files) for e in events]
    if warm is not None:
        for recovery in recoveries:  # as a Recovery notes them before its impact
            if recovery.vehicle in warm.arrived:
                recovery.note_arrival(warm.arrived[recovery.vehicle])
    if scenario.sumo.end_s is not None:
        for recovery in recoveries:
            recovery.last_label = round(scenario.sumo.end_s - scenario.sumo.step, 9)
    try:
        for recovery in recoveries:
            sim.addStepListener(recovery)
        if warm is None or not warm.ended:
            step_on(sim, scenario, clock,
                    done=None if whole else lambda: settled(sim, recoveries, watched))
    finally:
        for recovery in recoveries:
            recovery.close()
        start = time.perf_counter()
        sim.close()
        if clock is not None:
            clock.sumo_s += time.perf_counter() - start
    if warm is not None:
        warm.collect(folder)
    host.name_outputs_in(folder)
    _drop_blockers(folder / "fcd.parquet")
    for recovery in recoveries:
        if not recovery.started:
            # The simulation ended before its impact: there was no vehicle to strike.
            raise InputError(recovery.absent())
        recovery.min_ttc_s = ssm_min_ttc(folder / "ssm.xml", recovery.vehicle, recovery.time,
                                         recovery.end_time)
    return recoveries


def settled(sim, recoveries: list[Recovery], watched: list[str]) -> bool:
    """Nothing of a run's results can change from here on: every recovery has had its
    impact and left the simulation's listeners (no vehicle driven or held as a wreck), and
    no vehicle with an SSM device (``watched``) is in the simulation any more, so its SSM
    output is closed too. The steps after it change only SUMO's FCD, collisions.xml and
    log."""
    if any(r.listening for r in recoveries):
        return False
    present = set(sim.vehicle.getIDList())
    return not any(vid in present for vid in watched)


def _drop_blockers(path: Path) -> None:
    """The FCD without postcrash's blockers (stand-ins for a wreck in the lanes it covers,
    blocking.py: no traffic), rewritten only where it has any."""
    if not path.exists():
        return
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    # ParquetFile, not read_table: that imports pyarrow.dataset and pandas (0.4 s a run).
    fcd = pq.ParquetFile(path)
    ids = fcd.read(columns=["vehicle_id"]).column("vehicle_id")
    # A null id is a bare step: not a blocker (and_kleene, as fill_null's scalar imports pandas).
    blockers = pc.and_kleene(pc.is_valid(ids), pc.starts_with(ids, BLOCKER_PREFIX))
    if not pc.any(blockers).as_py():
        return
    table = fcd.read()
    part = path.with_name(f".{path.name}.part")
    pq.write_table(table.filter(pc.invert(blockers)), part)
    part.replace(path)


def ssm_min_ttc(path: Path, vehicle: str, since: float, until: float | None) -> float | None:
    """The least TTC of the vehicle's conflicts from ``since`` to ``until``, from SUMO's SSM
    output."""
    if not path.exists():
        return None
    best: float | None = None
    for conflict in ET.parse(path).getroot().iter("conflict"):
        if vehicle not in (conflict.get("ego"), conflict.get("foe")):
            continue
        if any(is_blocker(conflict.get(side) or "") for side in ("ego", "foe")):
            continue  # a wreck's stand-in in a lane it covers, not traffic (blocking.py)
        for m in conflict.iter("minTTC"):
            value, time = m.get("value"), m.get("time")
            if value in (None, "NA") or time in (None, "NA") or float(time) < since - 1e-9:
                continue
            if until is not None and float(time) > until + 1e-9:
                continue
            if best is None or float(value) < best:
                best = float(value)
    return best
