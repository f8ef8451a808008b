"""The road's vehicles postcrash drives in highway-env: a ``RoadVehicle`` (a ``DrivenVehicle``
with its highway-env vehicle), a frame of one written back to highway-env, and the classes a
vehicle and the road are given at reset so that postcrash drives what it has taken over and
sees every frame (their own ``act``/``step`` otherwise: nothing changes before the impact).
"""

from __future__ import annotations

import numpy as np
from highway_env.road.road import Road

from postcrash.contacts import CONTACT_MERGE_S, ContactLog
from postcrash.driven import DrivenVehicle
from postcrash.geometry import corners, overlap
from postcrash.highway.frames import from_highway, to_highway
from postcrash.highway.lanes import with_covering
from postcrash.highway.road import FastRoad
from postcrash.takeover import Takeover

TAKEOVER_COLOR = (230, 120, 0)  # a vehicle while postcrash drives it


class RoadVehicle(DrivenVehicle):
    """A vehicle of the road postcrash drives (a striker, or one struck), by its own takeover
    from its impact on."""

    def __init__(self, *, vehicle, takeover: Takeover, where: str, vehicle_id: str,
                 lane_at_impact: tuple, speed_before_mps: float) -> None:
        super().__init__(vehicle_id, takeover, vehicle.LENGTH, vehicle.WIDTH)
        self.vehicle = vehicle
        self.where = where
        self.vehicle_id = vehicle_id
        self.lane_at_impact = lane_at_impact
        self.speed_before_mps = speed_before_mps
        self.contacts = ContactLog()
        self.impact_time_s: float | None = None  # when the scene took it over
        self.earlier: list[dict[str, object]] = []  # its metrics before it was struck again
        self._impact_contact = True
        self._last_touch_s = 0.0

    def hand_back(self) -> None:
        """highway-env drives it again: its own behaviour."""
        super().hand_back()
        v = self.vehicle
        v.postcrash_takeover = None
        if hasattr(v, "target_lane_index"):  # a ControlledVehicle steers to this lane
            v.target_lane_index = v.lane_index

    def hold(self) -> None:
        """A static obstacle where it came to rest, the road's traffic queueing behind it and
        changing lanes round it (DESIGN §3.9)."""
        super().hold()
        self.vehicle.postcrash_held = True
        self.vehicle.speed = 0.0

    def in_impact_contact(self, t: float, ego_pose: tuple) -> bool:
        """Whether the impact's own contact with the ego lasts at t: until the two have not
        overlapped for CONTACT_MERGE_S (ContactLog's one collision); a contact after it is a
        secondary collision."""
        if self._impact_contact:
            if overlap(corners(*ego_pose), corners(*pose(self.vehicle))):
                self._last_touch_s = t
            elif t - self._last_touch_s > CONTACT_MERGE_S:
                self._impact_contact = False
        return self._impact_contact

    def metrics(self) -> dict[str, object]:
        record = self.takeover.metrics()
        if self.status is not None:
            record["status"] = self.status
        v = self.vehicle
        record.update({
            "vehicle": self.where, "vehicle_id": self.vehicle_id,
            "mass_kg": self.takeover.vehicle.m, "iz_kgm2": self.takeover.vehicle.iz,
            "length_m": v.LENGTH, "width_m": v.WIDTH,
            "speed_before_impact_mps": self.speed_before_mps,
            "lane_at_impact": list(self.lane_at_impact), "lane_at_end": list(v.lane_index),
            "outcome": self.final_outcome(),
            **self.contacts.record(),
        })
        if self.earlier:
            record["earlier"] = self.earlier
        return record

    def vehicle_record(self) -> dict[str, object]:
        return {**self.metrics(), "impact_time_s": self.impact_time_s}


def pose(vehicle) -> tuple[float, float, float, float, float]:
    """(x, y, ψ, length, width) of a vehicle in the world frame, as ContactLog takes it."""
    return (*from_highway(*vehicle.position, vehicle.heading), vehicle.LENGTH, vehicle.WIDTH)


def drive(vehicle, takeover: Takeover, dt: float) -> None:
    """One frame of a vehicle postcrash drives, written back to highway-env (the scene has
    advanced it already where contacts are resolved)."""
    if getattr(vehicle, "postcrash_advanced", False):
        vehicle.postcrash_advanced = False
        st = takeover.state
    else:
        st = takeover.advance(dt)
    x, y, heading = to_highway(st.x, st.y, st.psi)
    vehicle.position = np.array([x, y])
    vehicle.heading = heading
    vehicle.speed = st.vx  # along the heading: what followers' IDM sees
    if hasattr(vehicle, "lateral_speed"):  # BicycleVehicle's state
        vehicle.lateral_speed, vehicle.yaw_rate = -st.vy, -st.wz
    vehicle.impact = None
    vehicle.crashed = False
    vehicle.on_state_update()


_VEHICLE_CLASSES: dict[type, type] = {}
_ROAD_CLASSES: dict[type, type] = {}


def recovering_vehicle(cls: type) -> type:
    """A vehicle's class with a takeover (the ego's, a striker's): its own ``act``/``step``
    until ``postcrash_takeover`` is set."""
    if getattr(cls, "_postcrash_driven", False):
        return cls
    if cls not in _VEHICLE_CLASSES:
        def act(self, action=None):
            if self.postcrash_takeover is None:
                super(recovering, self).act(action)

        def step(self, dt):
            if self.postcrash_held:  # a wreck: a static obstacle where it came to rest
                self.speed, self.impact, self.crashed = 0.0, None, False
            elif self.postcrash_takeover is None:
                super(recovering, self).step(dt)
            else:
                drive(self, self.postcrash_takeover, dt)

        recovering = type(f"Recovering{cls.__name__}", (cls,),
                          {"act": act, "step": step, "postcrash_takeover": None,
                           "postcrash_held": False, "_postcrash_driven": True,
                           "__module__": __name__})
        _VEHICLE_CLASSES[cls] = recovering
    return _VEHICLE_CLASSES[cls]


def recovering_road(cls: type) -> type:
    """The road's class with the impact before a frame and the watch after it, and the
    vehicles postcrash holds or drives (``postcrash_covering``, the host's) seen in every lane
    their bodies cover (lanes.py); a plain Road gets the vectorized neighbour search too
    (FastRoad: the same answers, faster)."""
    if getattr(cls, "_postcrash_road", False):
        return cls
    if cls not in _ROAD_CLASSES:
        bases = (FastRoad,) if cls is Road else (cls,)

        def act(self):
            self.postcrash.before_frame(self.postcrash.base)
            super(recovering, self).act()

        def step(self, dt):
            self.postcrash.scene_frame(self.postcrash.base, dt)
            super(recovering, self).step(dt)
            self.postcrash.after_frame(self.postcrash.base)

        def neighbour_vehicles(self, vehicle, lane_index=None):
            found = super(recovering, self).neighbour_vehicles(vehicle, lane_index)
            lane_index = lane_index or vehicle.lane_index
            if not self.postcrash_covering or not lane_index:
                return found
            return with_covering(self.network.get_lane(lane_index), vehicle, found,
                                 self.postcrash_covering)

        recovering = type(f"Recovering{cls.__name__}", bases,
                          {"act": act, "step": step, "neighbour_vehicles": neighbour_vehicles,
                           "postcrash_covering": (), "_postcrash_road": True,
                           "__module__": __name__})
        _ROAD_CLASSES[cls] = recovering
    return _ROAD_CLASSES[cls]
