"""highway-env's frame (DESIGN §2): positions are the vehicle centre and y points to the
right-hand lanes (screen down), so its frame is the world frame mirrored in the x axis."""

from __future__ import annotations


def to_highway(x: float, y: float, psi: float) -> tuple[float, float, float]:
    """World CG pose (x, y, ψ counter-clockwise) → highway-env (x, y, heading)."""
    return x, -y, -psi


def from_highway(x: float, y: float, heading: float) -> tuple[float, float, float]:
    """highway-env (x, y, heading) → world CG pose (x, y, ψ counter-clockwise)."""
    return x, -y, -heading
