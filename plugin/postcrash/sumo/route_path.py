"""The reference path of a vehicle in SUMO (DESIGN §2): the centreline of its lane continued
along its route through the junctions it would take, and the road's edges beside it.

SUMO knows the lane sequence: ``vehicle.getBestLanes`` gives, for the vehicle's lane, the lanes
on the next edges that SUMO itself would drive it along; ``lane.getLinks`` gives the lanes a
lane leads to and the internal (junction) lanes on the way. The lane shapes, joined end to end,
are smoothed into a ``ReferencePath``: a few cm from the polylines SUMO drives along, with a
curvature for control that follows the road's bends rather than its polyline kinks.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from postcrash.path import ReferencePath

BEHIND_M = 50.0  # the path starts this far behind the vehicle's front, far from its CG
# A link as lane.getLinks reports it: (approached lane, has priority, is open, has foe,
# approached internal lane, state, direction, length).
_LINK_TO, _LINK_VIA = 0, 4
_BESTLANES_LANE, _BESTLANES_CONTINUATION = 0, 5
_CUT_M = 1e-3  # polyline vertices this close to a cut are dropped (no near-zero segments)
# The spline's RMS distance from the joined lane shapes (path.SMOOTH_RMS_M is 1 cm). A smoothing
# spline spends its whole squared-error budget where the shapes bend most: in a window of
# straight stretches and polyline kinks it all goes to the kinks, which it then cuts by more
# than a vehicle does (SUMO drives the front along the shapes and points the vehicle from its
# back to its front, so its CG cuts a kink of θ by about length·θ/4: 4 cm at 2°). On
# networks/curved_motorway (kinks up to 2.5°) a car SUMO drives is up to 7 cm from the path
# at 1 cm, 3.5 cm at 5 mm; at 3 mm and below the curvature turns spiky at the junctions.
SMOOTH_RMS_M = 0.005


@dataclass(frozen=True)
class RoutePath:
    """A vehicle's lane along its route: the smoothed path, the lanes it was made of, and the
    road's edges beside it.

    From station ``stretch_start_m[i]`` of ``path`` on (where ``lanes[i]`` starts) the road's
    right and left edges lie at lateral errors ``right_edge_m[i]`` (negative) and
    ``left_edge_m[i]``: the lane's own half width plus the widths of the other lanes of its
    edge on either side. The road along the route is the vehicle's edges, each as wide as
    SUMO has it; a lane the route does not take (an exit) is off the road.
    """

    path: ReferencePath
    lanes: tuple[str, ...]
    stretch_start_m: np.ndarray
    right_edge_m: np.ndarray
    left_edge_m: np.ndarray

    def road_edges(self, station_m: float) -> tuple[float, float]:
        """(right, left) lateral offsets of the road's edges from the path at a station."""
        i = int(np.searchsorted(self.stretch_start_m, station_m, side="right")) - 1
        i = min(max(i, 0), len(self.stretch_start_m) - 1)
        return float(self.right_edge_m[i]), float(self.left_edge_m[i])

    def off_road(self, x: float, y: float, psi: float, margin_m: float = 0.0) -> bool:
        """Whether a CG at (x, y) lies beyond the road's right or left edge (by more than
        ``margin_m``)."""
        e_y = float(self.path.errors([x], [y], [psi])[0][0])
        right, left = self.road_edges(self.path.station(x, y))
        return e_y < right - margin_m or e_y > left + margin_m


def route_path(sim: ModuleType, vid: str, ahead_m: float,
               behind_m: float = BEHIND_M) -> RoutePath:
    """The path of vehicle ``vid`` (SUMO driving it now) from ``behind_m`` behind its front
    bumper to ``ahead_m`` ahead of it, along its lane and its route. It is shorter where the
    lanes end first (the route's end, or a lane that does not go on along the route) or start
    (the route's first edge); the path extends linearly past its ends."""
    lane = sim.vehicle.getLaneID(vid)
    route = sim.vehicle.getRoute(vid)
    index = sim.vehicle.getRouteIndex(vid)
    front = sim.vehicle.getLanePosition(vid) * _geometry_factor(sim, lane)
    internal = lane.startswith(":")
    # On a junction SUMO counts the vehicle to the edge before it and gives the best lanes of
    # the edge after it: the vehicle's lane there is where its internal lanes lead.
    after = _onward(sim, lane) if internal else []
    ahead = _length(sim, lane) - front + sum(_length(sim, x) for x in after)
    after += _lanes_ahead(sim, vid, after[-1] if after else lane,
                          route[index + (2 if internal else 1):], ahead_m - ahead)
    before: list[str] = []
    front_station, target = front, lane  # the front's station along the lanes' shapes
    for edge in reversed(route[: index + (1 if internal else 0)]):
        if front_station >= behind_m:
            break
        stretch = _lanes_into(sim, edge, target)
        if not stretch:
            break
        before = stretch + before
        front_station += sum(_length(sim, x) for x in stretch)
        target = stretch[0]
    return _assemble(sim, before + [lane] + after, front_station, behind_m, ahead_m)


