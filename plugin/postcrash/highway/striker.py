"""A striker vehicle of highway-env's road (DESIGN §3.7, ``collision.striker.vehicle``): which
vehicle strikes the ego, and where it is placed, in contact, at the impact.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv

from postcrash import impact
from postcrash.errors import InputError
from postcrash.highway.frames import from_highway, to_highway
from postcrash.scenario import StrikerSection
from postcrash.takeover import EgoState

# collision.striker.vehicle: where the striker is at the impact, relative to the ego.
STRIKER_POSITIONS = ("left", "right", "behind")


def striker_vehicle(base: AbstractEnv, where: str, source: str, impact_time: float):
    """The nearest vehicle of the road on the ego's left or right (in the adjacent lane on
    that side) or behind it (in its lane); errors name ``source``."""
    ego, network = base.vehicle, base.road.network
    lane = network.get_lane(ego.lane_index)
    s_ego = lane.local_coordinates(ego.position)[0]
    if where == "behind":
        lanes = [tuple(ego.lane_index)]
    else:
        # highway-env's y axis points right: the side is told in the world frame.
        x, y, psi = from_highway(*ego.position, ego.heading)
        lanes = []
        for index in network.side_lanes(ego.lane_index):
            side = network.get_lane(index)
            cx, cy, _ = from_highway(*side.position(
                side.local_coordinates(ego.position)[0], 0.0), 0.0)
            left = -math.sin(psi) * (cx - x) + math.cos(psi) * (cy - y) > 0.0
            if left == (where == "left"):
                lanes.append(tuple(index))
    candidates = [v for v in base.road.vehicles if v is not ego
                  and tuple(v.lane_index) in lanes
                  and (where != "behind" or lane.local_coordinates(v.position)[0] < s_ego)]
    if not candidates:
        side = "behind the ego" if where == "behind" else f"on the ego's {where}"
        raise InputError(f"{source}: collision.striker.vehicle = {where!r}: no "
                         f"vehicle {side} at {impact_time:g} s")
    return min(candidates, key=lambda v: float(np.linalg.norm(v.position - ego.position)))


def place_striker(ego, vehicle, section: StrikerSection,
                  struck: impact.Impact) -> tuple[EgoState, float, tuple]:
    """Place the striker ``vehicle`` in contact with ``ego`` (its CG where the impact has it in
    the ego's frame, heading ψ + h): its state after the impact, in its own body frame, its
    speed before it and its lane."""
    x, y, psi = from_highway(*ego.position, ego.heading)
    start = EgoState(*struck.striker_in_world(x, y, psi, section.heading))
    bx, by, bpsi = start.x, start.y, start.psi
    lane = vehicle.lane_index
    speed_before = section.speed if section.speed is not None else float(vehicle.speed)
    hx, hy, heading = to_highway(bx, by, bpsi)
    vehicle.position = np.array([hx, hy])
    vehicle.heading = heading
    vehicle.speed = speed_before
    vehicle.on_state_update()
    return start, speed_before, lane
