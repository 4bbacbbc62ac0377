"""The loop's auxiliary channels: commands beyond the joint torques, measurements beyond the encoders.

A plant may take ``p`` auxiliary commands after its ``n`` joint torques (the piezo amplifiers'
input voltages, :mod:`pkmctl.plant.piezo`) and sense ``a`` auxiliary measurements after its
encoder-side positions and rates (the platform accelerometer, :mod:`pkmctl.plant.accelerometer`):
its input vector is ``[τ (n), v (p)]`` and its sensed vector ``[q_enc (n), q̇_enc (n), y (a)]``.
With ``p = a = 0`` (every plant of the paper's runs) the vectors are exactly the torques and the
encoder side, so nothing changes for them.

The closed loop reads each auxiliary measurement as a real sensor gives it (:func:`read_aux`): the
plant's value plus white Gaussian noise, clipped to the sensor's range. The noise comes from a
xorshift64* generator (Marsaglia 2003, J. Stat. Softw. 8(14); Vigna 2016, ACM TOMS 42(4)) whose
64-bit state lives in this packed vector as two exact 32-bit halves, seeded per run by splitmix64
(Steele, Lea & Flood 2014): a run's noise is its own, independent of the encoder's generator, of the
thread that runs it and of the other runs of a batch; Gaussian deviates by Box–Muller.

Layout (:class:`AuxPacked`): ``[STAGE, N_CMD, N_MEAS, RNG_HI, RNG_LO | noise std (a) | range (a)]``;
``STAGE`` is 1 when the scenario's vibration-control stage runs in the period.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit, types

from pkmctl.compiler import kernel

__all__ = [
    "AuxPacked", "NO_AUX", "aux_channels", "draw_gaussians", "gaussian", "read_aux", "splitmix64", "uniform"
]

_MASK32 = (1 << 32) - 1


class AuxPacked(IntEnum):
    """Header of the auxiliary-channel vector; then the noise std (a entries), then the ranges (a)."""

    STAGE = 0
    N_CMD = 1
    N_MEAS = 2
    RNG_HI = 3
    RNG_LO = 4
    CHANNELS = 5


_X = AuxPacked


def splitmix64(seed: int) -> int:
    """The splitmix64 hash of ``seed`` (a non-zero 64-bit generator state).

    Parameters
    ----------
    seed : int
        The seed (taken modulo 2⁶⁴).
    """
    z = (int(seed) + 0x9E3779B97F4A7C15) & ((1 << 64) - 1)
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & ((1 << 64) - 1)
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & ((1 << 64) - 1)
    z ^= z >> 31
    return z or 0x2545F4914F6CDD1D


def aux_channels(n_cmd: int = 0, noise_std=(), ranges=(), seed: int = 0, stage: bool = False) -> np.ndarray:
    """The packed auxiliary-channel vector (:class:`AuxPacked`).

    Parameters
    ----------
    n_cmd : int
        Auxiliary commands the plant takes after the torques.
    noise_std : sequence of float
        Noise standard deviation of each auxiliary measurement, in its unit (m/s²).
    ranges : sequence of float
        Range of each measurement, ± its unit.
    seed : int
        Seed of the measurement noise.
    stage : bool
        Whether the vibration-control stage runs.
    """
    noise, rng = np.asarray(noise_std, dtype=float), np.asarray(ranges, dtype=float)
    if noise.shape != rng.shape:
        raise ValueError("one noise level and one range per auxiliary measurement")
    state = splitmix64(seed + 0x5EED)
    head = np.zeros(int(_X.CHANNELS))  # the header's fields; CHANNELS is where the channels start
    head[_X.STAGE], head[_X.N_CMD], head[_X.N_MEAS] = float(stage), n_cmd, noise.size
    head[_X.RNG_HI], head[_X.RNG_LO] = float(state >> 32), float(state & _MASK32)
    return np.concatenate([head, noise, rng])


NO_AUX = aux_channels()
"""The vector of a loop without auxiliary channels (read-only template: copy it per run)."""

_U64 = types.uint64


@njit(inline="always")
def _next_u64(aux):
    """Advance the xorshift64* state held in ``aux`` and return its next 64-bit output."""
    s = (np.uint64(int(aux[_X.RNG_HI])) << np.uint64(32)) | np.uint64(int(aux[_X.RNG_LO]))
    s ^= s >> np.uint64(12)
    s ^= s << np.uint64(25)
    s ^= s >> np.uint64(27)
    aux[_X.RNG_HI] = float(s >> np.uint64(32))
    aux[_X.RNG_LO] = float(s & np.uint64(0xFFFFFFFF))
    return s * np.uint64(2685821657736338717)


@njit(inline="always")
def uniform(aux):
    """A uniform deviate in (0, 1) from the generator in ``aux`` (53 bits).

    Parameters
    ----------
    aux : ndarray of float64
        The auxiliary-channel vector (:class:`AuxPacked`); its generator state is advanced.
    """
    return (float(_next_u64(aux) >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(inline="always")
def gaussian(aux):
    """A standard normal deviate from the generator in ``aux`` (Box–Muller, cosine branch).

    Parameters
    ----------
    aux : ndarray of float64
        The auxiliary-channel vector (:class:`AuxPacked`); its generator state is advanced twice.
    """
    u1 = uniform(aux)
    u2 = uniform(aux)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@njit(inline="always")
def read_aux(aux, j, value):
    """Reading of auxiliary measurement ``j`` of true value ``value``: noise, then the range's clip.

    Parameters
    ----------
    aux : ndarray of float64
        The auxiliary-channel vector (:class:`AuxPacked`): the measurement's noise std and range.
    j : int
        The measurement (0 to a − 1).
    value : float
        Its true value, in its unit (m/s² for the accelerometer).
    """
    a = int(aux[_X.N_MEAS])
    std = aux[_X.CHANNELS + j]
    if std > 0.0:
        value += std * gaussian(aux)
    r = aux[_X.CHANNELS + a + j]
    return min(max(value, -r), r)


@kernel
def draw_gaussians(aux, out):
    """Fill ``out`` with standard normal deviates from the generator in ``aux`` (tests, experiments).

    Parameters
    ----------
    aux : ndarray of float64
        The auxiliary-channel vector (:class:`AuxPacked`); its generator state is advanced.
    out : ndarray of float64, 1-D
        Filled with the deviates.
    """
    for i in range(out.shape[0]):
        out[i] = gaussian(aux)
