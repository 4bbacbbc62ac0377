"""The hardware interface and its backends: ``local``, ``shm``, ``udp`` and ``ethercat`` (CiA 402)."""

from pkmctl.hardware.interface import (
    Capabilities,
    DriveConfig,
    Feedback,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    Lifecycle,
    counts_to_joint,
)

__all__ = ["Capabilities", "DriveConfig", "Feedback", "HardwareError", "HardwareInfo", "HardwareInterface",
           "Lifecycle", "counts_to_joint"]
