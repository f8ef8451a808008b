"""``RecoveryObservation``: the recovery's errors beside the environment's own observation.

``CollisionInjection`` keeps the environment's observation space; an agent that learns the
recovery asks for these, as gymnasium's ``TimeAwareObservation`` adds the time::

    env = RecoveryObservation(CollisionInjection(gymnasium.make("roundabout-v0"), ...))
    obs, info = env.reset(seed=1)
    obs["env"]       # roundabout-v0's own observation
    obs["recovery"]  # [e_y, e_psi, vy, wz]

``postcrash/CollisionRecovery-v0`` has it on (``recovery_observation=False`` leaves it off).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from postcrash.highway.injection import injection


class RecoveryObservation(gymnasium.ObservationWrapper, gymnasium.utils.RecordConstructorArgs):
    """A Dict observation: ``"env"``, the wrapped environment's own; ``"recovery"``, Box(4)
    float32 [e_y (m, left of the path positive), e_ψ (rad), vy (m/s, left positive), wz (rad/s,
    counter-clockwise)] of the ego, in the world frame (DESIGN §2). Before the impact e_y, e_ψ
    are against the ego's current lane and vy = wz = 0.

    Args:
        env: An environment with a ``CollisionInjection`` among its wrappers.
    """

    def __init__(self, env: gymnasium.Env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.ObservationWrapper.__init__(self, env)
        self._injection = injection(env)  # raises where there is none
        self.observation_space = spaces.Dict({
            "env": env.observation_space,
            "recovery": spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32),
        })

    def observation(self, observation: Any) -> dict[str, Any]:
        return {"env": observation,
                "recovery": self._injection.recovery_state().astype(np.float32)}
