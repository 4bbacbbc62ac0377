"""Controllers: each a frozen gain object whose ``build`` returns a compiled :class:`Component`."""

from pkmctl.control.dual_mode import DualMode
from pkmctl.control.pd import PD

CONTROLLERS = {c.kind: c for c in (PD, DualMode)}
"""Controller classes by scenario ``kind``."""

__all__ = ["CONTROLLERS", "PD", "DualMode"]
