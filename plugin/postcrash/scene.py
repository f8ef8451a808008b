# Over 500 lines: the contact search, its impulses and their records share one scene.
"""Every contact is an impact (DESIGN §3.9): the vehicles postcrash drives, and the host's
around them, found in contact when it happens and resolved by impulse and momentum.

A ``Scene`` advances every vehicle postcrash drives through one host step together, in the
compiled kernel. Where two vehicles could touch within the step (their rectangles' gap less
than they can close in it), it goes in checks of ``check_steps`` sub-steps; at the first check
that finds a pair overlapping and approaching at their contact point it goes back to the
check before and advances one sub-step at a time, so the contact is found within one sub-step
of its moment. There the impulse of §3.7 (``impact.solve``) acts on both; a host's vehicle
struck is taken over from that moment (``take_over``). The host's vehicles move on at their
step's velocity between host steps (``HostBody.pose``).

Host-agnostic: SUMO and highway-env give it their vehicles as ``HostBody`` and place what it
drives after each step; what becomes of the vehicles it drives is ``driven.py``'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from postcrash import costs, impact
from postcrash.geometry import Polygon, corners, gap, penetration
from postcrash.injury import mais3_risk
from postcrash.takeover import EgoState, Takeover

CHECK_S = 0.01  # s between contact checks where a contact is possible: the search's bracket
_MAX_ACCEL = 15.0  # m/s², more than tyres give: how far a vehicle's speed may change in a step
_MARGIN_M = 0.05  # m added to what two vehicles can close in a step
_MAX_ROUNDS = 8  # impulses at one instant until no pair in contact approaches
_APPROACH_MPS = 1e-6  # slower than this along the normal is resting, not approaching
# Impulses on a pair this close after its last are one impact: bodies in contact touch again
# at every sub-step while they slide on each other or swing round.
MERGE_S = 0.5
# An impact's crash pulse: its delta-V and injury risk are those of the impulses this soon
# after its first (a car pushed on in a sustained contact is not in a crash pulse any more).
PULSE_S = 0.2
STANDARD_G = 9.80665  # m/s², for an acceleration in g


@dataclass
class HostBody:
    """A vehicle the host drives, at the start of a host step: its CG, heading, world-frame
    velocity and yaw rate, size and inertia. It moves on at this velocity in the step."""

    vid: str
    x: float
    y: float
    psi: float
    vx: float  # m/s, world frame
    vy: float
    wz: float  # rad/s
    length: float
    width: float
    mass: float
    iz: float

    def pose(self, s: float) -> tuple[float, float, float]:
        return self.x + self.vx * s, self.y + self.vy * s, self.psi + self.wz * s

    def motion(self, s: float) -> tuple[float, float, float]:
        return self.vx, self.vy, self.wz


@dataclass
class Driven:
    """A vehicle postcrash drives: its takeover and its body."""

    vid: str
    takeover: Takeover
    length: float
    width: float

    @property
    def mass(self) -> float:
        return self.takeover.vehicle.m

    @property
    def iz(self) -> float:
        return self.takeover.vehicle.iz

    def pose(self, s: float = 0.0) -> tuple[float, float, float]:
        st = self.takeover.state
        return st.x, st.y, st.psi

    def motion(self, s: float = 0.0) -> tuple[float, float, float]:
        """World-frame velocity of the CG and yaw rate."""
        st = self.takeover.state
        c, sn = math.cos(st.psi), math.sin(st.psi)
        return st.vx * c - st.vy * sn, st.vx * sn + st.vy * c, st.wz

    def set_motion(self, vx: float, vy: float, wz: float) -> None:
        psi = self.takeover.state.psi
        c, s = math.cos(psi), math.sin(psi)
        self.takeover.kick(vx * c + vy * s, -vx * s + vy * c, wz)


Body = HostBody | Driven


def _radius(b: Body) -> float:
    return 0.5 * math.hypot(b.length, b.width)


def _box(b: Body, s: float) -> Polygon:
    x, y, psi = b.pose(s)
    return corners(x, y, psi, b.length, b.width)


def _speed_bound(b: Body, s: float) -> float:
    """How fast any point of the body moves, at most."""
    vx, vy, wz = b.motion(s)
    return math.hypot(vx, vy) + abs(wz) * _radius(b)


def _point_velocity(b: Body, s: float, px: float, py: float) -> tuple[float, float]:
    x, y, _ = b.pose(s)
    vx, vy, wz = b.motion(s)
    return vx - wz * (py - y), vy + wz * (px - x)


@dataclass(frozen=True)
class Touch:
    """Two bodies in contact: the depth, the contact point and the normal on ``a``."""

    a: str
    b: str
    depth: float
    point: tuple[float, float]
    normal: tuple[float, float]
    approach: float  # m/s, the closing speed along the normal (> 0: approaching)


def touch(a: Body, b: Body, s: float) -> Touch | None:
    """How a and b touch at s into the step, or None if they do not."""
    found = penetration(_box(a, s), _box(b, s))
    if found is None:
        return None
    depth, point, normal = found
    ua, ub = _point_velocity(a, s, *point), _point_velocity(b, s, *point)
    un = (ua[0] - ub[0]) * normal[0] + (ua[1] - ub[1]) * normal[1]
    return Touch(a.vid, b.vid, depth, point, normal, -un)


def _in_frame(b: Body, s: float, x0: float, y0: float, c: float, sn: float) -> impact.Body:
    """The body as ``impact.solve`` takes it, in the frame at (x0, y0) rotated by (c, sn)."""
    x, y, _ = b.pose(s)
    vx, vy, wz = b.motion(s)
    dx, dy = x - x0, y - y0
    return impact.Body(b.mass, b.iz, c * dx + sn * dy, -sn * dx + c * dy, c * vx + sn * vy,
                       -sn * vx + c * vy, wz)


def _pdof(jx: float, jy: float, psi: float) -> float:
    """SAE J224's PDOF of an impulse (jx, jy) in the world on a vehicle heading psi."""
    c, s = math.cos(psi), math.sin(psi)
    bx, by = c * jx + s * jy, -s * jx + c * jy
    return (-math.degrees(math.atan2(-by, -bx))) % 360.0


