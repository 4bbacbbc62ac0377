"""The noise level of each logged signal, estimated from the log itself: the residuals' weights.

For a signal sampled fast against its motion, the fourth difference
``Δ⁴s_k = s_{k+2} − 4 s_{k+1} + 6 s_k − 4 s_{k−1} + s_{k−2}`` removes the motion (a smooth signal's
fourth difference is ``s⁗ Ts⁴``, negligible at 2 kHz) and multiplies white noise of variance ``σ²``
by ``1 + 16 + 36 + 16 + 1 = 70``; so ``σ̂ = rms(Δ⁴s)/√70`` per column. For encoder positions the
quantization sets a floor, ``Δ/√12`` (a uniform rounding error over one count ``Δ``, which the
fourth difference already holds while the joint moves, and misses at rest). The estimate
is a weight, not the model's noise: the standard deviations of the parameters come from the
residuals themselves (:mod:`pkmctl.calibrate.uncertainty`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["encoder_noise_counts", "noise_levels"]

FOURTH_DIFFERENCE_GAIN = 70.0
"""Variance gain of the fourth difference on white noise."""


def white_noise(signal: np.ndarray) -> np.ndarray:
    """``rms(Δ⁴s)/√70`` per column of ``signal`` (N, columns), in the signal's unit.

    Parameters
    ----------
    signal : ndarray, shape (N, columns)
        Sampled signal, in any unit (the result is in the same unit).
    """
    d4 = np.diff(np.asarray(signal, dtype=float), n=4, axis=0)
    return np.sqrt(np.mean(d4**2, axis=0) / FOURTH_DIFFERENCE_GAIN)


def noise_levels(signals: dict, resolution: float) -> dict:
    """The noise level ``σ`` of each signal's columns (module docstring).

    Parameters
    ----------
    signals : dict of str to ndarray
        ``q_m`` (rad), ``tau`` (N·m), ``y_aux`` (m/s²), each ``(N, columns)``.
    resolution : float
        Encoder resolution at the joint, rad (0: not quantized).

    Returns
    -------
    dict of str to ndarray
        ``σ`` per column, in each signal's unit, never zero.
    """
    out = {}
    for name, s in signals.items():
        sigma = white_noise(s)
        if name == "q_m":
            sigma = np.maximum(sigma, resolution / math.sqrt(12.0))
        scale = np.maximum(np.std(s, axis=0), 1e-300)
        out[name] = np.maximum(sigma, 1e-9 * scale)
    return out


def encoder_noise_counts(q_m: np.ndarray, resolution: float, counts_per_rad: float) -> float:
    """The encoders' white noise before quantization, RMS counts, from the logged positions.

    Parameters
    ----------
    q_m : ndarray, shape (N, n)
        Encoder positions, rad.
    resolution : float
        Encoder resolution at the joint, rad (0: not quantized).
    counts_per_rad : float
        Counts per joint radian (``counts_per_rev · gear_ratio / 2π``).
    """
    total = float(np.mean(white_noise(q_m) ** 2))
    return math.sqrt(max(total - resolution**2 / 12.0, 0.0)) * counts_per_rad
