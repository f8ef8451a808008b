"""postcrash: post-collision recovery of an ego vehicle inside a traffic simulation."""

__version__ = "0.1.0"
