"""The identification's processing settings: the defaults of the steps of :mod:`pkmctl.identify.idim`
(bandwidth energy, differentiation and parallel cut-off factors, torque delay, low-speed threshold,
edge transients, outlier limits), the filters of one experiment (:class:`FilterSettings`), and the
check of every option, each refused in one line that names it (:func:`check_settings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.errors import IdentificationError

__all__ = [
    "BANDWIDTH_ENERGY", "CUTOFF_FACTOR", "DIFFERENTIATION_FACTOR", "EDGE_PERIODS", "FilterSettings",
    "LOW_SPEED", "MAX_CUTOFF", "MAX_LEFT_OUT", "MIN_OUTLIER_SIGMA", "TORQUE_DELAY", "check_settings",
    "is_number", "named"
]

BANDWIDTH_ENERGY = 0.99
"""Fraction of the joint-velocity energy below the trajectory bandwidth."""


CUTOFF_FACTOR = 5.0
"""Default ratio of the parallel filter's cut-off ``f_d`` to the trajectory bandwidth."""


DIFFERENTIATION_FACTOR = 8.0
"""Default ratio of the differentiation cut-off ``f_c`` to the parallel filter's ``f_d``."""


TORQUE_DELAY = 0.5
"""Default lag of the applied torque behind the logged one, sampling periods (zero-order hold)."""


LOW_SPEED = 0.01
"""Default joint speed (rad/s) below which a sample is left out of its joint's equations."""


EDGE_PERIODS = 3.0
"""Periods of the decimation cut-off discarded at each end of the filtered data."""


MAX_CUTOFF = 0.4
"""Largest cut-off of either filter, as a fraction of the sampling rate."""


MAX_LEFT_OUT = 0.5
"""Largest fraction of a joint's samples (low speed) or equations (outliers) that may be left out."""


MIN_OUTLIER_SIGMA = 2.0
"""Smallest outlier threshold, standard deviations: a tighter one removes good equations."""


@dataclass(frozen=True)
class FilterSettings:
    """How positions are differentiated and both sides of the model filtered and decimated.

    Parameters
    ----------
    Ts : float
        Sampling period of the data the settings apply to, s.
    cutoff_hz : float
        Cut-off of the zero-phase Butterworth low-pass applied to ``q_m`` before differentiation, Hz.
    decimation_cutoff_hz : float
        Cut-off of the parallel low-pass applied to the torque and the regressor columns, Hz.
    decimation : int
        One sample in ``decimation`` is kept after the parallel filter.
    edge : int
        Samples discarded at each end after filtering.
    order : int
        Order of both Butterworth filters (doubled by forward-backward filtering).
    bandwidth_hz : float
        Trajectory bandwidth the cut-offs were chosen from, Hz (``nan`` when the cut-offs were given).
    torque_delay : float
        Lag of the applied torque behind the logged one, sampling periods (0.5: the drives hold each
        command over a period); the torque is resampled that much earlier
        (:mod:`pkmctl.identify.filtering`, step 3).
    """

    Ts: float
    cutoff_hz: float
    decimation_cutoff_hz: float
    decimation: int
    edge: int
    order: int = 4
    bandwidth_hz: float = math.nan
    torque_delay: float = TORQUE_DELAY

    def describe(self) -> str:
        """One line: cut-offs, decimation, edges, torque alignment."""
        return (f"differentiation cut-off {self.cutoff_hz:.4g} Hz (bandwidth {self.bandwidth_hz:.3g} Hz), "
                f"parallel filter {self.decimation_cutoff_hz:.4g} Hz, decimation 1/{self.decimation}, "
                f"{self.edge} edge samples dropped, torque delayed {self.torque_delay:g} period(s)")


def is_number(value) -> bool:
    """A real number (a bool is not one); ``nan`` and ``inf`` count, the comparisons then reject them.

    Parameters
    ----------
    value : object
        The value to test.
    """
    real = isinstance(value, int | float | np.integer | np.floating)
    return real and not isinstance(value, bool | np.bool_)


def named(labels: dict | None, name: str) -> str:
    """How the caller calls setting ``name`` (an option of the command line, or the name itself).

    Parameters
    ----------
    labels : dict or None
        The caller's names of the settings (e.g. the command-line options), by setting name.
    name : str
        The setting's name.
    """
    return (labels or {}).get(name, name)


def check_settings(*, cutoff_hz=None, decimation_cutoff_hz=None, decimation=None, torque_delay=TORQUE_DELAY,
                   low_speed=LOW_SPEED, outlier_sigma=3.0, raw_outlier_sigma=5.0,
                   labels: dict | None = None) -> None:
    """Check the identification's settings on their own (the ranges that depend on the data are
    checked by :func:`filter_settings` and :func:`identify`).

    Parameters
    ----------
    cutoff_hz, decimation_cutoff_hz : float or None
        Cut-offs, Hz: positive and finite when given.
    decimation : int or None
        An integer ≥ 1 when given.
    torque_delay : float
        Periods, 0 to 10.
    low_speed : float
        rad/s, finite and ≥ 0.
    outlier_sigma, raw_outlier_sigma : float
        Standard deviations, ≥ :data:`MIN_OUTLIER_SIGMA` (``inf`` allowed).
    labels : dict, optional
        Names of the settings in the messages.

    Raises
    ------
    IdentificationError
        Naming the first setting out of its range.
    """
    for name, value in (("cutoff_hz", cutoff_hz), ("decimation_cutoff_hz", decimation_cutoff_hz)):
        if value is not None and not (is_number(value) and math.isfinite(value) and value > 0):
            raise IdentificationError(f"{named(labels, name)} must be a positive frequency in Hz, "
                                      f"got {value!r}")
    if decimation is not None and not (isinstance(decimation, int | np.integer) and decimation >= 1):
        raise IdentificationError(f"{named(labels, 'decimation')} must be an integer ≥ 1, "
                                  f"got {decimation!r}")
    if not (is_number(torque_delay) and 0.0 <= torque_delay <= 10.0):
        raise IdentificationError(f"{named(labels, 'torque_delay')} must be between 0 and 10 periods, "
                                  f"got {torque_delay!r}")
    if not (is_number(low_speed) and math.isfinite(low_speed) and low_speed >= 0):
        raise IdentificationError(f"{named(labels, 'low_speed')} must be a speed ≥ 0 in rad/s, "
                                  f"got {low_speed!r}")
    for key, k in (("outlier_sigma", outlier_sigma), ("raw_outlier_sigma", raw_outlier_sigma)):
        if not (is_number(k) and k >= MIN_OUTLIER_SIGMA):
            raise IdentificationError(f"{named(labels, key)} must be a number of standard deviations ≥ "
                                      f"{MIN_OUTLIER_SIGMA:g} (inf: no rejection), got {k!r}")
