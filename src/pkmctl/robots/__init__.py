"""Robots: geometry, kinematics and dynamics behind one interface (:mod:`pkmctl.robots.base`), the
NumPy facade they share (:mod:`pkmctl.robots.facade`) and their generated compiled kernels
(:mod:`pkmctl.robots.codegen`).

:data:`ROBOTS` maps the scenario's ``[robot] kind`` to each robot's scenario section, whose
``robot()`` builds the robot; :mod:`pkmctl.robots.model` is the compiled model every component calls.
"""

from pkmctl.robots.base import G_EARTH, Robot
from pkmctl.robots.delta import Delta, DeltaConfig, DeltaDynamics, DeltaGeometry
from pkmctl.robots.five_bar import FiveBar, FiveBarConfig, FiveBarDynamics, FiveBarGeometry
from pkmctl.robots.model import ROBOT_CONFIGS
from pkmctl.robots.par2 import Par2, Par2Config, Par2Dynamics, Par2Geometry

ROBOTS = {c.kind: c for c in ROBOT_CONFIGS}
"""Robot scenario sections by ``[robot] kind``: every robot module of the package (the generated
:mod:`pkmctl.robots.model` lists them)."""

DEFAULT_KIND = "par2"
"""The robot of a scenario that names none: the paper's."""

__all__ = ["DEFAULT_KIND", "G_EARTH", "ROBOTS", "Delta", "DeltaConfig", "DeltaDynamics", "DeltaGeometry",
           "FiveBar", "FiveBarConfig", "FiveBarDynamics", "FiveBarGeometry", "Par2", "Par2Config",
           "Par2Dynamics", "Par2Geometry", "Robot"]
