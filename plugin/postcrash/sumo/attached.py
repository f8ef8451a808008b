"""``attach``: a SUMO vehicle's recovery in a user's own simulation loop (DESIGN §7), the same
``Recovery`` that ``postcrash run`` attaches, its keywords checked as a scenario file's."""

from __future__ import annotations

import math
from typing import Any

from postcrash.errors import InputError
from postcrash.scenario import from_keywords
from postcrash.sumo.recovery import Recovery
from postcrash.sumo.window import attached_end, check_windows

ATTACH = "postcrash.sumo.attach"


def attach(sim, ego: str, time: float, **scenario: Any) -> Recovery:
    """Recover SUMO vehicle ``ego`` from an impact at simulation time ``time``, inside the
    caller's own simulation loop: a ``traci.StepListener`` added to ``sim``, driven by the
    caller's ``simulationStep()`` calls.

    Every other scenario key is a keyword with the names, defaults and validation of a
    scenario file: top-level keys as they are (``duration=20.0``; ``substep`` by default the
    longest of at most 1 ms that divides the simulation's step, the log interval and the
    control period: 1 ms at a step of whole milliseconds with their defaults), sections as dicts
    (``collision={"vy0": 2.0, "wz0": 0.1}``, ``control={"kind": "feedback"}``,
    ``vehicle={...}``, ``model={...}``, ``metrics={...}``, ``sumo={"cg_to_front": ...}``).
    While a recovery runs, step one step at a time (``simulationStep()`` without a target
    time); several recoveries may run in one simulation, one ``attach`` each.

    Args:
        sim (module): The ``libsumo`` module, the ``traci`` module or a labelled TraCI connection
            (``traci.getConnection(label)``), its simulation started with
            ``--collision.action warn``.
        ego: The SUMO id of the vehicle struck.
        time: The impact's simulation time, s: a whole number of steps, not in the past.
        **scenario: The scenario's keys (see the scenario key reference), but ``backend``,
            ``name`` and ``collision``'s ``vehicle`` and ``time``.

    Returns:
        The recovery, already added to ``sim``'s step listeners: ``finished`` says when it
        is over (handed back to SUMO, or the vehicle left the road), ``metrics()`` is the
        record of ``metrics.json`` and ``trajectory()`` the columns of
        ``trajectory.parquet``.

    Raises:
        postcrash.errors.InputError: A bad keyword (naming the key), or an impact time in the
            past or off the simulation's steps; from that step's ``simulationStep()``, a
            vehicle that is not there at ``time``.
    """
    recovery = _recovery(sim, ego, time, scenario)
    if sim.addStepListener(recovery) is None:
        raise RuntimeError(f"{ATTACH}: {sim!r} did not take the recovery as a step listener")
    return recovery


def _recovery(sim, ego: str, time: float, keywords: dict[str, Any]) -> Recovery:
    for key in ("backend", "name"):
        if key in keywords:
            raise InputError(f"{ATTACH}: {key} = {keywords[key]!r}: not a keyword of attach "
                             "(it runs in the SUMO simulation it is given)")
    collision = keywords.get("collision", {})
    if not isinstance(collision, dict):
        raise InputError(f"{ATTACH}: collision = {collision!r}: expected a dict of the "
                         "[collision] keys (one vehicle; attach once for each)")
    for key in ("vehicle", "time"):
        if key in collision:
            raise InputError(f"{ATTACH}: collision.{key} = {collision[key]!r}: given as "
                             f"attach's {'ego' if key == 'vehicle' else 'time'} argument")
    if not isinstance(ego, str):
        raise InputError(f"{ATTACH}: ego = {ego!r}: expected a SUMO vehicle id (a string)")
    if isinstance(time, bool) or not isinstance(time, int | float) or not math.isfinite(time):
        raise InputError(f"{ATTACH}: time = {time!r}: expected the impact's simulation time "
                         "in seconds")
    dt = sim.simulation.getDeltaT()
    now = sim.simulation.getTime()  # the next step's state is labelled with it
    if time < now - 0.5 * dt:
        raise InputError(f"{ATTACH}: time = {time:g}: expected a time not in the past (the "
                         f"simulation is at {now:g} s)")
    n = (time - now) / dt
    if abs(n - round(n)) > 1e-6:
        raise InputError(f"{ATTACH}: time = {time:g}: expected a time on the simulation's "
                         f"steps ({now:g} s + a whole number of {dt:g} s)")
    data = {**keywords, "backend": "sumo", "name": f"attach-{ego}",
            "sumo": keywords.get("sumo", {}),
            "collision": {**collision, "vehicle": ego, "time": float(time)}}
    scenario = from_keywords(data, ATTACH, attached=True, step_length=dt)
    check_windows(scenario, attached_end(sim), dt, "the simulation's --end", ATTACH, "time")
    return Recovery(sim, scenario, scenario.collision, ATTACH)
