"""lander: a reproducible replication of Wilson & Riccardi's EQLM powered-descent study."""

__version__ = "0.1.0"

from lander.sim.env import register as _register

_register()
