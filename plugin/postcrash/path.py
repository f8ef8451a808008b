"""The reference path a run is measured against and steered along: a lane centreline as a
polyline, smoothed where it comes from a road network (DESIGN §2)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_splprep
from scipy.ndimage import gaussian_filter1d

from postcrash.track import N_PATH, PKAPPA, PS, PTHETA, PX, PY, project

# Smoothing a lane centreline: the spline stays about this close (RMS) to the polyline it
# smooths, so that a vehicle SUMO drives along the polyline measures a few cm from it at most.
SMOOTH_RMS_M = 0.01
_DENSIFY_M = 2.0  # polyline points at most this far apart before the spline fit
_SAMPLE_M = 1.0  # spacing of the smoothed path's vertices
# The curvature for control is the spline's averaged over this length (a Gaussian's standard
# deviation): the steering follows the road's bends, not the spline's wiggles at a kink.
KAPPA_SMOOTH_M = 5.0
_COLLINEAR_M = 1e-6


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


def frenet_speed(kappa: np.ndarray, e_y: np.ndarray, e_psi: np.ndarray, vx: np.ndarray,
                 vy: np.ndarray) -> np.ndarray:
    """The speed along the path, s' = (vx·cos e_ψ − vy·sin e_ψ) / (1 − κ·e_y) (the Frenet
    frame; e_ψ against the path's direction)."""
    return (vx * np.cos(e_psi) - vy * np.sin(e_psi)) / (1.0 - kappa * e_y)


