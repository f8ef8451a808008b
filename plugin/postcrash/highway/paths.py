"""The reference paths of highway-env's roads: a lane's centreline, and a vehicle's lane
continued along its route, the path a vehicle postcrash drives recovers to; and whether a
vehicle is still on the road.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road

from postcrash.highway.frames import from_highway
from postcrash.path import ReferencePath

_LANE_SAMPLE_M = 1.0  # spacing of the points of a curved lane's reference polyline
_PATH_BEHIND_M = 30.0  # the reference path starts this far behind the ego
_PATH_MARGIN_M = 200.0  # and reaches this far beyond the recovery's duration at its speed
_JOIN_M = 1.0  # lanes of a route that end and start this close are one continuous lane
_LANE_CHANGE_M = 10.0  # the length of a lane change on the route, beyond the gap
# A next lane that starts farther than this from where a lane ends (a lane and a half of
# highway-env's 4 m), or back the other way, does not continue it: the road ends there
# (lane-keeping-v0's approach lane "continues" 135 m back at its sine lane's start;
# intersection-v0's roads out of the junction turn into the lane back in).
_LANE_GAP_M = 6.0
# highway-env's roads step their curvature (no transition curves): the reference path is the
# lane's centreline as a car drives it, its curvature changing over a few metres (path.py).
TRANSITION_M = 3.0
_BRIDGE_M = 1.0  # the route's path leaves out this much of each lane at a join
# The ego has left the road when its centre is this far outside every lane: half a lane (4 m
# in highway-env) beyond the edge, the whole vehicle is off the road's surface.
_OFF_ROAD_M = 2.0


def lane_path(network, lane_index) -> ReferencePath:
    """A lane's centreline in the world frame (sampled, unless it is straight)."""
    lane = network.get_lane(lane_index)
    return ReferencePath.smoothed(_centreline(lane, 0.0, lane.length), transition_m=TRANSITION_M)


def route_path(network, vehicle, duration: float,
               lane_index=None) -> tuple[ReferencePath, list[tuple]]:
    """The vehicle's lane (or ``lane_index``) continued along its route (or, without one,
    the lanes highway-env would take next: the closest), from a little behind it to beyond
    a recovery of ``duration`` s; and the lanes it takes."""
    index = lane_index or vehicle.lane_index
    lane = network.get_lane(index)
    start = max(0.0, lane.local_coordinates(vehicle.position)[0] - _PATH_BEHIND_M)
    need = (_PATH_BEHIND_M + _PATH_MARGIN_M
            + duration * max(float(vehicle.speed), 1.0))
    route = list(getattr(vehicle, "route", None) or [])
    spans, length = [[tuple(index), lane, start, lane.length]], lane.length - start
    while length < need:
        following = tuple(network.next_lane(index, route=route,
                                            position=lane.position(lane.length, 0.0)))
        # The end of the road (highway-env gives the lane itself); a closed track (a ring,
        # a racetrack) goes round again: a path that stopped short of its start left a car
        # 20 s round a 380 m racetrack past its end, on its straight extension.
        if following == tuple(index):
            break
        ahead = network.get_lane(following)
        end = lane.position(lane.length, 0.0)
        gap = np.linalg.norm(end - ahead.position(0.0, 0.0))
        if gap > _LANE_GAP_M or math.cos(ahead.heading_at(0.0)
                                         - lane.heading_at(lane.length)) < 0.0:
            break
        # highway-env's arcs overrun their end angle (the racetrack's by 1°, 0.35 m into
        # the next lane): the next lane from where this one ends, not back over it (a
        # polyline that doubles back is a cusp to the spline, κ of 1/m); the spline bridges
        # _BRIDGE_M either side of the join, where the lanes' headings and offsets differ.
        start = float(np.clip(ahead.local_coordinates(end)[0], 0.0, ahead.length))
        spans[-1][3] = max(spans[-1][2], lane.length - _BRIDGE_M)
        start = min(ahead.length, start + _BRIDGE_M)
        if gap > _JOIN_M:
            # The route changes lane here (a roundabout's exit from its inner lane): the
            # path changes lane over _LANE_CHANGE_M, as a driver would.
            spans[-1][3] = max(spans[-1][2], lane.length - 0.5 * _LANE_CHANGE_M)
            start = min(ahead.length, 0.5 * _LANE_CHANGE_M)
        index, lane = following, ahead
        spans.append([index, lane, start, lane.length])
        length += lane.length - start
    pieces = [_centreline(lane, start, end) for _, lane, start, end in spans]
    return (ReferencePath.smoothed(_drop_repeats(np.concatenate(pieces)),
                                   transition_m=TRANSITION_M),
            [span[0] for span in spans])


def on_road(road: Road, vehicle) -> bool:
    """Its centre within _OFF_ROAD_M of some lane of the network: its own (the closest, by
    highway-env's measure that weighs the heading in) first, then any. (A route's lanes do not
    always join: a roundabout's exit starts a little outside its ring.)"""
    if vehicle.lane.on_lane(vehicle.position, margin=_OFF_ROAD_M):
        return True
    return any(lane.on_lane(vehicle.position, margin=_OFF_ROAD_M)
               for lane in road.network.lanes_list())


def _centreline(lane, start: float, end: float) -> np.ndarray:
    """World-frame points of a lane's centreline from station ``start`` to ``end``."""
    if isinstance(lane, StraightLane):
        s = np.array([start, end])
    else:
        s = np.linspace(start, end, max(2, int((end - start) / _LANE_SAMPLE_M) + 1))
    return np.array([from_highway(*lane.position(si, 0.0), 0.0)[:2] for si in s])


def _drop_repeats(points: np.ndarray) -> np.ndarray:
    """Consecutive lanes share their end points: one of each."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return points[np.concatenate([[True], step > 1e-6])]
