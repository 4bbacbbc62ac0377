"""The paper's performance metrics (Tables 4 and 6, Figures 18–19), and the oscillation in the dwells.

* error peaks ``[min, max]`` per task axis over the whole run, mm;
* errors around the stop points: in every stop window (the first 50 ms of each dwell), the signed
  error of largest magnitude; for each of the two stop points, the worst over the cycles, mm;
* RMS tracking error per axis, mm; peak ``|τ|`` per joint, N·m;
* torque roughness: RMS of the change of applied torque from one period to the next, per joint,
  N·m — a number for the paper's "more noisy / more oscillating / smoother" control signals;
* torque saturation: the fraction of the periods whose command exceeded the limit, and the
  largest command, per joint;
* velocity-estimation error: peak and RMS of ``|q̇̂ − q̇|``, also as a percentage of the velocity
  amplitude ``max |q̇|`` (the paper's 5 % claim);
* residual oscillation at the stop points (section 7): over each dwell, the peak-to-peak and RMS
  of the oscillation (the deviation from the reference less a cubic trend, the slow convergence),
  the settling time of the deviation into a band around its final value, and the dominant
  frequency (Hann-windowed spectrum, peak interpolated); on the motor encoders (``q_m − q_d``,
  what the paper saw, mrad) and on the true platform position (``X_true − X_d`` along the first
  axis, mm); the worst over the dwells. On the flexible plant it is the **structural vibration**;
  on the rigid plant, which has no elastic mode, it is the **closed-loop ringing** of the control
  loop; ``cause`` says which.

Task-space errors are ``e_X = X_d − X``, with ``X`` from the DGM of the **measured** joints (what the
paper reports) and, beside it, of the true joints. Every metric costs time linear in the run's
length (windows are index ranges found by bisection on the sorted times). A metric that is not
defined (an empty window, a zero velocity amplitude) is ``None``, never NaN.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from pkmctl.compiler import kernel

__all__ = [
    "MOTOR_BAND_MRAD", "PLATFORM_BAND_MM", "columns", "dominant_frequency", "error_peaks",
    "residual_oscillation", "rms", "run_metrics", "saturation", "stop_point_errors", "velocity_estimation",
    "window_slices"
]

PLATFORM_BAND_MM = 0.1
"""Settling band of the platform's residual oscillation, mm."""
MOTOR_BAND_MRAD = 0.1
"""Settling band of the motors' residual oscillation, mrad."""


def window_slices(t: np.ndarray, windows: np.ndarray) -> list[slice]:
    """Index ranges of the samples with ``a ≤ t < b`` for each window ``(a, b)`` (``t`` sorted).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s (increasing).
    windows : array_like, shape (M, 2)
        Windows ``(a, b)``, s.
    """
    lo, hi = _window_bounds(t, windows)
    return [slice(int(a), int(b)) for a, b in zip(lo.tolist(), hi.tolist(), strict=True)]


@kernel
def _columns(a):
    """Per column of ``a`` (N ≥ 1 rows), in one pass: rows ``[min, max, max |·|, RMS]``."""
    N, m = a.shape
    out = np.empty((4, m))
    for j in range(m):
        lo = hi = a[0, j]
        peak, s = abs(lo), 0.0
        for k in range(N):
            v = a[k, j]
            lo, hi, peak = min(lo, v), max(hi, v), max(peak, abs(v))
            s += v * v
        out[0, j], out[1, j], out[2, j], out[3, j] = lo, hi, peak, math.sqrt(s / N)
        if math.isnan(s):  # a NaN sample: NaN, as numpy's reductions give (min and max skip it)
            out[0, j] = out[1, j] = out[2, j] = np.nan
    return out