def _lanes_ahead(sim: ModuleType, vid: str, lane: str, edges: list[str],
                 needed_m: float) -> list[str]:
    """The internal and normal lanes from ``lane`` along ``edges`` for ``needed_m``: where a
    lane leads to several lanes of the next edge, the one SUMO's best lanes continue on."""
    best = next((set(b[_BESTLANES_CONTINUATION]) for b in sim.vehicle.getBestLanes(vid)
                 if b[_BESTLANES_LANE] == lane), set())
    out: list[str] = []
    for edge in edges:
        if needed_m <= 0.0:
            break
        options = [(to, via) for to, via in _links(sim, lane) if sim.lane.getEdgeID(to) == edge]
        if not options:
            break  # the lane does not go on along the route
        to, via = next((o for o in options if o[0] in best), options[0])
        out += via + [to]
        needed_m -= sum(_length(sim, x) for x in via + [to])
        lane = to
    return out


def _lanes_into(sim: ModuleType, edge: str, target: str) -> list[str]:
    """The lane of ``edge`` that leads into ``target`` (a lane of the next edge or an internal
    lane on the way), and the internal lanes between them; empty if none does."""
    for i in range(sim.edge.getLaneNumber(edge)):
        lane = f"{edge}_{i}"
        for to, via in _links(sim, lane):
            way = via + [to]
            if target in way:
                return [lane] + way[: way.index(target)]
    return []


def _links(sim: ModuleType, lane: str) -> list[tuple[str, list[str]]]:
    """The lanes a normal lane leads to, each with the internal lanes on the way."""
    out = []
    for link in sim.lane.getLinks(lane):
        via = link[_LINK_VIA]
        out.append((link[_LINK_TO], [via] + _onward(sim, via)[:-1] if via else []))
    return out


def _onward(sim: ModuleType, lane: str) -> list[str]:
    """From an internal lane: the internal lanes after it and the normal lane they lead to
    (an internal lane has one successor)."""
    out = []
    while lane.startswith(":") and (links := sim.lane.getLinks(lane)):
        lane = links[0][_LINK_TO]
        out.append(lane)
    return out


def _length(sim: ModuleType, lane: str) -> float:
    shape = np.asarray(sim.lane.getShape(lane))
    return float(np.hypot(*np.diff(shape, axis=0).T).sum())


def _geometry_factor(sim: ModuleType, lane: str) -> float:
    """SUMO places a vehicle at lane position p at p times this along the lane's shape (a
    curved lane's shape is longer or shorter than the edge's length)."""
    return _length(sim, lane) / sim.lane.getLength(lane)


def _assemble(sim: ModuleType, lanes: list[str], front_m: float, behind_m: float,
              ahead_m: float) -> RoutePath:
    """Join the lanes' shapes, cut them to [front − behind, front + ahead] (stations along the
    joined shapes), smooth, and lay the road's edges along the result."""
    points, starts = [], []
    station = 0.0
    for lane in lanes:
        shape = np.asarray(sim.lane.getShape(lane), dtype=np.float64)
        if points and np.array_equal(points[-1][-1], shape[0]):
            shape = shape[1:]  # the joint, shared by the two lanes
        starts.append(station)
        if len(shape):
            joined = np.vstack([points[-1][-1:], shape]) if points else shape
            station += float(np.hypot(*np.diff(joined, axis=0).T).sum())
            points.append(shape)
    polyline = np.vstack(points)
    lo, hi = max(0.0, front_m - behind_m), min(station, front_m + ahead_m)
    path = ReferencePath.smoothed(_cut(polyline, lo, hi), rms_m=SMOOTH_RMS_M)
    starts = np.asarray(starts)
    ends = np.append(starts[1:], station)
    keep = (ends > lo) & (starts < hi)
    right, left = zip(*(_road_edges(sim, lane) for lane in lanes), strict=True)
    return RoutePath(path=path, lanes=tuple(x for x, k in zip(lanes, keep, strict=True) if k),
                     stretch_start_m=np.maximum(starts[keep] - lo, 0.0),
                     right_edge_m=np.asarray(right)[keep], left_edge_m=np.asarray(left)[keep])


def _cut(polyline: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The part of a polyline between two of its stations."""
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(polyline, axis=0).T))])
    inner = polyline[(station > lo + _CUT_M) & (station < hi - _CUT_M)]
    ends = [np.interp(s, station, polyline[:, k]) for s in (lo, hi) for k in (0, 1)]
    return np.vstack([ends[:2], inner, ends[2:]])


def _road_edges(sim: ModuleType, lane: str) -> tuple[float, float]:
    """The lateral offsets of the right and left edges of a lane's edge from its centre."""
    edge = sim.lane.getEdgeID(lane)
    index = int(lane.rsplit("_", 1)[1])
    widths = [sim.lane.getWidth(f"{edge}_{i}") for i in range(sim.edge.getLaneNumber(edge))]
    half = 0.5 * widths[index]
    return -(half + sum(widths[:index])), half + sum(widths[index + 1:])
