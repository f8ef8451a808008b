"""The SUMO host: libsumo by default, TraCI for sumo-gui; ``attach`` for a user's own loop."""

from postcrash.sumo.recovery import Recovery, attach

__all__ = ["Recovery", "attach"]