def resolve(a: Body, b: Body, s: float, where: Touch, restitution: float,
            friction: float) -> tuple[impact.Impact, dict[str, object]]:
    """§3.7's impulse between a and b at the contact ``where``, in a's body frame: the impact,
    and its record with both bodies before and after in the world frame."""
    ax, ay, apsi = a.pose(s)
    c, sn = math.cos(apsi), math.sin(apsi)
    px, py = where.point[0] - ax, where.point[1] - ay
    nx, ny = where.normal
    contact = impact.Contact(point=np.array([c * px + sn * py, -sn * px + c * py]),
                             normal=np.array([c * nx + sn * ny, -sn * nx + c * ny]))
    body_a, body_b = _in_frame(a, s, ax, ay, c, sn), _in_frame(b, s, ax, ay, c, sn)
    imp = impact.solve(body_a, body_b, contact, restitution, friction)
    jx, jy = c * imp.impulse[0] - sn * imp.impulse[1], sn * imp.impulse[0] + c * imp.impulse[1]
    record: dict[str, object] = {
        "vehicle_a": a.vid, "vehicle_b": b.vid,
        "contact_x": where.point[0], "contact_y": where.point[1],
        "normal_x": nx, "normal_y": ny, "depth_m": where.depth,
        "closing_speed_mps": imp.approach_mps, "contact": imp.contact_kind,
        "restitution": restitution, "contact_friction": friction,
        "impulse_x": jx, "impulse_y": jy, "energy_loss_j": imp.energy_loss_j,
    }
    for name, body, after, sign in (("a", a, imp.ego, 1.0), ("b", b, imp.striker, -1.0)):
        x, y, psi = body.pose(s)
        vx, vy, wz = body.motion(s)
        wvx, wvy = c * after.vx - sn * after.vy, sn * after.vx + c * after.vy
        delta_v = math.hypot(jx, jy) / body.mass
        pdof = _pdof(sign * jx, sign * jy, psi)
        record.update({
            f"{name}_mass_kg": body.mass, f"{name}_iz": body.iz,
            f"{name}_x": x, f"{name}_y": y, f"{name}_psi": psi,
            f"{name}_vx": vx, f"{name}_vy": vy, f"{name}_wz": wz,
            f"{name}_vx_after": wvx, f"{name}_vy_after": wvy, f"{name}_wz_after": after.wz,
            f"{name}_delta_v_mps": delta_v, f"{name}_pdof_deg": pdof,
            f"{name}_mais3_risk": mais3_risk(delta_v, pdof),
        })
    return imp, record


