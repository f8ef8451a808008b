"""The reference path a run is measured against: a lane centreline as a polyline."""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle in (-π, π]; angles already there are returned unchanged, bit for bit."""
    a = np.asarray(a, dtype=np.float64)
    inside = (a > -np.pi) & (a <= np.pi)
    if inside.all():
        return a
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    # np.mod may round up to 2π, which would give -π: that angle is π.
    wrapped = np.where(wrapped <= -np.pi, np.pi, wrapped)
    return np.where(inside, a, wrapped)


class ReferencePath:
    """A polyline in the world frame, extended beyond its ends along its first and last
    segments, so that a vehicle pushed past either end still has a defined error."""

    def __init__(self, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"a reference path needs at least two (x, y) points, got {pts.shape}")
        seg = np.diff(pts, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        keep = length > 0.0
        if not keep.any():
            raise ValueError("a reference path needs two distinct points")
        self._start = pts[:-1][keep]
        self._length = length[keep]
        self._station0 = np.concatenate([[0.0], np.cumsum(self._length)[:-1]])
        self.length = float(self._length.sum())
        self._dir = seg[keep] / self._length[:, None]
        self._heading = np.arctan2(self._dir[:, 1], self._dir[:, 0])
        # Direction at each vertex between two segments: the bisector, for points nearest to it.
        bisector = self._dir[:-1] + self._dir[1:]
        norm = np.hypot(bisector[:, 0], bisector[:, 1])
        reversal = norm < 1e-12
        bisector[reversal] = self._dir[1:][reversal]
        norm[reversal] = 1.0
        self._vertex_dir = bisector / norm[:, None]

    @classmethod
    def straight(cls, x0: float = 0.0, y0: float = 0.0, heading: float = 0.0) -> ReferencePath:
        """A straight line through (x0, y0) along ``heading``; the paper's path is Y = 0."""
        return cls(np.array([[x0, y0], [x0 + np.cos(heading), y0 + np.sin(heading)]]))

    def station(self, x: float, y: float) -> float:
        """Distance along the path of the nearest point to (x, y); below 0 before its start and
        beyond ``length`` past its end (the ends extend along the first and last segments)."""
        rx, ry = x - self._start[:, 0], y - self._start[:, 1]
        along = rx * self._dir[:, 0] + ry * self._dir[:, 1]
        lateral = self._dir[:, 0] * ry - self._dir[:, 1] * rx
        lo = np.zeros_like(self._length)
        hi = self._length.copy()
        lo[0], hi[-1] = -np.inf, np.inf
        seg = int(np.argmin(np.hypot(lateral, np.clip(along, lo, hi) - along)))
        return float(self._station0[seg] + np.clip(along[seg], lo[seg], hi[seg]))

    def errors(self, x: np.ndarray, y: np.ndarray,
               psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lateral error, heading error) of CG positions and yaws against the path.

        The lateral error is the signed distance to the nearest point of the path, left of the
        direction of travel positive; the heading error is ψ minus the path's direction there,
        in (-π, π].
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if len(self._length) == 1:
            # One segment is a whole line (both ends extend): no nearest segment to look for.
            (x0, y0), (dx, dy) = self._start[0], self._dir[0]
            # Along +x (the model backend's path) that is y - y0, bit for bit, in one pass.
            lateral = y - y0 if (dx, dy) == (1.0, 0.0) else dx * (y - y0) - dy * (x - x0)
            return lateral, wrap_angle(np.asarray(psi) - self._heading[0])
        rx = x[..., None] - self._start[:, 0]
        ry = y[..., None] - self._start[:, 1]
        along = rx * self._dir[:, 0] + ry * self._dir[:, 1]
        lateral = self._dir[:, 0] * ry - self._dir[:, 1] * rx
        # The first segment extends backwards and the last forwards without limit.
        lo = np.zeros_like(self._length)
        hi = self._length.copy()
        lo[0], hi[-1] = -np.inf, np.inf
        beyond = np.clip(along, lo, hi) - along
        distance = np.hypot(lateral, beyond)
        seg = np.argmin(distance, axis=-1)
        pick = seg[..., None]
        lateral_error = np.take_along_axis(lateral, pick, axis=-1)[..., 0]
        heading = self._heading[seg]
        # Nearest to a vertex (outside a corner): the distance to it, on the side given by the
        # bisector there, and the bisector's direction.
        beyond_seg = np.take_along_axis(beyond, pick, axis=-1)[..., 0]
        at_vertex = beyond_seg != 0.0
        if np.any(at_vertex):
            # Past a segment's end or before its start; the path's two ends extend without
            # limit, so the vertex is always an inner one, j in 1 .. segments - 1.
            vertex = np.where(beyond_seg < 0.0, seg + 1, seg)
            vdir = self._vertex_dir[np.clip(vertex - 1, 0, len(self._vertex_dir) - 1)]
            px = x - self._start[np.clip(vertex, 0, len(self._start) - 1), 0]
            py = y - self._start[np.clip(vertex, 0, len(self._start) - 1), 1]
            side = np.where(vdir[..., 0] * py - vdir[..., 1] * px < 0.0, -1.0, 1.0)
            corner_error = side * np.take_along_axis(distance, pick, axis=-1)[..., 0]
            lateral_error = np.where(at_vertex, corner_error, lateral_error)
            heading = np.where(at_vertex, np.arctan2(vdir[..., 1], vdir[..., 0]), heading)
        return lateral_error, wrap_angle(np.asarray(psi) - heading)
