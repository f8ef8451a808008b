"""Where a vehicle is on its reference path, compiled for the kernels: the projection onto the
path's table (``ReferencePath.table``) and the path's curvature at a station.

A projection starts at the segment of the last one and walks to the nearest segment: a vehicle
moves a few centimetres between two updates, so the walk is a step or two.
"""

from __future__ import annotations

import math

from numba import njit

# Columns of the table the compiled kernels read a path from (``ReferencePath.table``): the
# vertices' position, the path's direction there (unwrapped along the path), the curvature for
# control, and the station.
PX, PY, PTHETA, PKAPPA, PS = range(5)
N_PATH = 5


@njit(cache=True, forceinline=True)
def wrap(a):
    """An angle in [-π, π)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, forceinline=True)
def _along(path, i, x, y):
    """(u, lateral, length) of (x, y) on segment i: u in units of the segment (0 at its start,
    1 at its end), lateral distance from its chord (left positive)."""
    dx = path[i + 1, PX] - path[i, PX]
    dy = path[i + 1, PY] - path[i, PY]
    length = math.sqrt(dx * dx + dy * dy)
    rx, ry = x - path[i, PX], y - path[i, PY]
    return (rx * dx + ry * dy) / (length * length), (dx * ry - dy * rx) / length, length


@njit(cache=True)
def project(path, x, y, start):
    """(segment, lateral error, path direction, station) of the point (x, y); ``start`` is the
    segment to search from. The path's first and last segments extend beyond its ends."""
    last = path.shape[0] - 2
    i = min(max(int(start), 0), last)
    u, lateral, _ = _along(path, i, x, y)
    for _ in range(path.shape[0]):
        if u > 1.0 and i < last:
            nu, nlat, _ = _along(path, i + 1, x, y)
        elif u < 0.0 and i > 0:
            nu, nlat, _ = _along(path, i - 1, x, y)
        else:
            break
        if (u > 1.0 and nu < 0.0) or (u < 0.0 and nu > 1.0):
            break  # outside a bend, off both segments' ends: keep this one
        i = i + 1 if u > 1.0 else i - 1
        u, lateral = nu, nlat
    w = min(max(u, 0.0), 1.0)
    theta = path[i, PTHETA] + w * (path[i + 1, PTHETA] - path[i, PTHETA])
    station = path[i, PS] + u * (path[i + 1, PS] - path[i, PS])
    return i, lateral, theta, station


@njit(cache=True)
def curvature_at(path, station):
    """κ of the path at a station (linear between vertices; the ends' values beyond them)."""
    n = path.shape[0]
    if station <= path[0, PS]:
        return path[0, PKAPPA]
    if station >= path[n - 1, PS]:
        return path[n - 1, PKAPPA]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if path[mid, PS] <= station:
            lo = mid
        else:
            hi = mid
    w = (station - path[lo, PS]) / (path[hi, PS] - path[lo, PS])
    return path[lo, PKAPPA] + w * (path[hi, PKAPPA] - path[lo, PKAPPA])
