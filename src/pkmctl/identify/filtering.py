"""Steps 1–4 of the IDIM (:mod:`pkmctl.identify.idim`): the trajectory's bandwidth, the joint
derivatives, the torque alignment, and the parallel filtering and decimation of both sides of
``Y = W θ``.

1. **Bandwidth.** ``f_dyn`` is the frequency below which 99 % of the energy of the joint velocity
   (central differences of ``q_m``, Hann window) lies.
2. **Derivatives.** ``q̂ = F_c(q_m)`` with ``F_c`` a Butterworth low-pass of order 4 applied forward
   and backward (zero phase, scipy ``sosfiltfilt``) at ``f_c = 8 f_d`` by default (capped at
   ``0.4 f_s``); ``q̇̂`` and ``q̈̂`` by central differences ``(q_{k+1} − q_{k−1})/2T_s`` and
   ``(q_{k+1} − 2q_k + q_{k−1})/T_s²``. ``F_c`` must leave the motion undistorted over the whole
   band the parallel filter keeps, not only below ``f_dyn``: in closed loop the torque carries the
   controller's response to the encoder noise, tens of hertz wide, with the matching motion, and
   the regressor is nonlinear in ``(q̂, q̇̂)``. Measured on Par2 closed-loop runs (Dual Mode or
   PD, 1 kg payload, Coulomb friction, encoder noise): with ``f_c = f_d`` the inertias come out
   0.6–1.4 % too high, with ``f_c = 2 f_d`` 0.4–0.9 %, with ``f_c = 8 f_d`` within 0.2 %; the
   noise the higher cut-off lets into ``q̈̂`` lies above ``f_d`` and is removed by step 3.
3. **Torque alignment.** The logged torque ``τ_k`` is held by the drives over
   ``[t_k, t_{k+1})`` (zero-order hold), so the torque that produced the central-difference
   acceleration at ``t_k`` is the mean over ``[t_{k−1}, t_{k+1}]``, i.e. the log delayed by half a
   period. The torque is therefore resampled at ``t_k − d T_s`` (linear interpolation) with
   ``d = 0.5`` by default (``torque_delay``; add a current loop's or a computation delay's lag).
   Without it, ``τ_k = τ(t_k + T_s/2)`` reads as ``τ + (T_s/2) τ̇``, whose inertial part
   ``(T_s/2) I_a q⃛ ≈ −(T_s/2) I_a ω² q̇`` lowers the viscous friction by ``I_a ω² T_s/2``
   (measured: 2–5 % on Par2 at 2.5 Hz).
4. **Parallel filtering and decimation.** The torque ``τ`` and every column of ``W(q̂, q̇̂, q̈̂)``
   are filtered by the same zero-phase low-pass ``F_d`` (cut-off ``f_d = 5 f_dyn`` by default:
   the distortion at ``f_dyn`` is then ``(1/5)^8`` for the doubled order-4 filter), then
   one sample in ``k = ⌊f_s / (2 f_d)⌋`` is kept and ``3/f_d`` seconds are discarded at each end
   (filter transients). Filtering both sides of a linear equation identically leaves ``θ``
   unchanged and removes the torque noise and ripple above the model's bandwidth. The decimated
   Nyquist frequency is put at ``f_d`` (rather than at ``f_d/0.8`` as Matlab's ``decimate`` does)
   because the signal lies five times below it: the filtered noise then stays almost white at the
   decimated rate (measured: with the ``0.8`` rule the textbook standard deviations come out about
   30 % too small; the covariance of step 8 allows for what correlation remains).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from pkmctl.errors import IdentificationError
from pkmctl.identify.settings import (
    BANDWIDTH_ENERGY,
    CUTOFF_FACTOR,
    DIFFERENTIATION_FACTOR,
    EDGE_PERIODS,
    MAX_CUTOFF,
    TORQUE_DELAY,
    FilterSettings,
    check_settings,
    named,
)

__all__ = [
    "align_torque", "default_decimation", "filter_settings", "joint_derivatives", "parallel_filter",
    "trajectory_bandwidth"
]


def trajectory_bandwidth(q, Ts: float, energy: float = BANDWIDTH_ENERGY) -> float:
    """Frequency below which ``energy`` of the joint velocities' energy lies, Hz.

    Parameters
    ----------
    q : array_like, shape (N, n)
        Joint positions sampled at ``Ts``, rad.
    Ts : float
        Sampling period, s.
    energy : float
        Fraction of the energy, in (0, 1).

    Returns
    -------
    float
        Bandwidth, Hz.

    Raises
    ------
    IdentificationError
        If the joints do not move.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[0] < 3:
        raise IdentificationError(f"{np.shape(q)[0] if q.ndim else 0} samples are too few to find the "
                                  f"trajectory's bandwidth")
    if not np.all(np.isfinite(q)):
        raise IdentificationError("q_m contains non-finite values")
    v = np.diff(q, axis=0) / Ts
    v = v - v.mean(axis=0)
    window = np.hanning(v.shape[0])[:, None]
    power = np.sum(np.abs(np.fft.rfft(v * window, axis=0)) ** 2, axis=1)
    total = power.sum()
    if not total > 0:
        raise IdentificationError("the joints do not move: no bandwidth, nothing to identify")
    freqs = np.fft.rfftfreq(v.shape[0], Ts)
    return float(freqs[np.searchsorted(np.cumsum(power) / total, energy)])


