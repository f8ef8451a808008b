"""The host simulators a scenario's ``backend`` names, and the rules of theirs its validation
applies.

A host registers under its backend's name as gymnasium registers an environment: by an entry
point, ``"module:attribute"``, imported only when a scenario of that backend is validated. So the
schema (``postcrash.scenario``) imports no host, and a host's own checks (is this ``.sumocfg``
readable, is this a registered environment) live in the host's package. ``postcrash``
registers its two hosts when it is imported::

    hosts.register("sumo", "postcrash.sumo.config:RULES")

Each rule raises ``ValueError("key|value|expected")``, as a section's validator does: the
scenario's error message is made from it (``postcrash.scenario.loading``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class HostRules:
    """What a scenario's validation asks of its host. Each rule takes the scenario (or the
    host's section) and the validation's ``context`` (what a running host fixes: its step
    length, its frequencies).

    Attributes:
        step: The host's step a sub-step must divide, in s, and what it is (for an error), or
            None where the scenario has no step yet (``check`` refuses that). Asked first,
            before the schema's own checks: what the step comes from is checked here.
        check: The host's checks of the whole scenario, after the schema's own.
        in_effect: What the host's own section stands for in effect (SUMO: the config's
            files, step, begin and end), asked by the section's validator; None: the section
            is all there is.
    """

    step: Callable[[Any, dict], tuple[float, str] | None]
    check: Callable[[Any, dict], None]
    in_effect: Callable[[Any, dict], dict[str, Any]] | None = None


_ENTRY_POINTS: dict[str, str] = {}
_LOADED: dict[str, HostRules] = {}


def register(backend: str, entry_point: str) -> None:
    """Register the host of ``backend`` (idempotent): ``entry_point`` names its HostRules."""
    if _ENTRY_POINTS.get(backend) != entry_point:
        _ENTRY_POINTS[backend] = entry_point
        _LOADED.pop(backend, None)


def rules(backend: str) -> HostRules | None:
    """The rules of ``backend``'s host; None for a backend without one (``model``)."""
    if backend not in _LOADED:
        if backend not in _ENTRY_POINTS:
            return None
        module, _, attribute = _ENTRY_POINTS[backend].partition(":")
        _LOADED[backend] = getattr(importlib.import_module(module), attribute)
    return _LOADED[backend]
