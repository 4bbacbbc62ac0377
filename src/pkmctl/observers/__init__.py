"""Velocity observers: each a frozen parameter object whose ``build`` returns a compiled step."""

from pkmctl.observers.high_gain import HighGain
from pkmctl.observers.oracle import TrueVelocity

OBSERVERS = {o.kind: o for o in (HighGain, TrueVelocity)}
"""Observer classes by scenario ``kind``."""

__all__ = ["OBSERVERS", "HighGain", "TrueVelocity"]
