"""Where a batch run's wall time goes: SUMO, the kernel and the contacts (the results row's
``sumo_s``, ``kernel_s``, ``contacts_s`` and ``adapter_s``).

The clocks run only inside ``measured()`` (a batch run); elsewhere each timed place costs one
test of ``active``. Nothing here enters a run's metrics.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


@dataclass
class Costs:
    """Seconds of one run: ``sumo_s`` SUMO's own (start, steps without postcrash's step
    listeners, close), ``kernel_s`` the model's integration, ``contacts_s`` the contact search
    and impulses (the kernel inside it not counted twice), ``adapter_s`` the rest of the step
    listeners (their libsumo calls and Python)."""

    sumo_s: float = 0.0
    kernel_s: float = 0.0
    contacts_s: float = 0.0
    listeners_s: float = 0.0

    def columns(self, sumo: bool) -> dict[str, float | None]:
        """The results row's columns; SUMO's and the adapter's null for another host."""
        adapter = self.listeners_s - self.kernel_s - self.contacts_s
        return {"sumo_s": self.sumo_s if sumo else None, "kernel_s": self.kernel_s,
                "contacts_s": self.contacts_s, "adapter_s": max(adapter, 0.0) if sumo else None}


active: Costs | None = None


@contextmanager
def measured() -> Iterator[Costs]:
    """The clocks on for what runs inside, into the ``Costs`` given."""
    global active
    costs = active = Costs()
    try:
        yield costs
    finally:
        active = None
