"""postcrash: post-collision recovery of an ego vehicle inside a traffic simulation."""

from postcrash.highway import register_envs

__version__ = "0.1.0"

register_envs()
