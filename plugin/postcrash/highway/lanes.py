"""A vehicle postcrash holds as a wreck, or drives slower than the one asking, is seen in every
lane its body covers (DESIGN §3.9), as highway-env's traffic sees a car in its own lane.

highway-env's IDM and MOBIL find the vehicle ahead and behind in a lane with
``Road.neighbour_vehicles``, which takes a vehicle to be on a lane when its centre is within the
lane's half-width plus 1 m (``lane.on_lane(..., margin=1)``). One metre is half a highway-env
car's width: an upright car is on every lane its body reaches. A car turned across the road
reaches further, up to half its length: at rest at 90° with its centre 3.5 m from a lane's
centreline it covers the lane's outer metre, and highway-env's traffic in that lane would drive
into it. Here the body's corners (``Vehicle.polygon``) against each lane's lateral extent decide
which lanes it covers; for an upright car the answer is highway-env's own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def covers(lane, polygon: np.ndarray) -> bool:
    """Whether a body, its corners in highway-env's frame, overlaps ``lane``: the corners'
    lateral span against the lane's width, their longitudinal span against the lane's length
    (with ``on_lane``'s VEHICLE_LENGTH beyond either end)."""
    coordinates = [lane.local_coordinates(p) for p in polygon]
    s = [c[0] for c in coordinates]
    r = [c[1] for c in coordinates]
    half_width = 0.5 * lane.width_at(0.25 * sum(s))
    return (min(r) <= half_width and max(r) >= -half_width
            and max(s) >= -lane.VEHICLE_LENGTH and min(s) < lane.length + lane.VEHICLE_LENGTH)


def blocks(other, vehicle, lane) -> bool:
    """Whether ``other``, a vehicle postcrash holds or drives, is in ``vehicle``'s way on
    ``lane``: its body covers the lane, and it is a wreck or slower along the lane than
    ``vehicle`` drives."""
    if not getattr(other, "postcrash_held", False):
        s_other = lane.local_coordinates(other.position)[0]
        along = float(np.dot(other.velocity, _direction(lane, s_other)))
        if along >= vehicle.speed:
            return False
    return covers(lane, other.polygon()[:-1])


def _direction(lane, s: float) -> np.ndarray:
    heading = lane.heading_at(s)
    return np.array([np.cos(heading), np.sin(heading)])


def with_covering(lane, vehicle, found: tuple, covering: Sequence) -> tuple:
    """highway-env's (front, rear) of ``vehicle`` on ``lane`` (``found``), with the vehicles of
    ``covering`` that block it there (``blocks``) taken as on the lane: the nearest ahead and
    behind of all, as ``Road.neighbour_vehicles`` chooses them."""
    front, rear = found
    s = lane.local_coordinates(vehicle.position)[0]
    s_front = None if front is None else lane.local_coordinates(front.position)[0]
    s_rear = None if rear is None else lane.local_coordinates(rear.position)[0]
    for other in covering:
        if other is vehicle or other is front or other is rear or not blocks(other, vehicle,
                                                                               lane):
            continue
        s_other = lane.local_coordinates(other.position)[0]
        if s <= s_other and (s_front is None or s_other <= s_front):
            front, s_front = other, s_other
        if s_other < s and (s_rear is None or s_other > s_rear):
            rear, s_rear = other, s_other
    return front, rear
