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

from postcrash.highway.defaults import BASE_ENV, DEFAULTS, ENV_ID, HIGHWAY_CONFIG

if TYPE_CHECKING:
    from postcrash.highway.injection import CollisionInjection
    from postcrash.highway.observation import RecoveryObservation


def collision_recovery_env(config: dict | None = None, render_mode: str | None = None,
                           recovery_observation: bool = True,
                           **scenario: Any) -> CollisionInjection | RecoveryObservation:
    """The registered environment's entry point."""
    # Imported here: registering the environment imports neither highway-env's vehicles nor
    # postcrash's kernels.
    from postcrash.errors import InputError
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