@dataclass
class Scene:
    """The vehicles postcrash drives in one host, and every impact between them and the host's
    vehicles (``records``, in the order they happened)."""

    restitution: float = 0.1
    friction: float = 0.5
    check_steps: int = 10
    substep: float = 1e-3  # s, the sub-step of every vehicle postcrash drives
    driven: dict[str, Driven] = field(default_factory=dict)
    records: list[dict[str, object]] = field(default_factory=list)
    impulses: int = 0
    _open: dict[frozenset, dict[str, object]] = field(default_factory=dict)
    _watched: set[str] = field(default_factory=set)
    max_depth_m: list[float] = field(default_factory=list)  # each host step's deepest overlap

    def add(self, body: Driven) -> None:
        self.driven[body.vid] = body

    def remove(self, vid: str) -> None:
        self.driven.pop(vid, None)

    def step(self, now: float, n: int, hosts: Iterable[HostBody],
             take_over: Callable[[HostBody, float, EgoState], Driven],
             watched: Iterable[HostBody] = ()) -> None:
        """Advance every driven vehicle by n sub-steps from the host's time ``now``, resolving
        every contact on the way; ``take_over(host body, time, state after its impact)`` gives
        the driven vehicle a struck host's vehicle becomes. ``watched`` are host bodies
        checked against the host's others too (wrecks at rest: struck, they are taken over)."""
        clock = costs.active
        if clock is None:
            self._step(now, n, hosts, take_over, watched)
            return
        start, kernel = time.perf_counter(), clock.kernel_s
        self._step(now, n, hosts, take_over, watched)
        clock.contacts_s += time.perf_counter() - start - (clock.kernel_s - kernel)

    def _step(self, now: float, n: int, hosts: Iterable[HostBody],
              take_over: Callable[[HostBody, float, EgoState], Driven],
              watched: Iterable[HostBody]) -> None:
        h = self._substep()
        self._watched = {b.vid for b in watched}
        others = {b.vid: b for b in [*watched, *hosts] if b.vid not in self.driven}
        # The pairs that could touch before the step ends: what can touch later can touch
        # sooner too, so they hold until an impulse changes a vehicle's motion.
        pairs = self._candidates(others, 0.0, n * h)
        k = 0
        while k < n:
            if not pairs:
                self._advance(n - k)
                k = n
                break
            m = min(self.check_steps, n - k)
            saved = {vid: d.takeover.save() for vid, d in self.driven.items()}
            self._advance(m)
            if not self._touches(pairs, (k + m) * h):
                k += m
                continue
            for vid, d in self.driven.items():
                d.takeover.restore(saved[vid])
            for j in range(1, m + 1):
                self._advance(1)
                if touches := self._touches(pairs, (k + j) * h):
                    break
            k += j
            changed = self._impacts(touches, pairs, others, k * h, now, take_over)
            pairs = [(a, b) for a, b in pairs if a.vid not in changed and b.vid not in changed]
            pairs += self._candidates(others, k * h, (n - k) * h, changed)
        self.max_depth_m.append(self._deepest(pairs, n * h))

    def _substep(self) -> float:
        steps = {d.takeover.substep for d in self.driven.values()} - {self.substep}
        if steps:
            raise ValueError(f"a vehicle postcrash drives has a sub-step of {steps.pop()} s, "
                             f"not the scene's {self.substep} s")
        return self.substep

    def _advance(self, n: int) -> None:
        for d in self.driven.values():
            d.takeover.advance_steps(n)

    def _candidates(self, others: dict[str, HostBody], s: float, span: float,
                    only: set[str] | None = None) -> list[tuple[Body, Body]]:
        """The pairs (a driven vehicle, another) that could touch within ``span`` seconds
        (those with a vehicle in ``only``, if given)."""
        watched = self._watched
        driven = [self.driven[v] for v in sorted(self.driven)] + [
            others[v] for v in sorted(watched) if v in others]
        bodies = driven + [others[v] for v in sorted(others) if v not in watched]
        reach = {}
        for b in bodies:
            x, y, _ = b.pose(s)
            reach[b.vid] = (x, y, _radius(b), _speed_bound(b, s))
        pairs = []
        for i, a in enumerate(driven):
            ax, ay, ar, av = reach[a.vid]
            for b in bodies[i + 1:]:
                if only is not None and a.vid not in only and b.vid not in only:
                    continue
                bx, by, br, bv = reach[b.vid]
                close = (av + bv) * span + _MAX_ACCEL * span * span + _MARGIN_M
                if math.hypot(ax - bx, ay - by) - ar - br > close:
                    continue
                if gap(_box(a, s), _box(b, s)) > close:
                    continue
                pairs.append((a, b))
        return pairs

    def _touches(self, pairs: list[tuple[Body, Body]], s: float) -> list[Touch]:
        """The pairs overlapping and approaching at their contact point at s."""
        found = []
        for a, b in pairs:
            t = touch(a, b, s)
            if t is not None and t.approach > _APPROACH_MPS:
                found.append(t)
        return found

    def _impacts(self, touches: list[Touch], pairs: list[tuple[Body, Body]],
                 others: dict[str, HostBody], s: float, now: float,
                 take_over: Callable[[HostBody, float, EgoState], Driven]) -> set[str]:
        """An impulse for each pair in contact and approaching, again until none approaches
        (Gauss-Seidel over the pairs); a host's vehicle struck is taken over. Returns the
        vehicles whose motion changed."""
        changed: set[str] = set()
        for _ in range(_MAX_ROUNDS):
            if not touches:
                break
            for where in touches:
                a = self.driven.get(where.a) or others[where.a]
                b = self.driven.get(where.b) or others[where.b]
                current = touch(a, b, s)  # an impulse before this one may have changed it
                if current is None or current.approach <= _APPROACH_MPS:
                    continue
                try:
                    _, record = resolve(a, b, s, current, self.restitution, self.friction)
                except impact.NoApproach:
                    continue  # approaching in the world frame, not in a's: a rounding
                self.impact(record, now + s)
                for name, body in (("a", a), ("b", b)):
                    vx, vy = record[f"{name}_vx_after"], record[f"{name}_vy_after"]
                    wz = record[f"{name}_wz_after"]
                    changed.add(body.vid)
                    if isinstance(body, Driven):
                        body.set_motion(vx, vy, wz)
                    else:
                        x, y, psi = body.pose(s)
                        c, sn = math.cos(psi), math.sin(psi)
                        state = EgoState(c * vx + sn * vy, -sn * vx + c * vy, wz, x, y, psi)
                        self.add(take_over(body, now + s, state))
                        del others[body.vid]
            # Again for the pairs of the vehicles just struck: one impulse can drive a body
            # into another it touches.
            near = [(self.driven.get(a.vid) or others[a.vid], self.driven.get(b.vid) or
                     others[b.vid]) for a, b in pairs if a.vid in changed or b.vid in changed]
            touches = self._touches(near, s)
        return changed

    def _deepest(self, pairs: list[tuple[Body, Body]], s: float) -> float:
        """The deepest overlap between a driven vehicle and any other at s."""
        deepest = 0.0
        for a, b in pairs:
            found = penetration(_box(a, s), _box(b, s))
            if found is not None:
                deepest = max(deepest, found[0])
        return deepest

    def impact(self, record: dict[str, object], t: float, kind: str = "secondary") -> None:
        """An impulse at time t (its ``resolve`` record): a new impact, or part of the pair's
        last one if that was at most MERGE_S ago. An impact's record keeps its first impulse
        (the states at its contact, and the velocities just after: ``check`` recomputes it)
        and the totals of its impulses: each vehicle's delta-V and PDOF from the impulses of
        its crash pulse (PULSE_S from the first), the injury risk from those, the energy lost
        by all, and the impulse of the sustained contact after the pulse."""
        self.impulses += 1
        pair = frozenset((record["vehicle_a"], record["vehicle_b"]))
        last = self._open.get(pair)
        if last is not None and t - last["end_s"] <= MERGE_S + 1e-9:
            flip = 1.0 if last["vehicle_a"] == record["vehicle_a"] else -1.0
            last["total_energy_loss_j"] += record["energy_loss_j"]
            last["impulses"] += 1
            last["end_s"] = t
            if t - last["time_s"] <= PULSE_S + 1e-9:
                last["total_impulse_x"] += flip * record["impulse_x"]
                last["total_impulse_y"] += flip * record["impulse_y"]
                _totals(last)
            else:  # sustained contact after the pulse
                last["sustained_impulse_ns"] += math.hypot(record["impulse_x"],
                                                           record["impulse_y"])
            return
        record.update({"time_s": t, "end_s": t, "impact": kind, "impulses": 1,
                       "sustained_impulse_ns": 0.0,
                       "total_impulse_x": record["impulse_x"],
                       "total_impulse_y": record["impulse_y"],
                       "total_energy_loss_j": record["energy_loss_j"]})
        _totals(record)
        self.records.append(record)
        self._open[pair] = record