def default_decimation(Ts: float, decimation_cutoff_hz: float) -> int:
    """``⌊f_s / (2 f_d)⌋`` (at least 1): the decimated Nyquist frequency at ``f_d``.

    Parameters
    ----------
    Ts : float
        Sampling period, s.
    decimation_cutoff_hz : float
        Parallel filter's cut-off ``f_d``, Hz.

    Returns
    -------
    int
    """
    fs = 1.0 / Ts
    return max(1, int(fs / (2.0 * decimation_cutoff_hz)))


def filter_settings(q_m, Ts: float, *, bandwidth_hz: float | None = None,
                    cutoff_factor: float = CUTOFF_FACTOR, cutoff_hz: float | None = None,
                    decimation_cutoff_hz: float | None = None, decimation: int | None = None,
                    order: int = 4, torque_delay: float = TORQUE_DELAY,
                    labels: dict | None = None) -> FilterSettings:
    """Choose the filters from the data (or from what is given).

    Parameters
    ----------
    q_m : array_like, shape (N, n)
        Measured joint positions, rad.
    Ts : float
        Sampling period, s.
    bandwidth_hz : float, optional
        Trajectory bandwidth, Hz; estimated by :func:`trajectory_bandwidth` if omitted.
    cutoff_factor : float
        Parallel-filter cut-off ``f_d`` over the bandwidth (default 5).
    cutoff_hz : float, optional
        Differentiation cut-off ``f_c``, Hz, from ``f_d`` to ``0.4 f_s``; default
        :data:`DIFFERENTIATION_FACTOR` times ``f_d``, capped at ``0.4 f_s``.
    decimation_cutoff_hz : float, optional
        Parallel-filter cut-off ``f_d``, Hz, from the trajectory's bandwidth to ``0.4 f_s``;
        overrides ``cutoff_factor`` (the default ``cutoff_factor × bandwidth`` is capped at ``0.4 f_s``).
    decimation : int, optional
        Decimation factor; default :func:`default_decimation`.
    order : int
        Butterworth order.
    torque_delay : float
        Lag of the applied torque behind the logged one, sampling periods (0 to 10).
    labels : dict, optional
        Names to use for the settings in error messages (e.g. ``{"cutoff_hz": "--cutoff"}``).

    Returns
    -------
    FilterSettings

    Raises
    ------
    IdentificationError
        If a cut-off, the decimation or the delay is not a valid number or out of its range (the
        message names it), or the joints do not move.
    """
    fs = 1.0 / Ts
    cap = MAX_CUTOFF * fs
    check_settings(cutoff_hz=cutoff_hz, decimation_cutoff_hz=decimation_cutoff_hz, decimation=decimation,
                   torque_delay=torque_delay, labels=labels)
    for name, value in (("cutoff_hz", cutoff_hz), ("decimation_cutoff_hz", decimation_cutoff_hz)):
        if value is not None and value > cap:
            raise IdentificationError(f"{named(labels, name)} = {value:g} Hz is above {MAX_CUTOFF:g} × the "
                                      f"sampling rate ({cap:g} Hz)")
    n_samples = np.shape(q_m)[0]
    if bandwidth_hz is None:
        bandwidth_hz = trajectory_bandwidth(q_m, Ts)
    if decimation_cutoff_hz is None:
        decimation_cutoff_hz = min(cutoff_factor * max(bandwidth_hz, fs / n_samples), cap)
    elif decimation_cutoff_hz < bandwidth_hz:
        raise IdentificationError(
            f"{named(labels, 'decimation_cutoff_hz')} = {decimation_cutoff_hz:g} Hz is below the "
            f"trajectory's bandwidth ({bandwidth_hz:.3g} Hz): the parallel filter would remove the motion "
            f"to identify")
    f_d = float(decimation_cutoff_hz)
    if cutoff_hz is None:
        cutoff_hz = min(DIFFERENTIATION_FACTOR * f_d, cap)
    elif cutoff_hz < f_d:
        raise IdentificationError(
            f"{named(labels, 'cutoff_hz')} = {cutoff_hz:g} Hz is below the parallel filter's cut-off "
            f"({f_d:.4g} Hz): the derivatives would lose motion the model is fitted on")
    k = decimation if decimation is not None else default_decimation(Ts, f_d)
    edge = int(math.ceil(EDGE_PERIODS / (f_d * Ts)))
    return FilterSettings(float(Ts), float(cutoff_hz), f_d, int(k), edge, order,
                          math.nan if bandwidth_hz is None else float(bandwidth_hz), float(torque_delay))


