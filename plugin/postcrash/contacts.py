"""Secondary collisions and the least gap between a struck vehicle and the traffic around it,
from oriented rectangles: the same count in every host (SUMO misses most off-lane overlaps,
highway-env freezes what it sees collide)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from postcrash.geometry import corners, gap, overlap

# A sideswipe drifts in and out of overlap from one host step to the next: contacts with the
# same vehicle within this time are one collision.
CONTACT_MERGE_S = 1.0

# (vehicle id, x, y, ψ of its centre in the world frame, length, width)
Other = tuple[str, float, float, float, float, float]


@dataclass
class ContactLog:
    min_gap_m: float = math.inf
    # One entry a collision: (other vehicle, time, x, y of the struck vehicle's CG).
    contacts: list[tuple[str, float, float, float]] = field(default_factory=list)
    _last_touch: dict[str, float] = field(default_factory=dict)

    def observe(self, t: float, ego: tuple[float, float, float, float, float],
                others: Iterable[Other], reported: Iterable[str] = ()) -> None:
        """One host step at time t: ego = (x, y, ψ, length, width) of the struck vehicle;
        ``reported`` are the vehicles the host itself says it touches."""
        ex, ey, epsi, elength, ewidth = ego
        ego_box = corners(ex, ey, epsi, elength, ewidth)
        ego_radius = 0.5 * math.hypot(elength, ewidth)
        touching = set(reported)
        for vid, x, y, psi, length, width in others:
            # The circles around both rectangles bound the gap from below: most vehicles are
            # too far to matter and skip the exact test.
            lower = math.hypot(x - ex, y - ey) - ego_radius - 0.5 * math.hypot(length, width)
            if lower >= self.min_gap_m:
                continue
            box = corners(x, y, psi, length, width)
            if overlap(ego_box, box):
                touching.add(vid)
                self.min_gap_m = 0.0
            else:
                self.min_gap_m = min(self.min_gap_m, gap(ego_box, box))
        for vid in sorted(touching):
            if t - self._last_touch.get(vid, -math.inf) > CONTACT_MERGE_S:
                self.contacts.append((vid, t, ex, ey))
            self._last_touch[vid] = t

    def touching(self, vid: str, t: float) -> None:
        """``vid`` is in contact at t already (the impact's striker): not a secondary
        collision while the contact lasts."""
        self._last_touch[vid] = t

    def record(self) -> dict[str, object]:
        return {
            "secondary_collisions": len(self.contacts),
            "secondary_collision_events": [
                {"vehicle": vid, "time_s": t, "x": x, "y": y} for vid, t, x, y in self.contacts],
            "min_gap_m": None if math.isinf(self.min_gap_m) else self.min_gap_m,
        }
