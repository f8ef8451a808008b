"""What a scenario's ``[sumo]`` section stands for in SUMO, and the SUMO host's checks of a
scenario (``postcrash.hosts``): a ``.sumocfg``'s options, read as SUMO reads them; the network
and route files checked to be SUMO's before SUMO starts; the step, begin and end in effect; the
impacts on SUMO's clock.

Each check raises ``ValueError("key|value|expected")``, which the scenario's validation turns
into the error a user sees.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from postcrash.hosts import HostRules
from postcrash.scenario import Scenario, SumoSection
from postcrash.stepping import fitting_hint, whole, whole_or_zero

DEFAULT_STEP_S = 0.1  # s, SUMO's step for a network and routes of postcrash's
DEFAULT_END_S = 3600.0  # s
DEFAULT_LATERAL_RESOLUTION_M = 0.8  # m
DEFAULT_SEED = 42

# The keys of a [sumo] section that start a simulation: none of them when attached to one.
_STARTING_KEYS = ("step_length", "lateral_resolution", "seed", "scale", "end", "args", "gui",
                  "interface", "ssm_range")


def read_sumocfg(path: Path) -> dict[str, str]:
    """A SUMO configuration's options, as SUMO reads them: each element's tag is an option,
    its ``value`` attribute the value (files relative to the configuration)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"config|{str(path)!r}|a SUMO configuration (XML): {e}") from None
    if root.tag not in ("configuration", "sumoConfiguration"):
        raise ValueError(f"config|{str(path)!r}|a SUMO configuration (<configuration>), not "
                         f"<{root.tag}>")
    return {e.tag: e.attrib["value"] for e in root.iter() if e is not root and "value" in e.attrib}


def _check_root(path: str, key: str, tag: str, expected: str) -> None:
    """That a SUMO input file is XML with the root SUMO expects: its first element only (a
    network is megabytes), so a file that is not one is an error here, not SUMO's later."""
    try:
        _, root = next(ET.iterparse(path, events=("start",)))
    except (ET.ParseError, StopIteration) as e:
        raise ValueError(f"{key}|{path!r}|{expected}; the file is not XML ({e})") from None
    if root.tag != tag:
        raise ValueError(f"{key}|{path!r}|{expected}; its root element is <{root.tag}>")


def in_effect(section: SumoSection, context: dict) -> dict[str, Any]:
    """What ``section`` stands for: SUMO's ``step``, ``begin`` and ``end`` in effect and its
    ``net_file`` and ``route_files`` (keys relative to the section); attached to a running
    simulation (``context["attached"]``), its step and nothing else."""
    if context.get("attached"):
        given = [k for k in _STARTING_KEYS if k in section.model_fields_set]
        if given:
            raise ValueError(f"{given[0]}|{getattr(section, given[0])!r}|no {given[0]} "
                             "here: the simulation postcrash attaches to is running "
                             "already (attach takes cg_to_front and neighbour_radius)")
        return dict(step=context["step_length"], begin=None, end=None, net_file=None,
                    route_files=[])
    config = section.config
    options = read_sumocfg(Path(config)) if config else {}
    here = Path(config).parent if config else Path(".")

    def option(name: str, cast, default):
        if name not in options:
            return default
        try:
            return cast(options[name])
        except ValueError:
            raise ValueError(f"config|{config!r}|a {name} that is a number, not "
                             f"{options[name]!r}") from None

    net_file = section.network or (str((here / options["net-file"]).resolve())
                                   if "net-file" in options else None)
    if net_file is None:
        raise ValueError("network|missing|a network (or a config with a net-file)")
    if section.routes is not None:
        routes = section.routes
        route_files = [routes] if isinstance(routes, str) else list(routes)
    elif config is None:
        raise ValueError("routes|missing|route files (or a config with them)")
    else:
        route_files = [str((here / f.strip()).resolve())
                       for f in options.get("route-files", "").split(",") if f.strip()]
    for f in [net_file, *route_files]:
        if not Path(f).is_file():
            raise ValueError(f"config|{config!r}|a config whose files exist ({f} does not)")
    _check_root(net_file, "network" if section.network else "config", "net",
                "a SUMO network (<net>, as netconvert writes)")
    for f in route_files:
        _check_root(f, "routes" if section.routes is not None else "config", "routes",
                    "a SUMO route file (<routes>)")
    return dict(
        step=section.step_length or option("step-length", float,
                                           1.0 if config else DEFAULT_STEP_S),
        begin=option("begin", float, 0.0),
        end=section.end or option("end", float, None if config else DEFAULT_END_S),
        net_file=net_file, route_files=route_files)


def host_step(scenario: Scenario, context: dict) -> tuple[float, str] | None:
    """SUMO's step a sub-step must divide, and what it is; None before a [sumo] section there
    is (``check`` refuses its absence)."""
    if context.get("attached"):
        step = context["step_length"]
        return step, f"the simulation's step ({step:g} s)"
    if scenario.sumo is not None:
        return scenario.sumo.step, f"SUMO's step ({scenario.sumo.step:g} s)"
    return None


def check(scenario: Scenario, context: dict) -> None:
    """The sub-step fits SUMO's step, and each impact is on SUMO's clock, within its begin and
    end, one a vehicle."""
    hint = (scenario.log_interval, scenario.control.rate_hz)
    if context.get("attached"):
        step = context["step_length"]
        if not whole(step, scenario.substep):
            raise ValueError(f"substep|{scenario.substep}|a step that divides the "
                             f"simulation's step length ({step} s): "
                             f"{fitting_hint(step, *hint)}, or no substep")
        return  # the impact's time is checked against the running simulation's clock
    if scenario.sumo is None:
        raise ValueError("sumo|missing|a [sumo] section with a config, or a network and "
                         "routes")
    step = scenario.sumo.step
    if not whole(step, scenario.substep):
        raise ValueError(f"sumo.step_length|{step}|a whole number of substeps "
                         f"(substep = {scenario.substep}; {fitting_hint(step, *hint)} would "
                         "do, as would no substep)")
    listed = isinstance(scenario.collision, list)
    events = scenario.collision if listed else [scenario.collision]
    seen = set()
    begin, end = scenario.sumo.begin, scenario.sumo.end_s
    for i, event in enumerate(events):
        key = f"collision[{i}]" if listed else "collision"
        if end is not None and event.time >= end:  # the window's own: sumo/window.py
            last = end - (step if scenario.metrics.allow_truncated else scenario.duration)
            raise ValueError(f"{key}.time|{event.time}|an impact before SUMO's end "
                             f"({end:g} s): at most {last:g} s")
        if event.time < begin:
            raise ValueError(f"{key}.time|{event.time}|a time after the simulation's "
                             f"begin ({begin} s)")
        if not whole_or_zero(event.time - begin, step):
            raise ValueError(f"{key}.time|{event.time}|a whole number of SUMO steps "
                             f"({step} s)" + (f" from its begin ({begin} s)" if begin else ""))
        if event.enabled and event.vehicle in seen:
            raise ValueError(f"{key}.vehicle|{event.vehicle!r}|one impact per vehicle")
        seen.add(event.vehicle)


RULES = HostRules(step=host_step, check=check, in_effect=in_effect)
