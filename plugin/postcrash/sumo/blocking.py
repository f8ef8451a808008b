"""A vehicle postcrash holds as a wreck, or drives slower than the traffic, seen in every lane
its body covers (DESIGN §3.9, §6): SUMO puts a vehicle on one lane (and, with the sublane
model, on a second by its width, not by its rotated body), so the traffic of another lane the
body covers would drive into it.

On each such lane postcrash keeps a *blocker*: a SUMO vehicle of its own type, as long and as
wide as the part of the body in that lane, where that part is. A wreck's blockers have a SUMO
stop (the traffic changes lanes around a stop strategically); those of a car driven on move
with it at its speed along the lane. The traffic brakes or changes lanes for it as for a stopped
car in its own lane, with and without the sublane model. Blockers are no traffic: they carry
no FCD, tripinfo or SSM device, postcrash's contacts and records skip them (``is_blocker``),
and they go when the body leaves the lane, the wreck is struck again, or the car is handed
back. ``Sight`` says how long each vehicle has had a wreck ahead in a lane it covers.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from postcrash.geometry import Polygon

BLOCKER_PREFIX = "postcrash.blocker."
BLOCKER_TYPE = "postcrash.blocker"
# Less of a lane than this under a body does not block it (a corner over the line).
MIN_OVERLAP_M = 0.1
# A car driven on blocks the lanes it covers while its speed along them is below this share
# of the lane's traffic (SUMO's mean speed of the lane's last step, its limit when empty), and
# until it is above the second share again.
SLOW_SHARE = 0.8
FAST_AGAIN_SHARE = 0.9
# ... once it has been so for this long: a driver's seconds of sight, not SUMO's instant
# reaction to a car spun into its lane (a chain reaction's impacts happen in less).
REACTION_S = 2.0
_SHORTEST_M = 0.1  # m, a blocker's least length
_CLEAR_M = 0.05  # m between a wreck's SUMO body and the blocker behind it
_STOP_S = 1e6  # a wreck's blockers stay for the rest of the simulation
# SUMO's devices a blocker must not carry: it is no traffic.
_NO_DEVICES = ("fcd", "tripinfo", "ssm", "rerouting", "emissions", "battery")


def is_blocker(vid: str) -> bool:
    """Whether a SUMO vehicle is one of postcrash's blockers (no traffic, no body)."""
    return vid.startswith(BLOCKER_PREFIX)


@dataclass(frozen=True)
class Lane:
    """A lane's geometry: its shape's segments, width, length and edge."""

    id: str
    edge: str
    index: int
    shape: tuple[tuple[float, float], ...]
    width: float
    length: float
    speed_limit: float
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 of the shape, widened by half the lane

    @classmethod
    def read(cls, sim, lane: str) -> Lane:
        shape = tuple(tuple(p[:2]) for p in sim.lane.getShape(lane))
        width = sim.lane.getWidth(lane)
        xs, ys = [p[0] for p in shape], [p[1] for p in shape]
        h = 0.5 * width
        return cls(lane, sim.lane.getEdgeID(lane), int(lane.rsplit("_", 1)[1]), shape, width,
                   sim.lane.getLength(lane), sim.lane.getMaxSpeed(lane),
                   (min(xs) - h, min(ys) - h, max(xs) + h, max(ys) + h))

    def frame(self, x: float, y: float) -> tuple[float, float, int]:
        """(distance along the shape, offset from it, left positive; the nearest segment)."""
        best = (math.inf, 0.0, 0.0, 0)
        station = 0.0
        last = len(self.shape) - 2
        for i in range(last + 1):
            (x0, y0), (x1, y1) = self.shape[i], self.shape[i + 1]
            dx, dy = x1 - x0, y1 - y0
            n = math.hypot(dx, dy)
            if n == 0.0:
                continue
            ux, uy = dx / n, dy / n
            along = (x - x0) * ux + (y - y0) * uy
            side = ux * (y - y0) - uy * (x - x0)
            # The first and last segments extend beyond the shape's ends.
            lo, hi = (-math.inf if i == 0 else 0.0), (math.inf if i == last else n)
            clipped = min(max(along, lo), hi)
            d = math.hypot(side, along - clipped)
            if d < best[0]:
                best = (d, station + clipped, side, i)
            station += n
        return best[1], best[2], best[3]

    def point(self, station: float, offset: float) -> tuple[float, float, float]:
        """The world point ``offset`` left of the shape at ``station``, and SUMO's angle there."""
        walked = 0.0
        last = len(self.shape) - 2
        for i in range(last + 1):
            (x0, y0), (x1, y1) = self.shape[i], self.shape[i + 1]
            n = math.hypot(x1 - x0, y1 - y0)
            if n == 0.0 or (station > walked + n and i < last):
                walked += n
                continue
            ux, uy = (x1 - x0) / n, (y1 - y0) / n
            s = station - walked
            return (x0 + s * ux - offset * uy, y0 + s * uy + offset * ux,
                    (90.0 - math.degrees(math.atan2(uy, ux))) % 360.0)
        raise ValueError(f"lane {self.id!r} has no segment")

    def direction(self, segment: int) -> tuple[float, float]:
        (x0, y0), (x1, y1) = self.shape[segment], self.shape[segment + 1]
        n = math.hypot(x1 - x0, y1 - y0) or 1.0
        return (x1 - x0) / n, (y1 - y0) / n