def _totals(record: dict[str, object]) -> None:
    """An impact's delta-V, PDOF and injury risk of each vehicle from its summed impulse."""
    jx, jy = record["total_impulse_x"], record["total_impulse_y"]
    for name, sign in (("a", 1.0), ("b", -1.0)):
        delta_v = math.hypot(jx, jy) / record[f"{name}_mass_kg"]
        pdof = _pdof(sign * jx, sign * jy, record[f"{name}_psi"])
        record[f"{name}_delta_v_mps"] = delta_v
        record[f"{name}_pdof_deg"] = pdof
        record[f"{name}_mais3_risk"] = mais3_risk(delta_v, pdof)


def momentum(record: dict[str, object], after: bool = False) -> tuple[float, float, float]:
    """The pair's linear momentum (x, y) and angular momentum about the world's origin, before
    a record's first impulse or just after it: an impulse conserves all three."""
    s = "_after" if after else ""
    px = py = lz = 0.0
    for n in ("a", "b"):
        m = record[f"{n}_mass_kg"]
        vx, vy = record[f"{n}_vx{s}"], record[f"{n}_vy{s}"]
        px += m * vx
        py += m * vy
        lz += record[f"{n}_iz"] * record[f"{n}_wz{s}"] + m * (
            record[f"{n}_x"] * vy - record[f"{n}_y"] * vx)
    return px, py, lz


