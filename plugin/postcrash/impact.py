"""Impacts from a striking vehicle (DESIGN §3.7): planar rigid-body impact with restitution
and Coulomb friction at one contact point, as crash reconstruction uses (Brach;
Kudlich-Slibar).

Ego A, striker B; everything in A's body frame at the impact, origin at A's CG (x forward,
y left). The impulse J acts on A at the contact point P (and -J on B); ``solve`` returns both
vehicles' velocities and yaw rates after it, and the severity measures of the impact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FACES = ("left", "right", "front", "rear")


@dataclass(frozen=True)
class Body:
    """A vehicle at the impact, in A's body frame: CG position and velocity, yaw rate."""

    mass: float  # kg
    iz: float  # kg·m²
    x: float  # m
    y: float
    vx: float  # m/s
    vy: float
    wz: float  # rad/s

    @property
    def velocity(self) -> np.ndarray:
        return np.array([self.vx, self.vy])

    def energy(self) -> float:
        return 0.5 * self.mass * (self.vx**2 + self.vy**2) + 0.5 * self.iz * self.wz**2


@dataclass(frozen=True)
class Contact:
    """Where B's front-bumper centre meets A's face, and the direction of the impulse on A."""

    point: np.ndarray  # P, m, A's body frame
    normal: np.ndarray  # n: into A's face


def contact(face: str, offset_m: float, length: float, width: float) -> Contact:
    """A's face hit and the contact point's offset along it from its centre (+ forward on a
    side, + left on the front or rear)."""
    if face == "left":
        return Contact(np.array([offset_m, 0.5 * width]), np.array([0.0, -1.0]))
    if face == "right":
        return Contact(np.array([offset_m, -0.5 * width]), np.array([0.0, 1.0]))
    if face == "front":
        return Contact(np.array([0.5 * length, offset_m]), np.array([-1.0, 0.0]))
    if face == "rear":
        return Contact(np.array([-0.5 * length, offset_m]), np.array([1.0, 0.0]))
    raise ValueError(f"face {face!r}: expected one of {', '.join(FACES)}")


def leading_offset(where: Contact, width: float, heading_deg: float) -> float:
    """Where along its front bumper the striker touches first (+ left of its centre): at an
    oblique impact the corner nearest A's face, head-on to it the bumper's centre. (The
    bumper's centre at P would put an oblique striker's corner inside A: at 20° to A's side,
    0.85 m of a 1.8 m wide car.)"""
    h = math.radians(heading_deg)
    towards = -math.sin(h) * where.normal[0] + math.cos(h) * where.normal[1]
    return 0.0 if abs(towards) < 1e-9 else math.copysign(0.5 * width, towards)


def striker_body(where: Contact, mass: float, iz: float, length: float, speed: float,
                 heading_deg: float, wz: float, width: float = 0.0) -> Body:
    """The striker touching A at P with the point of its front bumper that reaches A first
    (``leading_offset``; with no width, the bumper's centre), moving at ``speed`` in the
    direction ``heading_deg`` (CCW from A's forward axis)."""
    h = math.radians(heading_deg)
    direction = np.array([math.cos(h), math.sin(h)])
    side = np.array([-direction[1], direction[0]])
    cg = (where.point - 0.5 * length * direction
          - leading_offset(where, width, heading_deg) * side)
    return Body(mass, iz, float(cg[0]), float(cg[1]), speed * direction[0],
                speed * direction[1], wz)


@dataclass(frozen=True)
class Impact:
    """Both vehicles after the impact (A's body frame at the impact), and its measures."""

    ego: Body  # after
    striker: Body  # after
    striker_before: Body
    impulse: np.ndarray  # J on A, N·s
    sliding: bool  # the bodies slid on each other (|J·t| = μc·|J·n|)
    # Newton's restitution with friction would have made energy (an eccentric impact: Kane's
    # paradox): the tangential impulse is cut to the most that makes none (Brach's bound).
    energy_bounded: bool
    approach_mps: float  # -(u·n) before: the closing speed along the normal
    delta_v_mps: float  # |vA' - vA|
    pdof_deg: float  # SAE J224: where the force on A comes from, clockwise from its forward axis
    energy_loss_j: float  # kinetic energy before - after, both bodies

    @property
    def impulse_ns(self) -> float:
        return float(np.hypot(*self.impulse))

    @property
    def contact_kind(self) -> str:
        return "sliding" if self.sliding else "energy_bounded" if self.energy_bounded \
            else "sticking"

    def striker_in_world(self, x: float, y: float, psi: float,
                         heading_deg: float) -> tuple[float, float, float, float, float, float]:
        """The striker after the impact as a host places it, the ego's CG at (x, y) heading ψ
        in the world: (vx, vy, wz) in its own body frame (it heads ψ + heading_deg) and the
        (x, y, ψ) of its CG, in contact with the ego."""
        b = self.striker
        c, s = math.cos(psi), math.sin(psi)
        h = math.radians(heading_deg)
        ch, sh = math.cos(h), math.sin(h)
        return (ch * b.vx + sh * b.vy, -sh * b.vx + ch * b.vy, b.wz,
                x + c * b.x - s * b.y, y + s * b.x + c * b.y, psi + h)

    def record(self) -> dict[str, float | str]:
        """The impact as ``metrics.json`` has it: the ego's state after it (the recovery's
        start), the measures, and the striker after it, in the ego's body frame at the
        impact."""
        return {
            "vx0": self.ego.vx, "vy0": self.ego.vy, "wz0": self.ego.wz,
            "delta_v_mps": self.delta_v_mps, "pdof_deg": self.pdof_deg,
            "impulse_ns": self.impulse_ns, "energy_loss_j": self.energy_loss_j,
            "approach_mps": self.approach_mps, "contact": self.contact_kind,
            "striker_vx_mps": self.striker.vx, "striker_vy_mps": self.striker.vy,
            "striker_wz_rad_s": self.striker.wz,
            "striker_mass_kg": self.striker.mass,
            "striker_speed_mps": float(np.hypot(self.striker_before.vx, self.striker_before.vy)),
        }