@dataclass(frozen=True)
class Cover:
    """The part of a body in one lane: its front's lane position, length, lateral centre
    (from the lane's centre, left positive) and width, and the lane's direction there."""

    lane: Lane
    front_m: float
    length_m: float
    lateral_m: float
    width_m: float
    direction: tuple[float, float]


@dataclass(frozen=True)
class Own:
    """Where SUMO has a wreck itself: its lane, its front's lane position and lateral offset,
    its length and width (SUMO's body: behind its front along the lane, at its offset)."""

    lane: str
    front_m: float
    lateral_m: float
    length_m: float
    width_m: float

    def covers(self, cover: Cover) -> bool:
        """Whether SUMO's body is as wide as the part of the rotated body in the lane."""
        h = 0.5 * self.width_m + 0.05
        c = 0.5 * cover.width_m
        return (self.lateral_m - h <= cover.lateral_m - c
                and cover.lateral_m + c <= self.lateral_m + h)

    def behind(self, cover: Cover) -> Cover | None:
        """The part of the lane's width the body covers, just behind SUMO's body (clear of
        it: SUMO would report a collision), back to the body's rear; None at the lane's start."""
        front = self.front_m - self.length_m - _CLEAR_M
        if front < _SHORTEST_M:
            return None
        rear = cover.front_m - cover.length_m
        return Cover(cover.lane, front, max(_SHORTEST_M, front - rear), cover.lateral_m,
                     cover.width_m, cover.direction)


def covers(lanes: list[Lane], body: Polygon) -> list[Cover]:
    """The lanes a body (a convex polygon, world frame) covers, and how."""
    cx = sum(p[0] for p in body) / len(body)
    cy = sum(p[1] for p in body) / len(body)
    reach = max(math.hypot(p[0] - cx, p[1] - cy) for p in body)
    found = []
    for lane in lanes:
        x0, y0, x1, y1 = lane.box
        if cx < x0 - reach or cx > x1 + reach or cy < y0 - reach or cy > y1 + reach:
            continue
        framed = [lane.frame(x, y) for x, y in body]
        h = 0.5 * lane.width
        # The body in the lane's frame, cut to the lane's strip (Sutherland–Hodgman).
        part = _clip(_clip([(s, d) for s, d, _ in framed], h, 1.0), h, -1.0)
        if not part:
            continue
        s0 = max(0.0, min(s for s, _ in part))
        s1 = min(lane.length, max(s for s, _ in part))
        d0, d1 = min(d for _, d in part), max(d for _, d in part)
        if s1 <= s0 or d1 - d0 < MIN_OVERLAP_M:
            continue
        segment = min(framed, key=lambda f: abs(f[1]))[2]
        found.append(Cover(lane, s1, max(_SHORTEST_M, s1 - s0), 0.5 * (d0 + d1), d1 - d0,
                           lane.direction(segment)))
    return found


