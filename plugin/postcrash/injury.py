"""Occupant injury risk from an impact's delta-V and its direction (DESIGN §3.9).

Augenstein et al. 2003 (AAAM 47; NASS-CDS 1995-99 and CIREN, belted and unbelted occupants aged
12 and over): P(MAIS 3+) = 1 / (1 + exp(-(b0 + b1·ΔV))), ΔV in mph, by the direction of the
force for an occupant in the driver's seat (on the left): the principal direction of force
(PDOF, SAE J224, clockwise from the nose) picks the curve.
"""

from __future__ import annotations

import math

MPH = 0.44704  # m/s

# direction: (b0, b1 per mph)
CURVES = {
    "frontal": (-4.1373, 0.1228),
    "near_side": (-4.0664, 0.1903),  # the driver's side: the left
    "far_side": (-4.4873, 0.1466),
    "rear": (-5.665, 0.1424),
    "any": (-4.1951, 0.1301),  # the direction unknown
}


def direction(pdof_deg: float | None) -> str:
    """The curve of a PDOF (degrees clockwise from the nose): frontal 315-45°, far side
    (the right) 45-135°, rear 135-225°, near side (the left) 225-315°."""
    if pdof_deg is None or not math.isfinite(pdof_deg):
        return "any"
    a = pdof_deg % 360.0
    if a >= 315.0 or a < 45.0:
        return "frontal"
    if a < 135.0:
        return "far_side"
    if a < 225.0:
        return "rear"
    return "near_side"


def mais3_risk(delta_v_mps: float, pdof_deg: float | None = None) -> float:
    """P(MAIS 3+) of an occupant of a vehicle whose delta-V is ``delta_v_mps`` (m/s), by the
    direction of the force (``pdof_deg``; None: any direction)."""
    b0, b1 = CURVES[direction(pdof_deg)]
    return 1.0 / (1.0 + math.exp(-(b0 + b1 * delta_v_mps / MPH)))
