"""Oriented rectangles of vehicles: overlap and gap, for counting secondary collisions that a
host's own collision check misses (SUMO does not see most off-lane overlaps).

Plain Python floats: a rectangle has four corners, and numpy's call overhead would dominate.
"""

from __future__ import annotations

import math

Polygon = list[tuple[float, float]]


def corners(x: float, y: float, psi: float, length: float, width: float) -> Polygon:
    """The 4 corners (counter-clockwise) of a rectangle centred at (x, y) with heading ψ."""
    c, s = math.cos(psi), math.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    return [(x + lx * c - ly * s, y + lx * s + ly * c)
            for lx, ly in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]


def _separated_along_edges(a: Polygon, b: Polygon) -> bool:
    n = len(a)
    for i in range(n):
        (x0, y0), (x1, y1) = a[i], a[(i + 1) % n]
        ax, ay = y0 - y1, x1 - x0  # the edge's normal
        pa = [px * ax + py * ay for px, py in a]
        pb = [px * ax + py * ay for px, py in b]
        if max(pa) <= min(pb) or max(pb) <= min(pa):
            return True
    return False


def overlap(a: Polygon, b: Polygon) -> bool:
    """Whether two convex polygons overlap (separating-axis test; touching is not overlap)."""
    return not (_separated_along_edges(a, b) or _separated_along_edges(b, a))


def _point_segment(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    abx, aby = b[0] - a[0], b[1] - a[1]
    t = ((px - a[0]) * abx + (py - a[1]) * aby) / (abx * abx + aby * aby)
    t = min(1.0, max(0.0, t))
    return math.hypot(px - a[0] - t * abx, py - a[1] - t * aby)


def gap(a: Polygon, b: Polygon) -> float:
    """Least distance between two convex polygons; 0 where they overlap."""
    if overlap(a, b):
        return 0.0
    best = math.inf
    for poly, other in ((a, b), (b, a)):
        n = len(other)
        for i in range(n):
            for px, py in poly:
                best = min(best, _point_segment(px, py, other[i], other[(i + 1) % n]))
    return best