@kernel
def _torque_columns(a):
    """Per column of ``a`` (N ≥ 1 rows): ``max |·|`` and the RMS of the differences of consecutive
    rows (as :func:`_columns` of ``np.diff(a, axis=0)``: the same operations in the same order)."""
    N, m = a.shape
    peak, rough = np.empty(m), np.zeros(m)
    for j in range(m):
        p, s, nan = abs(a[0, j]), 0.0, False
        for k in range(N):
            v = a[k, j]
            p = max(p, abs(v))
            nan = nan or math.isnan(v)
        for k in range(N - 1):
            d = a[k + 1, j] - a[k, j]
            s += d * d
        peak[j] = np.nan if nan else p  # a NaN sample: NaN, as :func:`_columns` gives
        rough[j] = math.sqrt(s / (N - 1)) if N > 1 else np.nan
    return peak, rough


@kernel
def _fraction_above(a, limit):
    """Per column of ``a`` (N ≥ 1 rows): the fraction of the rows with ``|a| > limit`` (per column),
    and ``max |a|`` (NaN with a NaN sample, as :func:`_columns`)."""
    N, m = a.shape
    out, peak = np.zeros(m), np.empty(m)
    for j in range(m):
        p, nan = abs(a[0, j]), False
        for k in range(N):
            v = a[k, j]
            if abs(v) > limit[j]:
                out[j] += 1.0
            p = max(p, abs(v))
            nan = nan or math.isnan(v)
        out[j] /= N
        peak[j] = np.nan if nan else p
    return out, peak


@kernel
def _velocity_columns(qdot, vhat):
    """Per column: ``max |q̂̇ − q̇|``, its RMS and ``max |q̇|`` (N ≥ 1 rows; NaN with a NaN sample,
    as :func:`_columns` of ``vhat − qdot`` and of ``qdot``: the same operations in the same order)."""
    N, m = qdot.shape
    peak, rms_, amp = np.empty(m), np.empty(m), np.empty(m)
    for j in range(m):
        e0 = vhat[0, j] - qdot[0, j]
        p, s, a, sa = abs(e0), 0.0, abs(qdot[0, j]), 0.0
        for k in range(N):
            e = vhat[k, j] - qdot[k, j]
            p, s = max(p, abs(e)), s + e * e
            v = qdot[k, j]
            a, sa = max(a, abs(v)), sa + v * v
        peak[j] = np.nan if math.isnan(s) else p
        rms_[j] = math.sqrt(s / N)
        amp[j] = np.nan if math.isnan(sa) else a
    return peak, rms_, amp


def columns(a: np.ndarray) -> np.ndarray:
    """Per column of ``a`` (shape (N, m), N ≥ 1): rows min, max, max |·|, RMS (units of ``a``).

    One compiled pass over the samples (the metrics cost time linear in the run, with a small
    constant: numpy's column reductions on a run's few columns cost tens of µs each).

    Parameters
    ----------
    a : ndarray, shape (N, m) or (N,)
        Samples in rows.

    Returns
    -------
    ndarray, shape (4, m)
    """
    a = np.asarray(a, dtype=float)
    if a.shape[0] == 0:
        raise ValueError("no samples")
    return _columns(a.reshape(a.shape[0], -1))


def error_peaks(err: np.ndarray, axes: tuple[str, ...]) -> dict[str, list[float]]:
    """``[min, max]`` of each column of ``err`` (m), returned in mm.

    Parameters
    ----------
    err : ndarray, shape (N, m)
        Task-space error, m.
    axes : tuple of str
        Names of the task axes, one per column of ``err``.
    """
    return _peaks_of(columns(err), axes)


def _peaks_of(c: np.ndarray, axes) -> dict[str, list[float]]:
    return {ax: [float(1e3 * c[0, i]), float(1e3 * c[1, i])] for i, ax in enumerate(axes)}


def stop_point_errors(t: np.ndarray, err: np.ndarray, windows: np.ndarray,
                      axes: tuple[str, ...]) -> dict[str, list]:
    """Worst signed error (mm) per axis at each of the two stop points, over all cycles.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s (increasing).
    err : ndarray, shape (N, m)
        Task-space error, m.
    windows : ndarray, shape (2·cycles, 2)
        Stop windows, alternating first and second stop point, s.
    axes : tuple of str
        Names of the task axes, one per column of ``err``.

    Returns
    -------
    dict
        Per axis ``[first stop, second stop]`` in mm; None for a stop with no sample in its windows.
    """
    return _stop_point_errors(err, _window_bounds(t, windows), axes)


