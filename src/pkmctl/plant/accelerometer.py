"""The accelerometer on the platform (the paper's section 7.2 tests: "an accelerometer on the platform
is used as a sensor").

It measures the platform's **specific force** along every task axis, ``f = Ẍ − g_vec`` (m/s²; at rest
it reads ``−g`` on the vertical axis, which points down), through its conditioner's first-order
low-pass of bandwidth ``f_s``::

    ẏ = ω_s (f − y),       ω_s = 2π f_s

``y`` is a state of the plant (:mod:`pkmctl.plant.bending`), integrated with it, so the reading is
exact between samples whatever the torque does. The loop then reads ``y`` as the ADC does
(:func:`pkmctl.plant.auxiliary.read_aux`): plus white noise, clipped to ``±range``. A noise of
spectral density ``n_d`` (m/s²/√Hz) behind the first-order low-pass has the variance
``n_d² · (π/2) f_s`` (the low-pass's equivalent noise bandwidth), which is the per-sample standard
deviation used. Defaults: a ±200 g IEPE accelerometer (the platform reaches 40 g on the paper's
cycle at 40 G), 100 µg/√Hz with its conditioner and ADC, 1 kHz anti-aliasing bandwidth at the
2 kHz sampling rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.plant.auxiliary import aux_channels
from pkmctl.robots import G_EARTH

__all__ = [
    "Accelerometer", "BANDWIDTH_DEFAULT", "NOISE_DENSITY_DEFAULT", "RANGE_DEFAULT", "accelerometer_of",
    "plane_gravity"
]

RANGE_DEFAULT = 200 * G_EARTH
"""Measurement range, ±m/s² (200 g)."""
NOISE_DENSITY_DEFAULT = 100e-6 * G_EARTH
"""Noise spectral density, m/s²/√Hz (100 µg/√Hz)."""
BANDWIDTH_DEFAULT = 1000.0
"""Bandwidth of the conditioner's low-pass, Hz."""


@dataclass(frozen=True)
class Accelerometer:
    """A multi-axis accelerometer on the platform.

    Parameters
    ----------
    range : float
        Measurement range, ±m/s².
    noise_density : float
        White-noise spectral density, m/s²/√Hz.
    bandwidth_hz : float
        First-order bandwidth of the sensor and its conditioner, Hz.
    seed : int
        Seed of the noise.
    """

    range: float = RANGE_DEFAULT
    noise_density: float = NOISE_DENSITY_DEFAULT
    bandwidth_hz: float = BANDWIDTH_DEFAULT
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("range", "bandwidth_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.noise_density) and self.noise_density >= 0):
            raise ValueError(f"noise_density must be a non-negative number, got {self.noise_density!r}")

    @property
    def noise_std(self) -> float:
        """Per-sample noise standard deviation, m/s²: ``n_d·sqrt(π f_s/2)``."""
        return self.noise_density * math.sqrt(0.5 * math.pi * self.bandwidth_hz)

    @property
    def omega(self) -> float:
        """``2π f_s``, rad/s."""
        return 2 * math.pi * self.bandwidth_hz

    def channels(self, axes: int, n_cmd: int = 0, stage: bool = False) -> np.ndarray:
        """The loop's auxiliary-channel vector for this sensor on ``axes`` task axes
        (:func:`pkmctl.plant.auxiliary.aux_channels`), with ``n_cmd`` auxiliary commands.

        Parameters
        ----------
        axes : int
            Task axes measured (one auxiliary measurement each, of :attr:`noise_std` and ±:attr:`range`,
            m/s²).
        n_cmd : int, optional
            Auxiliary commands the plant takes after the torques.
        stage : bool, optional
            Whether the vibration-control stage runs.
        """
        return aux_channels(n_cmd, np.full(axes, self.noise_std), np.full(axes, self.range), self.seed, stage)


def plane_gravity(robot) -> float:
    """The gravity along the robot's vertical task axis, m/s²: what the accelerometer reads at rest
    (0 for a robot moving in a horizontal plane, such as the horizontal five-bar).

    Parameters
    ----------
    robot
        The robot; its ``dynamics.g_plane`` (or else ``dynamics.g``), m/s², is read.
    """
    return float(getattr(robot.dynamics, "g_plane", robot.dynamics.g))


def accelerometer_of(sensor) -> Accelerometer | None:
    """The scenario's accelerometer (``[sensor]`` section), or None when there is none.

    Parameters
    ----------
    sensor
        The scenario's ``[sensor]`` section: ``accelerometer`` (on or off), ``accelerometer_range``
        (±m/s²), ``accelerometer_noise_density`` (m/s²/√Hz), ``accelerometer_hz`` (Hz) and ``seed``.
    """
    if not getattr(sensor, "accelerometer", False):
        return None
    return Accelerometer(sensor.accelerometer_range, sensor.accelerometer_noise_density,
                         sensor.accelerometer_hz, sensor.seed)
