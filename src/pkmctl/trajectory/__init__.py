"""Reference trajectories: profiles, pick-and-place cycles, mapping to joint space."""

from pkmctl.trajectory.pick_place import PickAndPlace, Reference, sample_reference
from pkmctl.trajectory.profiles import PROFILES, Profile

__all__ = ["PROFILES", "PickAndPlace", "Profile", "Reference", "sample_reference"]