def check(record: dict[str, object]) -> float:
    """How far a record is from ``impact.solve`` on the two states it gives (the largest
    difference of a velocity after the impact, m/s or rad/s): a property over a batch."""
    bodies = []
    for name in ("a", "b"):
        g = record.get
        bodies.append(HostBody(str(g(f"vehicle_{name}")), g(f"{name}_x"), g(f"{name}_y"),
                               g(f"{name}_psi"), g(f"{name}_vx"), g(f"{name}_vy"),
                               g(f"{name}_wz"), 1.0, 1.0, g(f"{name}_mass_kg"), g(f"{name}_iz")))
    where = Touch(bodies[0].vid, bodies[1].vid, record["depth_m"],
                  (record["contact_x"], record["contact_y"]),
                  (record["normal_x"], record["normal_y"]), record["closing_speed_mps"])
    _, again = resolve(bodies[0], bodies[1], 0.0, where, record["restitution"],
                       record["contact_friction"])
    keys = [f"{n}_{v}_after" for n in ("a", "b") for v in ("vx", "vy", "wz")]
    return max(abs(again[k] - record[k]) for k in keys)


def impacts_summary(scene: Scene, ego: str) -> dict[str, object]:
    """A run's impacts in brief (DESIGN §3.9): how many, the vehicles they involved, the
    largest delta-V, and the expected number of occupants with MAIS 3+ injuries (one occupant
    a vehicle, each at the risk of its largest-delta-V impact)."""
    risk: dict[str, tuple[float, float]] = {}  # vehicle: (its largest delta-V, its risk)
    for r in scene.records:
        for name in ("a", "b"):
            vid, dv = r[f"vehicle_{name}"], r[f"{name}_delta_v_mps"]
            if vid not in risk or dv > risk[vid][0]:
                risk[vid] = (dv, r[f"{name}_mais3_risk"])
    involved = set(risk) | {ego}
    # The impulses' own pulse, apart from the tyres' forces: the struck vehicle's largest
    # delta-V from a contact, as a mean acceleration over the crash pulse it is summed over.
    ego_dv = max((r[f"{n}_delta_v_mps"] for r in scene.records for n in ("a", "b")
                  if r[f"vehicle_{n}"] == ego), default=None)
    return {
        "impacts": len(scene.records),
        "secondary_impacts": sum(r["impact"] == "secondary" for r in scene.records),
        "impulses": scene.impulses,
        "vehicles_involved": len(involved),
        "max_delta_v_mps": max((dv for dv, _ in risk.values()), default=0.0),
        "secondary_max_delta_v_mps": max(
            (max(r["a_delta_v_mps"], r["b_delta_v_mps"]) for r in scene.records
             if r["impact"] == "secondary"), default=None),
        "expected_mais3_occupants": sum(p for _, p in risk.values()),
        "peak_impact_accel_g": None if ego_dv is None else ego_dv / (PULSE_S * STANDARD_G),
        "max_penetration_m": max(scene.max_depth_m, default=0.0),
        "collisions": [{k: r[k] for k in _BRIEF} for r in scene.records],
    }


