"""The highway-env host: ``CollisionInjection``, a gymnasium wrapper for post-collision
recovery in any highway-env environment, ``RecoveryObservation``, the recovery's errors in the
observation, and ``postcrash/CollisionRecovery-v0``, both on the fast highway."""

from __future__ import annotations

from postcrash.highway.defaults import ENV_ID


def register_envs() -> None:
    """Register ``postcrash/CollisionRecovery-v0`` with gymnasium (idempotent, cheap: the
    environment's module is only imported by ``gymnasium.make``)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID,
                           entry_point="postcrash.highway.env:collision_recovery_env")


def __getattr__(name: str):
    # The wrappers import highway-env: only when asked for.
    if name == "CollisionInjection":
        from postcrash.highway.injection import CollisionInjection

        return CollisionInjection
    if name == "RecoveryObservation":
        from postcrash.highway.observation import RecoveryObservation

        return RecoveryObservation
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