class NoApproach(ValueError):
    """The striker does not approach the ego at the contact point."""


def _perp(r: np.ndarray) -> np.ndarray:
    return np.array([-r[1], r[0]])


def _cross(r: np.ndarray, j: np.ndarray) -> float:
    return float(r[0] * j[1] - r[1] * j[0])


def _energy_terms(k: np.ndarray, n: np.ndarray, t: np.ndarray, un: float, ut: float,
                  e: float) -> tuple[float, float, float]:
    """The energy an impulse J = Jn·(n + r·t) takes out, with Jn from Newton's restitution,
    is Jn²/c times a quadratic in the impulse ratio r, g(r) = a2·r² + a1·r + a0; its
    coefficients (c = -(1 + e)·(u·n) > 0; g(0) = a0 ≥ 0: a frictionless impact never makes
    energy)."""
    knn, knt, ktt = float(n @ k @ n), float(n @ k @ t), float(t @ k @ t)
    c = -(1.0 + e) * un
    return (-(knt * ut + 0.5 * c * ktt), -(knn * ut + knt * un + c * knt),
            knn * un * (e - 1.0) / 2.0)


def _energy_gained(k, n, t, un, ut, e, ratio) -> bool:
    a2, a1, a0 = _energy_terms(k, n, t, un, ut, e)
    return a2 * ratio * ratio + a1 * ratio + a0 < 0.0


def _energy_bound(k, n, t, un, ut, e, ratio) -> float:
    """The impulse ratio nearest 0's side of ``ratio`` at which the impact makes no energy:
    the root of g between 0 and ``ratio``."""
    a2, a1, a0 = _energy_terms(k, n, t, un, ut, e)
    if a2 == 0.0:
        return -a0 / a1
    disc = math.sqrt(max(a1 * a1 - 4.0 * a2 * a0, 0.0))
    roots = [r for r in ((-a1 - disc) / (2.0 * a2), (-a1 + disc) / (2.0 * a2))
             if r * ratio >= 0.0 and abs(r) <= abs(ratio)]
    return min(roots, key=abs) if roots else 0.0


def solve(a: Body, b: Body, where: Contact, restitution: float,
          contact_friction: float) -> Impact:
    """The impulse at P (DESIGN §3.7): sticking if the friction can hold it, else sliding;
    and in neither case more tangential impulse than makes no energy."""
    p, n = where.point, where.normal
    t = np.array([-n[1], n[0]])
    r_a = p - np.array([a.x, a.y])
    r_b = p - np.array([b.x, b.y])
    pa, pb = _perp(r_a), _perp(r_b)
    u = (a.velocity + a.wz * pa) - (b.velocity + b.wz * pb)
    un, ut = float(u @ n), float(u @ t)
    if not un < 0.0:
        raise NoApproach(f"the striker does not approach the ego at the contact point: their "
                         f"relative velocity there is {-un:.3g} m/s along the face's normal "
                         "(into the ego's face is positive)")
    k = ((1.0 / a.mass + 1.0 / b.mass) * np.eye(2) + np.outer(pa, pa) / a.iz
         + np.outer(pb, pb) / b.iz)
    # Sticking: the normal velocity reversed times e, the tangential one brought to rest.
    j = np.linalg.solve(k, -(1.0 + restitution) * un * n - ut * t)
    ratio = float(j @ t) / float(j @ n)
    sliding = abs(ratio) > contact_friction
    if sliding:  # sliding: the friction's full share, against the slip
        ratio = -math.copysign(contact_friction, ut)
    bounded = _energy_gained(k, n, t, un, ut, restitution, ratio)
    if bounded:
        ratio = _energy_bound(k, n, t, un, ut, restitution, ratio)
    if sliding or bounded:
        d = n + ratio * t
        j = (-(1.0 + restitution) * un / float(n @ k @ d)) * d
    a_after = Body(a.mass, a.iz, a.x, a.y, *(a.velocity + j / a.mass),
                   a.wz + _cross(r_a, j) / a.iz)
    b_after = Body(b.mass, b.iz, b.x, b.y, *(b.velocity - j / b.mass),
                   b.wz - _cross(r_b, j) / b.iz)
    loss = a.energy() + b.energy() - a_after.energy() - b_after.energy()
    return Impact(
        ego=a_after, striker=b_after, striker_before=b, impulse=j, sliding=sliding and not bounded,
        energy_bounded=bounded, approach_mps=-un,
        delta_v_mps=float(np.hypot(*j)) / a.mass,
        pdof_deg=(-math.degrees(math.atan2(-j[1], -j[0]))) % 360.0,
        energy_loss_j=loss)