_BRIEF = ("time_s", "impact", "vehicle_a", "vehicle_b", "closing_speed_mps", "contact",
          "a_delta_v_mps", "a_pdof_deg", "a_mais3_risk", "b_delta_v_mps", "b_pdof_deg",
          "b_mais3_risk", "total_energy_loss_j", "impulses")


def primary_record(imp: impact.Impact, spec, x: float, y: float, psi: float,
                   ego: impact.Body, ego_vid: str, striker_vid: str, length: float,
                   width: float) -> dict[str, object]:
    """The first impact, from a striker (DESIGN §3.7, ``spec`` its section), as every later one
    is recorded: the same impulse, in the world frame, the ego's CG at (x, y) heading ψ."""
    c, sn = math.cos(psi), math.sin(psi)

    def world(b: impact.Body, vid: str, heading: float) -> HostBody:
        return HostBody(vid, x + c * b.x - sn * b.y, y + sn * b.x + c * b.y, heading,
                        c * b.vx - sn * b.vy, sn * b.vx + c * b.vy, b.wz, 0.0, 0.0, b.mass,
                        b.iz)

    where = impact.contact(spec.face, spec.offset_m, length, width)
    (px, py), (nx, ny) = where.point, where.normal
    touching = Touch(ego_vid, striker_vid, 0.0, (x + c * px - sn * py, y + sn * px + c * py),
                     (c * nx - sn * ny, sn * nx + c * ny), imp.approach_mps)
    _, record = resolve(world(ego, ego_vid, psi), world(
        imp.striker_before, striker_vid, psi + math.radians(spec.heading)), 0.0, touching,
        spec.restitution, spec.contact_friction)
    return record

