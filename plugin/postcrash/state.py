"""A driven vehicle's state, as the model integrates it and the hosts read and write it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EgoState:
    """Body velocities and CG pose in the world frame (DESIGN §2)."""

    vx: float
    vy: float
    wz: float
    x: float
    y: float
    psi: float

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.wz, self.x, self.y, self.psi], dtype=np.float64)