def _window_bounds(t: np.ndarray, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the first sample index of each window ``(a, b)`` with ``t ≥ a``, and with ``t ≥ b``."""
    windows = np.asarray(windows, dtype=float).reshape(-1, 2)
    return np.searchsorted(t, windows[:, 0], side="left"), np.searchsorted(t, windows[:, 1], side="left")


def _stop_point_errors(err: np.ndarray, bounds: tuple[np.ndarray, np.ndarray], axes) -> dict[str, list]:
    """:func:`stop_point_errors` on the windows' sample bounds (:func:`_window_bounds`)."""
    extreme, samples = _stop_extremes(np.asarray(err, dtype=float), *bounds)
    return {ax: [float(1e3 * extreme[stop, i]) if samples[stop] else None for stop in (0, 1)]
            for i, ax in enumerate(axes)}


@kernel
def _stop_extremes(err, lo, hi):
    """Kernel of :func:`stop_point_errors`: per stop point (windows alternate) and column, the signed
    error of largest magnitude over the rows ``lo[w] ≤ k < hi[w]`` (the first of equals, as
    ``values[argmax |values|]``), and how many rows each stop point had."""
    m = err.shape[1]
    extreme, largest = np.zeros((2, m)), np.full((2, m), -1.0)
    samples = np.zeros(2, dtype=np.int64)
    for w in range(lo.shape[0]):
        stop = w % 2
        samples[stop] += max(hi[w] - lo[w], 0)
        for k in range(lo[w], hi[w]):
            for i in range(m):
                v = err[k, i]
                if abs(v) > largest[stop, i] or (math.isnan(v) and not math.isnan(extreme[stop, i])):
                    largest[stop, i], extreme[stop, i] = np.inf if math.isnan(v) else abs(v), v
    return extreme, samples


def rms(err: np.ndarray, axes: tuple[str, ...]) -> dict[str, float]:
    """RMS of each axis of ``err`` (m), in mm.

    Parameters
    ----------
    err : ndarray, shape (N, m)
        Task-space error, m.
    axes : tuple of str
        Names of the task axes, one per column of ``err``.
    """
    return _rms_of(columns(err), axes)


def _rms_of(c: np.ndarray, axes) -> dict[str, float]:
    return {ax: float(1e3 * c[3, i]) for i, ax in enumerate(axes)}


def _percent(value: np.ndarray, amplitude: np.ndarray) -> list:
    return [float(100 * v / a) if a > 0 else None for v, a in zip(value, amplitude, strict=True)]


def velocity_estimation(qdot: np.ndarray, vhat: np.ndarray) -> dict[str, list]:
    """Peak and RMS velocity-estimation error per joint, rad/s and % of ``max |q̇|``.

    Parameters
    ----------
    qdot : ndarray, shape (N, n)
        True joint velocity, rad/s.
    vhat : ndarray, shape (N, n)
        Its estimate ``q̇̂``, rad/s (same shape).

    Raises
    ------
    ValueError
        If the shapes differ or there is no sample.
    """
    qdot, vhat = np.asarray(qdot, dtype=float), np.asarray(vhat, dtype=float)
    if qdot.shape != vhat.shape:
        raise ValueError(f"q̇ and its estimate differ in shape: {qdot.shape} and {vhat.shape}")
    if qdot.shape[0] == 0:
        raise ValueError("no samples")
    peak, r, amp = _velocity_columns(qdot.reshape(qdot.shape[0], -1), vhat.reshape(vhat.shape[0], -1))
    return {"peak_rad_s": peak.tolist(), "rms_rad_s": r.tolist(), "amplitude_rad_s": amp.tolist(),
            "peak_percent": _percent(peak, amp), "rms_percent": _percent(r, amp)}


def saturation(tau_cmd: np.ndarray, tau_max: np.ndarray) -> dict[str, list]:
    """Fraction of the periods whose command exceeded ``±tau_max``, and the largest command, per joint.

    Parameters
    ----------
    tau_cmd : ndarray, shape (N, n)
        Commanded torque (before saturation), N·m.
    tau_max : float or ndarray, shape (n,)
        Torque limit per joint (a scalar: the same for every joint), N·m.
    """
    tau_cmd = np.asarray(tau_cmd, dtype=float)
    if tau_cmd.shape[0] == 0:
        raise ValueError("no samples")
    limit = np.ascontiguousarray(np.broadcast_to(tau_max, tau_cmd.shape[1:]), dtype=float)
    fraction, peak = _fraction_above(tau_cmd, limit)
    return {"fraction": fraction.tolist(), "peak_command_Nm": peak.tolist(), "limit_Nm": limit.tolist()}


def dominant_frequency(x: np.ndarray, Ts: float, fmin: float = 5.0) -> float | None:
    """Frequency (Hz) of the largest peak of the Hann-windowed spectrum of ``x`` above ``fmin``.

    The spectrum is zero-padded to at least 1024 points and the peak interpolated by a parabola
    through the log magnitudes of its three bins, so a clean tone is found to a small fraction of
    a bin. None when ``x`` carries no oscillation.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Uniformly sampled signal (any unit).
    Ts : float
        Sampling period, s.
    fmin : float
        Lowest frequency considered, Hz (excludes the slow trend).
    """
    n = max(1024, 1 << int(np.ceil(np.log2(4 * x.size))))
    window, freqs = _spectrum_grid(x.size, n, Ts)
    first = int(np.searchsorted(freqs, fmin, side="right"))  # the first bin above fmin
    if freqs.size - first < 3:
        return None
    spectrum = np.abs(np.fft.rfft(x * window, n=n))
    k = first + int(np.argmax(spectrum[first:]))
    if not spectrum[k] > 0:
        return None
    if 0 < k < spectrum.size - 1 and spectrum[k - 1] > 0 and spectrum[k + 1] > 0:
        a, b, c = math.log(spectrum[k - 1]), math.log(spectrum[k]), math.log(spectrum[k + 1])
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c != 0 else 0.0
        return float((k + shift) * (freqs[1] - freqs[0]))
    return float(freqs[k])


@functools.lru_cache(maxsize=16)
def _spectrum_grid(samples: int, n: int, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The Hann window of ``samples`` points and the frequencies (Hz) of an ``n``-point real FFT,
    read-only (every dwell of a run, and of a sweep's runs, has the same)."""
    window, freqs = np.hanning(samples), np.fft.rfftfreq(n, Ts)
    window.flags.writeable = freqs.flags.writeable = False
    return window, freqs


@functools.lru_cache(maxsize=16)
def _cubic_fit(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """``(V, V⁺)`` for the cubic Vandermonde matrix ``V`` of ``samples`` equally spaced times, shapes
    (samples, 4) and (4, samples), read-only: ``x − (x V⁺ᵀ) Vᵀ`` is what a least-squares cubic does
    not explain in a row ``x`` of samples, in time and memory linear in ``samples``."""
    tau = np.linspace(0.0, 1.0, samples)  # the fit is invariant to the time unit
    V = np.vander(tau, 4)
    pinv = np.linalg.pinv(V)
    V.flags.writeable = pinv.flags.writeable = False
    return V, pinv


def _dwell_oscillations(dev: np.ndarray, Ts: float, band: float) -> dict:
    """Peak-to-peak, RMS and settling time of each row of ``dev`` (one dwell per row, equal lengths),
    and each row's oscillation.

    The oscillation is what is left after removing a cubic trend (the slow convergence of the
    tracking error), by least squares; the settling time is that of the raw deviation into
    ``±band`` about its final value (the mean of the dwell's last fifth).
    """
    V, pinv = _cubic_fit(dev.shape[1])
    oscillation = np.empty(dev.shape)
    stats = _oscillations(np.ascontiguousarray(dev, dtype=float), V, pinv, np.full(dev.shape[0], float(band)),
                          oscillation)
    return {"peak_to_peak": stats[0], "rms": stats[1], "settling_time_s": stats[2] * Ts,
            "oscillation": oscillation}


@kernel
def _oscillations(dev, V, pinv, band, oscillation):
    """Kernel of :func:`_dwell_oscillations`: rows ``[peak-to-peak, RMS, settling periods]`` per dwell
    (a row of ``dev``, settling into ``±band[row]``); the oscillation (``dev`` less its least-squares
    cubic ``V (V⁺ dev)``) into ``oscillation``."""
    rows, L = dev.shape
    out = np.zeros((3, rows))
    tail = int(0.8 * L)
    for r in range(rows):
        c = np.zeros(4)
        for i in range(4):
            for k in range(L):
                c[i] += pinv[i, k] * dev[r, k]
        lo, hi, s, final = np.inf, -np.inf, 0.0, 0.0
        for k in range(L):
            v = dev[r, k] - (V[k, 0] * c[0] + V[k, 1] * c[1] + V[k, 2] * c[2] + V[k, 3] * c[3])
            oscillation[r, k] = v
            lo, hi, s = min(lo, v), max(hi, v), s + v * v
        if math.isnan(s):  # a NaN sample: NaN, not skipped by min and max
            lo = hi = np.nan
        for k in range(tail, L):
            final += dev[r, k]
        final /= L - tail
        last = -1
        for k in range(L - 1, -1, -1):
            if abs(dev[r, k] - final) > band[r]:
                last = k
                break
        out[0, r], out[1, r], out[2, r] = hi - lo, math.sqrt(s / L), last + 1
    return out


def residual_oscillation(t: np.ndarray, dev: np.ndarray, dwells: np.ndarray, band: float) -> dict:
    """Worst residual oscillation of ``dev`` over the dwell windows (units of ``dev``).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s (increasing, uniform).
    dev : ndarray, shape (N,)
        Deviation from the reference (mm or mrad).
    dwells : ndarray, shape (M, 2)
        Dwell windows, s.
    band : float
        Settling band, units of ``dev``.

    Returns
    -------
    dict
        ``peak_to_peak``, ``rms``, ``settling_time_s`` (worst over the dwells) and ``dominant_hz``
        (of the dwell with the largest peak-to-peak), plus ``band``; None values when no dwell has
        at least 8 samples.
    """
    out, worst, Ts = _residual(t, dev, dwells, band)
    return _with_frequency(out, worst, Ts)


def _residual(t: np.ndarray, dev: np.ndarray, dwells: np.ndarray, band: float, slices=None):
    """:func:`residual_oscillation` but its ``dominant_hz``; with the worst dwell's oscillation (or
    None) and the period, for :func:`_with_frequency` (the spectrum is the costly part: a run computes
    it for its worst motor only). ``slices``: the dwells' :func:`window_slices`, if known."""
    return _residuals(t, [dev], [band], dwells, slices)[0]


def _residuals(t: np.ndarray, devs: list, bands: list, dwells: np.ndarray, slices=None) -> list:
    """:func:`_residual` of each signal of ``devs`` (shape (N,) each) with its band, in one compiled
    call per dwell length (a run's signals share their dwells)."""
    by_length: dict[int, list] = {}
    for s in window_slices(t, dwells) if slices is None else slices:
        if s.stop - s.start >= 8:
            by_length.setdefault(s.stop - s.start, []).append(s)
    if not by_length:
        return [({"peak_to_peak": None, "rms": None, "settling_time_s": None, "dominant_hz": None,
                  "band": band}, None, 0.0) for band in bands]
    Ts = float(t[1] - t[0])
    groups = []
    for length, windows in by_length.items():
        rows = np.stack([dev[w] for dev in devs for w in windows]).astype(float, copy=False)
        V, pinv = _cubic_fit(length)
        oscillation = np.empty(rows.shape)
        band = np.repeat(np.asarray(bands, dtype=float), len(windows))
        stats = _oscillations(rows, V, pinv, band, oscillation)
        groups.append((len(windows), stats, oscillation))
    out = []
    for i, band in enumerate(bands):
        own = [{"peak_to_peak": st[0, i * d:(i + 1) * d], "rms": st[1, i * d:(i + 1) * d],
                "settling_time_s": st[2, i * d:(i + 1) * d] * Ts, "oscillation": osc[i * d:(i + 1) * d]}
               for d, st, osc in groups]
        worst = max(((g, int(np.argmax(g["peak_to_peak"]))) for g in own),
                    key=lambda gk: gk[0]["peak_to_peak"][gk[1]])
        g, k = worst
        out.append(({"peak_to_peak": float(g["peak_to_peak"][k]),
                     "rms": float(max(x["rms"].max() for x in own)),
                     "settling_time_s": float(max(x["settling_time_s"].max() for x in own)),
                     "dominant_hz": None, "band": band}, g["oscillation"][k], Ts))
    return out


def _with_frequency(out: dict, worst: np.ndarray | None, Ts: float) -> dict:
    if worst is not None:
        out["dominant_hz"] = dominant_frequency(worst, Ts)
    return out


def run_metrics(signals: dict[str, np.ndarray], windows: np.ndarray, dwells: np.ndarray | None = None,
                tau_max: np.ndarray | None = None, flexible: bool = False, *, axes: tuple[str, ...]) -> dict:
    """Every metric of one run, as JSON-ready nested dicts.

    Parameters
    ----------
    signals : dict
        A :class:`~pkmctl.run.Run`'s signals (``t``, ``e_X_measured``, ``e_X_true``, ``qdot``,
        ``qdot_hat``, ``tau``, ``tau_cmd``, ``q_m``, ``q_d``).
    windows : ndarray
        Stop windows, s.
    dwells : ndarray, optional
        Dwell windows, s: adds the residual oscillation.
    tau_max : ndarray, optional
        Torque limit per joint, N·m: adds the saturation metrics.
    flexible : bool
        Whether the plant has elastic modes (names the residual oscillation's cause).
    axes : tuple of str
        Names of the task axes.
    """
    t = signals["t"]
    out = {}
    stops = _window_bounds(t, windows)
    for label in ("measured", "true"):
        if f"e_X_{label}" not in signals:  # a robot's log has no ground truth
            continue
        e = signals[f"e_X_{label}"]
        c = columns(e)
        out[label] = {"error_peaks_mm": _peaks_of(c, axes),
                      "stop_point_errors_mm": _stop_point_errors(e, stops, axes),
                      "rms_mm": _rms_of(c, axes)}
    tau = signals["tau"]
    peak, rough = _torque_columns(np.asarray(tau, dtype=float).reshape(tau.shape[0], -1))
    out["peak_abs_torque_Nm"] = peak.tolist()
    out["torque_roughness_Nm"] = rough.tolist() if tau.shape[0] > 1 else [None] * tau.shape[1]
    if tau_max is not None:
        out["saturation"] = saturation(signals["tau_cmd"], tau_max)
    if "qdot" in signals:
        out["velocity_estimation"] = velocity_estimation(signals["qdot"], signals["qdot_hat"])
    if dwells is not None:
        motor = 1e3 * (signals["q_m"] - signals["q_d"])
        devs, bands = [motor[:, j] for j in range(motor.shape[1])], [MOTOR_BAND_MRAD] * motor.shape[1]
        if "e_X_true" in signals:
            devs.append(-1e3 * signals["e_X_true"][:, 0])
            bands.append(PLATFORM_BAND_MM)
        residuals = _residuals(t, devs, bands, dwells)
        motors = residuals[:motor.shape[1]]
        out["residual_oscillation"] = {
            "cause": "structural vibration" if flexible else "closed-loop ringing",
            "motor_mrad": _with_frequency(*max(motors, key=lambda m: m[0]["peak_to_peak"] or 0.0)),
        }
        if "e_X_true" in signals:
            out["residual_oscillation"][f"platform_{axes[0]}_mm"] = _with_frequency(*residuals[-1])
    return out