def _clip(poly: list[tuple[float, float]], h: float, sign: float) -> list[tuple[float, float]]:
    """The part of a polygon (s, d) with sign·d ≤ h."""
    out = []
    for i, (s, d) in enumerate(poly):
        ps, pd = poly[i - 1]
        inside, was = sign * d <= h, sign * pd <= h
        if inside != was:
            f = (sign * h - pd) / (d - pd)
            out.append((ps + f * (s - ps), sign * h))
        if inside:
            out.append((s, d))
    return out


class Blockers:
    """The blockers of one vehicle postcrash holds or drives: one on each lane its body covers
    but the lane SUMO has the vehicle on itself."""

    def __init__(self, sim, vid: str, lanes: list[Lane], error: type[Exception]) -> None:
        self.sim, self.vid, self.lanes, self._error = sim, vid, lanes, error
        self.placed: dict[str, str] = {}  # lane id: blocker id
        self.stopped = False
        self._slow_since: dict[str, float] = {}  # lane id: since when it is slow there (s)
        # Blocker ids are never reused (``_place``), and depend on this run alone, not on the
        # runs a process made before it: numbered from the step these blockers began.
        self._serial = itertools.count()
        self._since_ms = round(sim.simulation.getTime() * 1000.0)

    @property
    def ids(self) -> set[str]:
        return set(self.placed.values())

    def stop(self, body: Polygon, own: Own | None) -> None:
        """A wreck: a stopped blocker on each lane its body covers. On ``own``, the lane SUMO
        has it stopped on, SUMO's traffic sees its SUMO body; with the sublane model that is
        as wide as the car, not as its rotated body: the rest of the lane's width is blocked
        just behind it."""
        self.clear()
        self.stopped = True
        for cover in covers(self.lanes, body):
            if own is not None and cover.lane.id == own.lane:
                if not self._sublane() or own.covers(cover):
                    continue
                cover = own.behind(cover)
                if cover is None:
                    continue
            self._place(cover, None)

    def _sublane(self) -> bool:
        """Whether SUMO runs the sublane model (its traffic sees a body by its width)."""
        if not hasattr(self, "_lateral_resolution"):
            get = getattr(self.sim.simulation, "getOption", None)
            value = get("lateral-resolution") if get is not None else ""
            self._lateral_resolution = float(value) if value else 0.0
        return self._lateral_resolution > 0.0

    def follow(self, t: float, body: Polygon, velocity: tuple[float, float],
               own_lane: str) -> None:
        """A car driven on at ``velocity`` (world frame) at time t: a blocker moving with it on
        each lane it covers but ``own_lane``, once it has been slower there than the lane's
        traffic for ``REACTION_S``, while it stays so."""
        if self.stopped:
            self.clear()
        slow = set()
        for cover in covers(self.lanes, body):
            lane = cover.lane
            if lane.id == own_lane:
                continue
            speed = velocity[0] * cover.direction[0] + velocity[1] * cover.direction[1]
            traffic = self.sim.lane.getLastStepMeanSpeed(lane.id) or lane.speed_limit
            share = FAST_AGAIN_SHARE if lane.id in self.placed else SLOW_SHARE
            if speed >= share * traffic:
                continue
            slow.add(lane.id)
            since = self._slow_since.setdefault(lane.id, t)
            if lane.id in self.placed or t - since >= REACTION_S - 1e-9:
                self._place(cover, max(0.0, speed))
        self._slow_since = {k: v for k, v in self._slow_since.items() if k in slow}
        for lane in set(self.placed) - slow:
            self._remove(lane)

    def clear(self) -> None:
        """Every blocker out of the simulation."""
        for lane in list(self.placed):
            self._remove(lane)
        self.stopped = False
        self._slow_since = {}

    def _place(self, cover: Cover, speed: float | None) -> None:
        """A blocker where ``cover`` is: stopped (``speed`` None) or moving at ``speed``."""
        v, lane = self.sim.vehicle, cover.lane
        bid = self.placed.get(lane.id)
        if bid is None:
            # A new id each time: SUMO removes a vehicle at its next step, and one added under
            # the id of a vehicle it is removing crashes it (libsumo 1.28).
            bid = f"{BLOCKER_PREFIX}{self.vid}.{lane.id}.{self._since_ms}.{next(self._serial)}"
            route = f"{BLOCKER_PREFIX}{lane.edge}"
            _ensure_type(self.sim)
            if route not in self.sim.route.getIDList():
                self.sim.route.add(route, [lane.edge])
            try:
                v.add(bid, route, typeID=BLOCKER_TYPE, departLane=str(lane.index),
                      departPos=repr(cover.front_m), departSpeed="0")
            except self._error:
                return  # this lane is not to be had (SUMO says why in its log)
            v.setSpeedMode(bid, 0)
            v.setLaneChangeMode(bid, 0)
            self.placed[lane.id] = bid
        v.setLength(bid, cover.length_m)
        v.setWidth(bid, cover.width_m)
        x, y, angle = lane.point(cover.front_m, cover.lateral_m)
        try:
            # keepRoute=1: on its one edge, where the part of the body is (the lateral offset
            # counts with the sublane model only).
            v.moveToXY(bid, lane.edge, lane.index, x, y, angle, keepRoute=1)
            if speed is None:
                v.setStop(bid, lane.edge, pos=cover.front_m, laneIndex=lane.index,
                          duration=_STOP_S, startPos=max(0.0, cover.front_m - cover.length_m))
            else:
                v.setSpeed(bid, speed)
                v.setPreviousSpeed(bid, speed)
        except self._error:
            self._remove(lane.id)

    def _remove(self, lane: str) -> None:
        bid = self.placed.pop(lane)
        try:
            self.sim.vehicle.remove(bid)
        except self._error:
            pass  # SUMO took it out already (its edge ended)


