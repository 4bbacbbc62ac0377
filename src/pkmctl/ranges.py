"""The plausible ranges of a real robot's values: the shared bounds of the scenario keys.

A physically absurd value (a 10 km arm, a 10⁹ N·m torque limit, a gain that is a typo) is refused
by the schema where it enters rather than simulated into a warning and a metre of error. Each bound is
a :class:`~pkmctl.schema.Bound`, carrying its reason, which the key reference prints after the key's
meaning; the bounds are generous (a factor of ten or more beyond the largest robot of the family) so
that they never refuse a real design, and one copy of each serves every robot, controller and
observer that has the quantity.

The paper's values, for scale: Par2's arms are 0.375 m and 0.825 m, its motor inertia 0.19 kg·m², its
plate 0.5 kg, its motors 500 N·m at the joint, its gains K_p = 94.5 N·m/rad and λ = 25 1/s
(Tables 1, 2 and 4 of the paper).
"""

from __future__ import annotations

import math

from pkmctl.schema import Bound

__all__ = [
    "ADAPTATION", "CONDITION", "FREQUENCY", "GAIN", "GRAVITY", "GRAVITY_FORCE", "INERTIA", "JOINT_ANGLE",
    "JOINT_SPEED", "LENGTH", "MASS", "MEMORY_MB", "MOTION_TIME", "OBSERVER_TIME", "SATURATION_SLOPE",
    "SMOOTHING_SPEED", "STILL_SPEED", "STOP_TIME", "SURFACE_RATE", "TORQUE", "TORQUE_RATE", "VISCOUS"
]

LENGTH = Bound(5.0, "longer than any link or stroke of an industrial parallel robot (the largest "
                    "Deltas reach about 1.6 m)")
"""A link length, stroke or workspace coordinate, m."""

MASS = Bound(100.0, "heavier than any link, platform or payload of a high-acceleration parallel robot "
                    "(the heaviest Delta payloads are about 15 kg)")
"""A mass, kg."""

INERTIA = Bound(100.0, "500 times Par2's motor and gearbox (0.19 kg·m²) and beyond any arm of the "
                       "family")
"""A moment of inertia about a joint, kg·m²."""

VISCOUS = Bound(1.0e3, "more than 1000 times Par2's 0.8 N·m·s/rad: a joint that viscous would barely "
                       "move")
"""A viscous friction or damping at a joint, N·m·s/rad."""

TORQUE = Bound(1.0e5, "beyond the peak torque of the largest servo gearmotors (a few 10³ N·m)")
"""A joint torque, a torque limit, an offset or a friction torque, N·m."""

TORQUE_RATE = Bound(1.0e9, "the largest torque limit reached in 0.1 ms, faster than any drive's "
                           "current loop")
"""A rate of change of joint torque, N·m/s."""

GRAVITY = Bound(30.0, "above the surface gravity of every planet (Jupiter: 24.8 m/s²)")
"""The acceleration of gravity, m/s²."""

GRAVITY_FORCE = Bound(MASS * GRAVITY, "the heaviest mass at the largest gravity")
"""A gravity force, N."""

JOINT_SPEED = Bound(1.0e3, "about 10 000 rpm at the joint, beyond any motor behind its gearbox")
"""A joint speed, rad/s."""

JOINT_ANGLE = Bound(2 * math.pi, "a full turn")
"""A joint angle or an angular margin, rad (lower bounds take ``-JOINT_ANGLE``)."""

CONDITION = Bound(1.0e4, "a Jacobian that ill-conditioned is at a singularity, where no limit is a "
                         "safe one")
"""A limit on the condition number of a Jacobian (dimensionless)."""

FREQUENCY = Bound(1.0e4, "above the Nyquist frequency of any sampling rate a servo drive runs (≤ 16 "
                         "kHz)")
"""A frequency of the reference or of a filter, Hz."""

MOTION_TIME = Bound(60.0, "a pick-and-place motion lasting a minute is no longer one")
"""The duration of one motion or pause of the reference, s."""

OBSERVER_TIME = Bound(1.0, "an observer or filter slower than a second no longer estimates a speed "
                           "of motions that last a tenth of one")
"""A time constant of a velocity observer, s."""

STOP_TIME = Bound(10.0, "a stop or a window that long is no reflex")
"""A duration of the supervisor's stop or a measurement window, s."""

STILL_SPEED = Bound(10.0, "a joint turning 10 rad/s is not still")
"""The speed under which a joint counts as still, rad/s."""

SMOOTHING_SPEED = Bound(10.0, "a Coulomb friction smoothed over more than 10 rad/s is a viscous one")
"""The speed over which a smoothed Coulomb friction changes sign, rad/s."""

SATURATION_SLOPE = Bound(1.0e3, "Sat(αs) saturated by 1 mrad/s of s is a discontinuous switch, "
                                "which chatters")
"""The slope α of the Dual Mode's smooth switch ``Sat(αs)``, s/rad."""

GAIN = Bound(1.0e6, "10⁴ times the paper's gains: a larger value is a typo, not a tuning")
"""An upper bound on a controller gain, in the gain's unit."""

ADAPTATION = Bound(1.0e6, "10⁶ times the paper's adaptation gains: a larger value is a typo, not a "
                          "tuning")
"""An upper bound on an adaptation gain or an initial parameter estimate, in its unit."""

SURFACE_RATE = Bound(1.0e4, "a sliding surface converging in 0.1 ms, a fifth of the paper's 0.5 ms "
                            "period")
"""The sliding surface's λ, 1/s."""

MEMORY_MB = Bound(float(1 << 20), "1 TiB, beyond any machine pkmctl runs on")
"""A memory limit, MiB."""
