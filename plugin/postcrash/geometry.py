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


def _outward(poly: Polygon, i: int) -> tuple[float, float]:
    """The unit outward normal of edge i of a counter-clockwise polygon."""
    (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % len(poly)]
    nx, ny = y1 - y0, x0 - x1
    norm = math.hypot(nx, ny)
    return nx / norm, ny / norm


def penetration(a: Polygon, b: Polygon) -> tuple[float, tuple[float, float],
                                                  tuple[float, float]] | None:
    """How two overlapping convex polygons (counter-clockwise) touch, or None if they do not
    (DESIGN §3.9): (depth, contact point, normal).

    The axis of least penetration among the faces of both: the face crossed, and the corner of
    the other polygon deepest behind it. The depth is how far that corner is behind the face;
    the contact point is halfway between the corner and the face; the normal is the face's,
    directed from b towards a: the direction of the impulse on a.
    """
    best: tuple[float, tuple[float, float], tuple[float, float]] | None = None
    for owner, other, sign in ((a, b, -1.0), (b, a, 1.0)):
        for i in range(len(owner)):
            mx, my = _outward(owner, i)
            face = owner[i][0] * mx + owner[i][1] * my
            # The other polygon's corner deepest behind this face.
            cx, cy = min(other, key=lambda p: p[0] * mx + p[1] * my)
            depth = face - (cx * mx + cy * my)
            if depth <= 0.0:
                return None  # a separating axis
            if best is None or depth < best[0]:
                point = (cx + 0.5 * depth * mx, cy + 0.5 * depth * my)
                best = (depth, point, (sign * mx, sign * my))
    return best