def _ensure_type(sim) -> None:
    """postcrash's blocker type, once a simulation: no traffic, of no vehicle class."""
    t = sim.vehicletype
    if BLOCKER_TYPE in t.getIDList():
        return
    t.copy("DEFAULT_VEHTYPE", BLOCKER_TYPE)
    t.setVehicleClass(BLOCKER_TYPE, "ignoring")
    t.setMinGap(BLOCKER_TYPE, 0.0)
    # Nothing drawn from SUMO's random numbers when one is added: the traffic's draws stay.
    t.setSpeedFactor(BLOCKER_TYPE, 1.0)
    t.setSpeedDeviation(BLOCKER_TYPE, 0.0)
    t.setImperfection(BLOCKER_TYPE, 0.0)
    t.setColor(BLOCKER_TYPE, (128, 128, 128, 96))
    for device in _NO_DEVICES:
        t.setParameter(BLOCKER_TYPE, f"has.{device}.device", "false")


class Sight:
    """Since when each vehicle has had a wreck ahead in a lane the wreck covers: the wreck or
    one of its blockers is its leader (SUMO's, within the radius), and its driver drives it (a
    car postcrash drives is in no driver's hands: its clock starts when it is handed back)."""

    def __init__(self, radius_m: float) -> None:
        self.radius_m = radius_m
        self.since: dict[str, float] = {}

    def observe(self, sim, label: float, around: list[str], wreck: set[str],
                driven: set[str]) -> None:
        for vid in around:
            if is_blocker(vid) or vid in wreck:
                continue
            if vid in driven:
                self.since.pop(vid, None)
                continue
            leader = sim.vehicle.getLeader(vid, self.radius_m)
            if leader and leader[0] in wreck:
                self.since.setdefault(vid, label)
            else:
                self.since.pop(vid, None)

    def seconds(self, vid: str, t: float) -> float:
        """How long ``vid`` had the wreck ahead before time t (0 if it had not)."""
        since = self.since.get(vid)
        return 0.0 if since is None else round(max(0.0, t - since), 9)
