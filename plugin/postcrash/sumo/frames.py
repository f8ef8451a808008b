"""SUMO's frame (DESIGN §2): positions are the front-bumper centre, angles navigational degrees
(0 = north, clockwise). The world frame is SUMO's network frame, x east and y north."""

from __future__ import annotations

import math


def to_sumo(x: float, y: float, psi: float, cg_to_front: float) -> tuple[float, float, float]:
    """CG pose (x, y, ψ in rad, counter-clockwise from east) → (front x, front y, angle deg)."""
    angle = (90.0 - math.degrees(psi)) % 360.0
    return x + cg_to_front * math.cos(psi), y + cg_to_front * math.sin(psi), angle


def from_sumo(x_front: float, y_front: float, angle_deg: float,
              cg_to_front: float) -> tuple[float, float, float]:
    """(front x, front y, navigational angle in deg) → CG pose (x, y, ψ in (-π, π])."""
    psi = math.radians(90.0 - angle_deg)
    psi = math.atan2(math.sin(psi), math.cos(psi))
    return x_front - cg_to_front * math.cos(psi), y_front - cg_to_front * math.sin(psi), psi
