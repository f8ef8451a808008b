"""``postcrash/CollisionRecovery-v0``: CollisionInjection on highway-env's ``highway-fast-v0``.

postcrash's highway: three lanes, 20 vehicles, 10 Hz frames (a whole number of 1 ms sub-steps),
a 1 Hz policy, the ego in the middle lane held at 30 m/s (the speed the paper's presets are
made for) with 120 m of free lane ahead, and the paper's Case 1 impact at 5 s with its control
preset, the recovery's errors in the observation (RecoveryObservation). Every keyword of
``gymnasium.make`` is CollisionInjection's (a scenario's keys), but ``config``
(highway-fast-v0's config, over postcrash's), ``render_mode`` and ``recovery_observation``
(False: the environment's own observation); a section given
is merged over these defaults key by key (a ``collision`` with a ``striker`` takes no default
vy0, wz0).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium

if TYPE_CHECKING:
    from postcrash.highway.injection import CollisionInjection
    from postcrash.highway.observation import RecoveryObservation

BASE_ENV = "highway-fast-v0"
# highway-fast-v0's config for postcrash's highway.
HIGHWAY_CONFIG = {
    "lanes_count": 3,
    "vehicles_count": 20,
    "vehicles_density": 1.5,
    "simulation_frequency": 10,  # [Hz] a whole number of 1 ms sub-steps a frame
    "policy_frequency": 1,  # [Hz]
    "initial_lane_id": 1,
}
# The wrapper's scene on it.
HIGHWAY_SCENE = {"ego_speed": 30.0, "ego_clearance_m": 120.0}
DEFAULTS = {
    "duration": 20.0,
    "collision": {"time": 5.0, "vy0": 20.0, "wz0": 0.0},
    "control": {"kind": "heuristic", "preset": "paper-case1-generalized"},
    "highway": HIGHWAY_SCENE,
}


def collision_recovery_env(config: dict | None = None, render_mode: str | None = None,
                           recovery_observation: bool = True,
                           **scenario: Any) -> CollisionInjection | RecoveryObservation:
    """The registered environment's entry point."""
    # Imported here: the constants above serve the scenario's checks without highway-env's
    # vehicles and postcrash's kernels.
    from postcrash.errors import InputError
    from postcrash.highway import ENV_ID
    from postcrash.highway.injection import CollisionInjection
    from postcrash.highway.observation import RecoveryObservation

    if "env" in scenario:
        raise InputError(f"{ENV_ID}: env = {scenario['env']!r}: expected no env: this is "
                         f"CollisionInjection on {BASE_ENV}; on another environment, "
                         "CollisionInjection(gymnasium.make(id), ...)")
    env = gymnasium.make(BASE_ENV, config={**HIGHWAY_CONFIG, **(config or {})},
                         render_mode=render_mode)
    merged = {**DEFAULTS, **scenario}
    for section in ("collision", "control", "highway"):
        if section in scenario and isinstance(scenario[section], dict):
            defaults = dict(DEFAULTS[section])
            if section == "collision" and "striker" in scenario[section]:
                # A striker makes the impact: not the default state after it.
                defaults = {k: v for k, v in defaults.items() if k not in ("vy0", "wz0")}
            merged[section] = {**defaults, **scenario[section]}
    wrapped = CollisionInjection(env, **merged)
    return RecoveryObservation(wrapped) if recovery_observation else wrapped
