"""highway-env's road with a vectorized neighbour search.

IDM and MOBIL ask ``Road.neighbour_vehicles`` several times per vehicle and frame, and
highway-env answers with a Python loop over every vehicle: three quarters of an episode's time.
On straight lanes the same answer comes from a few numpy operations. The semantics are
highway-env's own (on-lane margin, ties), checked against it in the tests; anything else falls
back to highway-env's search.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road
from highway_env.vehicle.objects import Landmark

_ON_LANE_MARGIN = 1.0  # m, as highway-env's neighbour search uses


class FastRoad(Road):
    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self.neighbour_vehicles_connected_lanes or not isinstance(lane, StraightLane):
            return super().neighbour_vehicles(vehicle, lane_index)
        candidates = [v for v in self.vehicles + self.objects
                      if v is not vehicle and not isinstance(v, Landmark)]
        if not candidates:
            return None, None
        delta = np.array([v.position for v in candidates]) - lane.start
        s_v = delta @ lane.direction
        lat_v = delta @ lane.direction_lateral
        on = ((np.abs(lat_v) <= lane.width / 2 + _ON_LANE_MARGIN)
              & (s_v >= -lane.VEHICLE_LENGTH) & (s_v < lane.length + lane.VEHICLE_LENGTH))
        s = float((vehicle.position - lane.start) @ lane.direction)
        front = np.flatnonzero(on & (s_v >= s))
        rear = np.flatnonzero(on & (s_v < s))
        v_front = v_rear = None
        if front.size:
            # highway-env keeps the last of equally near vehicles ahead, the first behind.
            best = s_v[front].min()
            v_front = candidates[front[s_v[front] == best][-1]]
        if rear.size:
            best = s_v[rear].max()
            v_rear = candidates[rear[s_v[rear] == best][0]]
        return v_front, v_rear
