"""The SUMO host: libsumo by default, TraCI for sumo-gui; ``attach`` for a user's own loop."""

from postcrash.sumo.attached import attach
from postcrash.sumo.recovery import Recovery

__all__ = ["Recovery", "attach"]
