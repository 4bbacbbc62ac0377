"""The simulated real robot: rigid dynamics, encoder, actuator."""

from pkmctl.plant.rigid import rigid_plant
from pkmctl.plant.sensors import Actuator, Encoder

__all__ = ["Actuator", "Encoder", "rigid_plant"]