class ReferencePath:
    """A polyline in the world frame, extended beyond its ends along its first and last
    segments, so that a vehicle pushed past either end still has a defined error."""

    def __init__(self, points: np.ndarray, heading: np.ndarray | None = None,
                 curvature: np.ndarray | None = None) -> None:
        """``heading`` and ``curvature`` at the points (a smoothed path knows them); without
        them the path's direction at a vertex is the bisector of its segments and κ is 0."""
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
        vertex = np.concatenate([[True], keep])
        self.points = pts[vertex]
        # A smoothed path knows its direction at its points: between them it is interpolated
        # (a polyline's is its segment's; on a 20 m ring points a metre apart would make it a
        # ±1.2° saw-tooth).
        self._interpolated = heading is not None
        if heading is None:
            inner = np.arctan2(self._vertex_dir[:, 1], self._vertex_dir[:, 0])
            heading = np.unwrap(np.concatenate([self._heading[:1], inner, self._heading[-1:]]))
        else:
            heading = np.asarray(heading, dtype=np.float64)[vertex]
        self.heading_at_points = heading
        self.curvature = (np.zeros(len(self.points)) if curvature is None
                          else np.asarray(curvature, dtype=np.float64)[vertex])

    @classmethod
    def smoothed(cls, points: np.ndarray, rms_m: float = SMOOTH_RMS_M,
                 transition_m: float = 0.0) -> ReferencePath:
        """A lane's centreline through ``points`` (SUMO lane shapes joined along a route, an
        OpenStreetMap polyline with kinks), smoothed by a parametric cubic smoothing spline
        (scipy) whose RMS distance from the polyline is ``rms_m``, sampled every metre.
        A straight polyline stays exactly the straight line.

        ``transition_m`` > 0: the path a car can drive along the lane (a road without
        transition curves steps its curvature from a straight to an arc, which no steering
        follows): the polyline's points, a metre apart, averaged along it by a Gaussian of
        this standard deviation first, and the heading and curvature both the spline's own,
        so that they agree (κ = dθ/ds). It cuts an arc of curvature κ by about κ·σ²/2
        (0.16 m at σ = 2.5 m on a 20 m radius)."""
        pts = _densify(np.asarray(points, dtype=np.float64), _DENSIFY_M)
        if transition_m > 0.0 and len(pts) >= 2:
            pts = _averaged(pts, transition_m)
        if len(pts) < 2:
            raise ValueError(f"a reference path needs two distinct points, got {len(pts)}")
        chord = pts[-1] - pts[0]
        normal = np.array([-chord[1], chord[0]]) / max(np.hypot(*chord), 1e-300)
        if len(pts) < 4 or np.abs((pts - pts[0]) @ normal).max() < _COLLINEAR_M:
            return cls(pts[[0, -1]] if len(pts) >= 2 else pts)
        station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        spline, _ = make_splprep([pts[:, 0], pts[:, 1]], u=station, s=len(pts) * rms_m ** 2)
        s = np.linspace(0.0, station[-1], max(2, int(np.ceil(station[-1] / _SAMPLE_M)) + 1))
        xy, d1, d2 = spline(s), spline.derivative(1)(s), spline.derivative(2)(s)
        heading = np.unwrap(np.arctan2(d1[1], d1[0]))
        kappa = (d1[0] * d2[1] - d1[1] * d2[0]) / np.hypot(d1[0], d1[1]) ** 3
        if transition_m <= 0.0:
            kappa = gaussian_filter1d(kappa, KAPPA_SMOOTH_M / (s[1] - s[0]), mode="nearest")
        return cls(xy.T, heading=heading, curvature=kappa)

    def table(self) -> np.ndarray:
        """The path for the compiled kernels, one row a vertex (columns PX ... PS)."""
        out = np.empty((len(self.points), N_PATH))
        out[:, PX], out[:, PY] = self.points[:, 0], self.points[:, 1]
        out[:, PTHETA], out[:, PKAPPA] = self.heading_at_points, self.curvature
        out[:, PS] = np.concatenate([[0.0], np.cumsum(self._length)])
        return out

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

    def along(self, x: np.ndarray, y: np.ndarray,
              psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lateral error, heading error, station) of a run's samples (1-D), in order: each
        projected from the segment of the one before, from the path's start, as the kernels
        follow the path (track.project). A path that comes back near itself (a closed track
        going round again, a junction's turn) is measured where the run is on it, not where
        it passes closest; ``errors`` takes the nearest point. On a one-segment path:
        ``errors``, bit for bit, and the distance along it."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if len(self._length) == 1:
            e_y, e_psi = self.errors(x, y, psi)
            (x0, y0), (dx, dy) = self._start[0], self._dir[0]
            return e_y, e_psi, (x - x0) * dx + (y - y0) * dy
        table = self.table()
        lateral, heading, station = (np.empty(len(x)) for _ in range(3))
        segment = 0
        for k in range(len(x)):
            segment, lateral[k], heading[k], station[k] = project(table, x[k], y[k], segment)
        return lateral, wrap_angle(np.asarray(psi) - heading), station

    def curvature_along(self, station: np.ndarray) -> np.ndarray:
        """κ of the path at stations (0 on a path without curvature)."""
        if not self.curvature.any():
            return np.zeros(np.shape(station))
        return np.interp(station, self.table()[:, PS], self.curvature)

    def curvature_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """κ of the path at the projections of the points (0 on a path without curvature)."""
        if not self.curvature.any():
            return np.zeros(np.shape(x))
        return np.interp(np.vectorize(self.station)(x, y), self.table()[:, PS], self.curvature)

    def yaw_rate_error(self, x: np.ndarray, y: np.ndarray, psi: np.ndarray, vx: np.ndarray,
                       vy: np.ndarray, wz: np.ndarray) -> np.ndarray:
        """wz minus the path's turn rate at the car's speed along it, κ·s' with
        s' = (vx·cos e_ψ − vy·sin e_ψ) / (1 − κ·e_y) (the Frenet frame), for a run's samples in
        order (``along``); wz on a straight path, bit for bit."""
        wz = np.asarray(wz, dtype=np.float64)
        if not self.curvature.any():
            return wz
        e_y, e_psi, station = self.along(x, y, psi)
        kappa = self.curvature_along(station)
        return wz - kappa * frenet_speed(kappa, e_y, e_psi, vx, vy)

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
        if self._interpolated:
            share = np.clip(np.take_along_axis(along, pick, axis=-1)[..., 0]
                            / self._length[seg], 0.0, 1.0)
            h = self.heading_at_points
            heading = h[seg] + share * (h[seg + 1] - h[seg])
        else:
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
            if not self._interpolated:
                heading = np.where(at_vertex, np.arctan2(vdir[..., 1], vdir[..., 0]), heading)
        return lateral_error, wrap_angle(np.asarray(psi) - heading)


def _averaged(points: np.ndarray, sigma_m: float) -> np.ndarray:
    """The polyline resampled every ``_SAMPLE_M`` of its length and averaged along it by a
    Gaussian of standard deviation ``sigma_m``; its ends extended along their segments, so that
    they stay where they are."""
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    n = max(2, int(np.ceil(station[-1] / _SAMPLE_M)) + 1)
    s = np.linspace(0.0, station[-1], n)
    xy = np.stack([np.interp(s, station, points[:, i]) for i in (0, 1)], axis=1)
    pad = int(np.ceil(4.0 * sigma_m / (s[1] - s[0]))) + 1
    head = xy[0] - (xy[1] - xy[0]) * np.arange(pad, 0, -1)[:, None]
    tail = xy[-1] + (xy[-1] - xy[-2]) * np.arange(1, pad + 1)[:, None]
    extended = np.concatenate([head, xy, tail])
    smooth = gaussian_filter1d(extended, sigma_m / (s[1] - s[0]), axis=0, mode="nearest")
    return smooth[pad:-pad]


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline with points at most ``spacing`` apart, repeated points dropped."""
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"a reference path needs (x, y) points, got {points.shape}")
    length = np.hypot(*np.diff(points, axis=0).T)
    points = points[np.concatenate([[True], length > 0.0])]
    out = [points[:1]]
    for start, end in zip(points[:-1], points[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(end - start)) / spacing)))
        out.append(start + (end - start) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)
