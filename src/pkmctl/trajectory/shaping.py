"""Input shaping of the reference (section 7.1 remedies): ZV, ZVD and EI shapers.

A shaper is a short train of impulses ``(A_i, t_i)``, ``Σ A_i = 1``; the shaped motion is
``X(t) = Σ A_i X_b(t − t_i)``, which cancels the residual vibration of a mode of frequency
``f`` (Hz) and damping ratio ``ζ`` (Singer & Seering). With ``K = exp(−ζπ/√(1 − ζ²))`` and the
damped half period ``T_h = 1/(2 f √(1 − ζ²))``:

* ZV:  ``A = [1, K]/(1 + K)``,            ``t = [0, T_h]``;
* ZVD: ``A = [1, 2K, K²]/(1 + K)²``,      ``t = [0, T_h, 2T_h]`` (zero derivative: robust to ±f);
* EI:  ``A = [(1 + V)/4, (1 − V)/2, (1 + V)/4]``, ``t = [0, T_h, 2T_h]``, ``V = 5 %`` tolerated
  vibration (extra-insensitive; written for light damping).

To keep the **cycle time**, the base motion lasts ``T − t_last`` so that the shaped motion ends at
``T``: the shaper costs acceleration, not time.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EI_TOLERANCE", "SHAPERS", "impulses", "residual_fraction"]

SHAPERS = ("none", "zv", "zvd", "ei")
EI_TOLERANCE = 0.05


def impulses(kind: str, f_hz: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes and times (s) of the shaper ``kind`` for a mode at ``f_hz`` with ratio ``zeta``.

    Parameters
    ----------
    kind : {"none", "zv", "zvd", "ei"}
        The shaper (:data:`SHAPERS`).
    f_hz : float
        The mode's natural frequency, Hz.
    zeta : float
        Its damping ratio, ``0 ≤ ζ < 1``.
    """
    if kind == "none":
        return np.array([1.0]), np.array([0.0])
    root = math.sqrt(1.0 - zeta**2)
    K = math.exp(-zeta * math.pi / root)
    half = 1.0 / (2.0 * f_hz * root)
    if kind == "zv":
        return np.array([1.0, K]) / (1 + K), np.array([0.0, half])
    if kind == "zvd":
        return np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2, np.array([0.0, half, 2 * half])
    if kind == "ei":
        V = EI_TOLERANCE
        return np.array([(1 + V) / 4, (1 - V) / 2, (1 + V) / 4]), np.array([0.0, half, 2 * half])
    raise ValueError(f"unknown shaper {kind!r} (known: {', '.join(SHAPERS)})")


def residual_fraction(kind: str, f_design: float, zeta: float, f: np.ndarray) -> np.ndarray:
    """Residual vibration of a shaped impulse relative to an unshaped one, for modes at ``f`` Hz.

    Parameters
    ----------
    kind : {"none", "zv", "zvd", "ei"}
        The shaper (:data:`SHAPERS`).
    f_design : float
        The frequency the shaper is designed for, Hz.
    zeta : float
        The modes' damping ratio, ``0 ≤ ζ < 1``.
    f : array_like
        The modes' natural frequencies, Hz.
    """
    A, t = impulses(kind, f_design, zeta)
    f = np.asarray(f, dtype=float)
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - zeta**2)
    decay = np.exp(zeta * w[:, None] * (t - t[-1]))
    c = (A * decay * np.cos(wd[:, None] * t)).sum(axis=1)
    s = (A * decay * np.sin(wd[:, None] * t)).sum(axis=1)
    return np.hypot(c, s)
