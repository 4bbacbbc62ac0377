"""The encoder model, and where the actuator model lives.

* Encoder on the motor: ``counts_per_rev`` counts per motor revolution through a ``gear_ratio``:1
  gearbox, so the joint resolution is ``Δ = 2π/(counts_per_rev·gear_ratio)`` rad and the
  measurement is ``Δ·round(q/Δ)`` (Simulink's Quantizer convention).
* noise and interpolation error on the angle before quantization, as on a real encoder (seeded);
* the actuator (the loop): the commanded torque is saturated at ``±tau_max`` and applied
  ``delay_samples`` periods later, held constant over each period (zero-order hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl.compiler import kernel

__all__ = [
    "Encoder", "EncoderPacked", "disturbed", "read_angle", "read_counts", "seed_encoder", "start_encoder"
]


class EncoderPacked(IntEnum):
    """Layout of the encoder's parameter vector (:meth:`Encoder.packed`)."""

    DELTA = 0
    NOISE = 1
    INTERP = 2
    INTERP_FREQ = 3
    SEED = 4


_E = EncoderPacked


@dataclass(frozen=True)
class Encoder:
    """A quantizing position encoder on each motor, as imperfect as a real one if asked.

    Parameters
    ----------
    counts_per_rev : int
        Measurable positions per motor revolution.
    gear_ratio : float
        Motor revolutions per joint revolution.
    quantize : bool
        False gives an ideal (unquantized) sensor.
    noise_counts : float
        White noise added to the angle before quantization, RMS, counts.
    interpolation_counts : float
        Interpolation error amplitude, counts: ``A·sin(N_s θ_motor)`` with ``N_s = counts_per_rev/4``
        signal periods per motor turn (a sine/cosine encoder read by a 4× interpolator).
    seed : int
        Seed of the noise.
    """

    counts_per_rev: int = 8192
    gear_ratio: float = 21.0
    quantize: bool = True
    noise_counts: float = 0.0
    interpolation_counts: float = 0.0
    seed: int = 0

    @property
    def resolution(self) -> float:
        """Joint-side resolution ``Δ``, rad (0 when quantization is off)."""
        if not self.quantize:
            return 0.0
        return 2 * math.pi / (self.counts_per_rev * self.gear_ratio)

    def packed(self) -> np.ndarray:
        """The parameters the compiled reading uses (:class:`EncoderPacked`), angles in joint rad."""
        count = 2 * math.pi / (self.counts_per_rev * self.gear_ratio)
        p = np.zeros(len(EncoderPacked))
        p[_E.DELTA] = self.resolution
        p[_E.NOISE], p[_E.INTERP] = self.noise_counts * count, self.interpolation_counts * count
        p[_E.INTERP_FREQ] = self.gear_ratio * self.counts_per_rev / 4
        p[_E.SEED] = self.seed
        return p


@njit(inline="always")
def start_encoder(enc):
    """Seed the noise of a run (in the thread that runs it).

    Parameters
    ----------
    enc : ndarray of float64
        The encoder's packed parameters (:meth:`Encoder.packed`).
    """
    if enc[_E.NOISE] > 0.0:
        np.random.seed(int(enc[_E.SEED]))  # noqa: NPY002 (Numba's per-thread generator, in compiled code)


@njit(inline="always")
def disturbed(enc, angle):
    """The angle the encoder's electronics see: noise, then the interpolation error (rad).

    Parameters
    ----------
    enc : ndarray of float64
        The encoder's packed parameters (:meth:`Encoder.packed`).
    angle : float
        The true joint-side angle, rad.
    """
    if enc[_E.NOISE] > 0.0:
        angle += enc[_E.NOISE] * np.random.standard_normal()  # noqa: NPY002 (Numba's generator)
    if enc[_E.INTERP] > 0.0:
        angle += enc[_E.INTERP] * math.sin(enc[_E.INTERP_FREQ] * angle)
    return angle


@njit(inline="always")
def read_angle(enc, angle):
    """One encoder reading of a joint-side ``angle`` (rad): error terms, then ``Δ·round(·/Δ)``.

    Parameters
    ----------
    enc : ndarray of float64
        The encoder's packed parameters (:meth:`Encoder.packed`).
    angle : float
        The true joint-side angle, rad.
    """
    angle = disturbed(enc, angle)
    delta = enc[_E.DELTA]
    return delta * math.floor(angle / delta + 0.5) if delta > 0.0 else angle


@kernel
def read_counts(enc, angles, counts):
    """The counts of each reading of ``angles`` into ``counts``, drawing the noise as the loop does.

    Parameters
    ----------
    enc : ndarray of float64
        The encoder's packed parameters (:meth:`Encoder.packed`).
        Its resolution must be positive (a quantizing encoder).
    angles : ndarray of float64
        The true joint-side angles, rad.
    counts : ndarray
        Written with the counts (the reading over ``Δ``, rounded), as many as it holds.
    """
    for i in range(counts.shape[0]):
        counts[i] = math.floor(disturbed(enc, angles[i]) / enc[_E.DELTA] + 0.5)


@kernel
def seed_encoder(enc):
    """Seed the encoder's noise in this thread, as a simulated run does at its start.

    Parameters
    ----------
    enc : ndarray of float64
        The encoder's packed parameters (:meth:`Encoder.packed`).
    """
    start_encoder(enc)
