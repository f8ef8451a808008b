"""Whether a recovery fits in its SUMO simulation: the whole window of ``duration`` s after
an impact before SUMO's end, or, where the scenario asks for it (``metrics.allow_truncated``),
what fits run and marked. SUMO's end is ``sumo.end``, else the ``.sumocfg``'s ``<end>``, else
none (the simulation runs until its routes are done: every window fits); a simulation
``attach`` runs in knows its own (``simulation.getEndTime()``, -1 for none). ``step_on`` steps
a run through its window to that end."""

from __future__ import annotations

import time

from postcrash.errors import InputError
from postcrash.scenario import Scenario

STATUS_TRUNCATED = "truncated"  # the simulation ended inside the vehicle's recovery window


def end_named(scenario: Scenario) -> str:
    """Where the scenario's SUMO end comes from, for a message."""
    s = scenario.sumo
    if s is None or "end" in s.model_fields_set:
        return "sumo.end"
    if s.config is not None:
        return f"the <end> of {s.config}"
    return "sumo.end's default"


def last_impact_s(scenario: Scenario, end: float, step: float) -> float:
    """The latest impact time the window fits before ``end``: ``duration`` s before it, or,
    with ``metrics.allow_truncated``, the simulation's last step."""
    return round(end - (step if scenario.metrics.allow_truncated else scenario.duration), 9)


def check_windows(scenario: Scenario, end: float | None, step: float, where: str,
                  source: str, key: str | None = None) -> None:
    """Every impact, and its window, before ``end`` (s; None: no end), before anything runs;
    ``step`` SUMO's, ``where`` names the end (:func:`end_named`), ``key`` the impact's time
    where it is not ``collision.time`` (attach's ``time``)."""
    if end is None:
        return
    duration, last = scenario.duration, last_impact_s(scenario, end, step)
    events = scenario.collision if isinstance(scenario.collision, list) else [
        scenario.collision]
    for i, event in enumerate(events):
        if not event.enabled:
            continue
        name = key or ("collision.time" if not isinstance(scenario.collision, list)
                       else f"collision[{i}].time")
        window = round(end - event.time, 9)
        if window <= 0.0:
            raise InputError(f"{source}: {name} = {event.time:g}: expected an impact "
                             f"before SUMO's end ({end:g} s, {where}): at most {last:g} s")
        if window >= duration or scenario.metrics.allow_truncated:
            continue
        raise InputError(
            f"{source}: {name} = {event.time:g}: expected an impact whose recovery "
            f"window (duration = {duration:g} s) ends by SUMO's end ({end:g} s, {where}): at "
            f"most {last:g} s; only {window:g} s of it would run. A shorter duration, a "
            f"later end, or metrics.allow_truncated = true to run those {window:g} s, marked "
            f"{STATUS_TRUNCATED!r} (never recovered)")


def attached_end(sim) -> float | None:
    """The running simulation's end, s (None: it has none)."""
    end = sim.simulation.getEndTime()
    return end if end >= 0.0 else None


def step_label(sim, dt: float) -> float:
    """The time SUMO's outputs give the state now reported, on the grid of steps."""
    return round(round((sim.simulation.getTime() - dt) / dt) * dt, 9)


def step_on(sim, scenario: Scenario, clock, until: float | None = None,
            each=None, done=None) -> bool:
    """Step SUMO as ``postcrash run`` does, to SUMO's own end (its end time, or when its
    routes are done: True) or, with ``until``, to the step starting at that time, or until
    ``done()`` is true after a step (False). ``each()`` is called after every step. With
    ``clock`` (a ``costs.Costs``), SUMO's steps are timed (the step listeners, called inside
    ``simulationStep``, time themselves)."""
    dt, end = scenario.sumo.step, scenario.sumo.end_s
    while True:
        if until is not None and sim.simulation.getTime() >= until - 0.5 * dt:
            return False
        if clock is None:
            sim.simulationStep()
        else:
            start, listeners = time.perf_counter(), clock.listeners_s
            sim.simulationStep()
            clock.sumo_s += time.perf_counter() - start - (clock.listeners_s - listeners)
        if each is not None:
            each()
        if done is not None and done():
            return False
        label = sim.simulation.getTime() - dt
        if end is not None and label + dt >= end - 0.5 * dt:
            return True
        if sim.simulation.getMinExpectedNumber() == 0:
            return True
