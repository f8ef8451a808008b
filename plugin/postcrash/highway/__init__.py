"""The highway-env host: a gymnasium environment for post-collision recovery."""

ENV_ID = "postcrash/CollisionRecovery-v0"


def register_envs() -> None:
    """Register ``postcrash/CollisionRecovery-v0`` with gymnasium (idempotent, cheap: the
    environment's module is only imported by ``gymnasium.make``)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="postcrash.highway.env:CollisionRecoveryEnv")
