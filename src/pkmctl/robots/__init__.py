"""Robots: geometry, kinematics and dynamics. Par2 is the first one."""

from pkmctl.robots.par2 import G_EARTH, Par2, Par2Dynamics, Par2Geometry

__all__ = ["G_EARTH", "Par2", "Par2Dynamics", "Par2Geometry"]
