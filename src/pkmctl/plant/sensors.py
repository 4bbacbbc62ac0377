"""Encoder and actuator models (REFERENCE §4, DESIGN "Sample semantics").

* Encoder on the motor: ``counts_per_rev`` counts per motor revolution through a ``gear_ratio``:1
  gearbox, so the joint resolution is ``Δ = 2π/(counts_per_rev·gear_ratio)`` rad and the
  measurement is ``Δ·round(q/Δ)`` (Simulink's Quantizer convention).
* Actuator: the commanded torque is saturated at ``±tau_max`` and applied ``delay_samples`` periods
  later, held constant over each period (zero-order hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Encoder:
    """A quantizing position encoder.

    Parameters
    ----------
    counts_per_rev : int
        Measurable positions per motor revolution.
    gear_ratio : float
        Motor revolutions per joint revolution.
    quantize : bool
        False gives an ideal (unquantized) sensor.
    """

    counts_per_rev: int = 8192
    gear_ratio: float = 21.0
    quantize: bool = True

    @property
    def resolution(self) -> float:
        """Joint-side resolution ``Δ``, rad (0 when quantization is off)."""
        if not self.quantize:
            return 0.0
        return 2 * math.pi / (self.counts_per_rev * self.gear_ratio)


@dataclass(frozen=True)
class Actuator:
    """Torque saturation and transport delay.

    Parameters
    ----------
    tau_max : float
        Joint-side torque limit, N·m (TPM 050 with gear 21: about 500 N·m).
    delay_samples : int
        Periods between a command and its application.
    """

    tau_max: float = 500.0
    delay_samples: int = 0