def align_torque(tau, delay: float) -> np.ndarray:
    """The logged torque resampled ``delay`` periods earlier, ``τ(t_k − d T_s)`` (linear interpolation).

    Parameters
    ----------
    tau : array_like, shape (N, n)
        Logged torques, N·m.
    delay : float
        Lag of the applied torque behind the log, sampling periods (0.5: zero-order hold).

    Returns
    -------
    ndarray, shape (N, n)
        The first samples repeat the first logged torque (they fall in the discarded edges).
    """
    tau = np.asarray(tau, dtype=float)
    if delay == 0.0:
        return tau
    i, f = int(math.floor(delay)), delay - math.floor(delay)
    pad = np.concatenate([np.repeat(tau[:1], i + 1, axis=0), tau])
    n = tau.shape[0]
    late, later = pad[1:n + 1], pad[:n]              # τ_{k−i}, τ_{k−i−1}
    return (1.0 - f) * late + f * later


@functools.lru_cache(maxsize=64)
def _butterworth(order: int, cutoff_hz: float, Ts: float) -> np.ndarray:
    from scipy import signal
    return signal.butter(order, cutoff_hz, fs=1.0 / Ts, output="sos")


def _lowpass(x: np.ndarray, cutoff_hz: float, Ts: float, order: int) -> np.ndarray:
    from scipy import signal
    return signal.sosfiltfilt(_butterworth(order, cutoff_hz, Ts), x, axis=0)


def joint_derivatives(q_m, Ts: float, cutoff_hz: float, order: int = 4):
    """Zero-phase low-pass of ``q_m`` and its central-difference derivatives.

    Parameters
    ----------
    q_m : array_like, shape (N, n)
        Measured (quantized) joint positions, rad.
    Ts : float
        Sampling period, s.
    cutoff_hz : float
        Butterworth cut-off, Hz.
    order : int
        Butterworth order.

    Returns
    -------
    q, qd, qdd : ndarray, shape (N, n)
        Filtered position (rad), velocity (rad/s), acceleration (rad/s²); the first and last rows of
        the derivatives repeat their neighbours (they fall in the discarded edges).
    """
    q = _lowpass(np.asarray(q_m, dtype=float), cutoff_hz, Ts, order)
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    qd[1:-1] = (q[2:] - q[:-2]) / (2.0 * Ts)
    qdd[1:-1] = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / Ts**2
    for d in (qd, qdd):
        d[0], d[-1] = d[1], d[-2]
    return q, qd, qdd


def parallel_filter(x: np.ndarray, settings: FilterSettings) -> np.ndarray:
    """Zero-phase low-pass along time, edges dropped, one sample in ``settings.decimation`` kept.

    Parameters
    ----------
    x : ndarray, shape (N, ...)
        Signal sampled at ``settings.Ts`` (a torque, or regressor columns).
    settings : FilterSettings
        Parallel-filter cut-off, decimation and edges.

    Returns
    -------
    ndarray, shape (M, ...)
    """
    y = _lowpass(x, settings.decimation_cutoff_hz, settings.Ts, settings.order)
    return y[settings.edge:x.shape[0] - settings.edge:settings.decimation]
