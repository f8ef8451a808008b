"""The reference path a run is measured against: a lane centreline as a polyline."""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle in (-π, π]; angles already there are returned unchanged, bit for bit."""
    a = np.asarray(a, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return np.where(np.abs(a) <= np.pi, a, wrapped)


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
        self._dir = seg[keep] / self._length[:, None]
        self._heading = np.arctan2(self._dir[:, 1], self._dir[:, 0])

    @classmethod
    def straight(cls, x0: float = 0.0, y0: float = 0.0, heading: float = 0.0) -> ReferencePath:
        """A straight line through (x0, y0) along ``heading``; the paper's path is Y = 0."""
        return cls(np.array([[x0, y0], [x0 + np.cos(heading), y0 + np.sin(heading)]]))

    def errors(self, x: np.ndarray, y: np.ndarray,
               psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lateral error, heading error) of CG positions and yaws against the path.

        The lateral error is the signed distance to the nearest point of the path, left of the
        direction of travel positive; the heading error is ψ minus the path's direction there,
        in (-π, π].
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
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
        nearest = np.argmin(distance, axis=-1)[..., None]
        lateral_error = np.take_along_axis(lateral, nearest, axis=-1)[..., 0]
        heading = self._heading[nearest[..., 0]]
        return lateral_error, wrap_angle(np.asarray(psi) - heading)
