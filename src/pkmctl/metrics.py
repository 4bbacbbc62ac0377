"""The paper's performance metrics (Tables 4 and 6, Figures 18–19; REFERENCE §8).

* error peaks ``[min, max]`` per task axis over the whole run, mm;
* errors around the stop points: in every stop window (the first 50 ms of each dwell), the signed
  error of largest magnitude; for each of the two stop points, the worst over the cycles, mm;
* RMS tracking error per axis, mm; peak ``|τ|`` per joint, N·m;
* torque roughness: RMS of the change of applied torque from one period to the next, per joint,
  N·m — a number for the paper's "more noisy / more oscillating / smoother" control signals;
* velocity-estimation error: peak and RMS of ``|q̇̂ − q̇|``, also as a percentage of the velocity
  amplitude ``max |q̇|`` (the paper's 5 % claim).

* residual vibration at the stop points (section 7): over each dwell, the peak-to-peak and RMS
  of the oscillation (the deviation from the reference less a cubic trend, the slow convergence),
  the settling time of the deviation into a band around its final value, and the dominant
  frequency (Hann-windowed FFT); on the motor encoders
  (``q_m − q_d``, what the paper saw, mrad) and on the true platform position (``X_true − X_d``
  along x, mm); the worst over the dwells.

Task-space errors are ``e_X = X_d − X``, with ``X`` from the DGM of the **measured** joints (what the
paper reports) and, beside it, of the true joints. Axes are x (horizontal) and z (vertical, down).
"""

from __future__ import annotations

import numpy as np

AXES = ("x", "z")


def error_peaks(t: np.ndarray, err: np.ndarray) -> dict[str, list[float]]:
    """``[min, max]`` of each column of ``err`` (m), returned in mm."""
    return {ax: [float(1e3 * err[:, i].min()), float(1e3 * err[:, i].max())]
            for i, ax in enumerate(AXES)}


def signed_extreme(values: np.ndarray) -> float:
    """The entry of largest magnitude, with its sign."""
    return float(values[np.argmax(np.abs(values))])


def stop_point_errors(t: np.ndarray, err: np.ndarray, windows: np.ndarray) -> dict[str, list[float]]:
    """Worst signed error (mm) per axis at each of the two stop points, over all cycles.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    err : ndarray, shape (N, 2)
        Task-space error, m.
    windows : ndarray, shape (2·cycles, 2)
        Stop windows, alternating first and second stop point, s.
    """
    out = {ax: [float("nan"), float("nan")] for ax in AXES}
    for stop in (0, 1):
        inside = np.zeros(t.shape, dtype=bool)
        for a, b in windows[stop::2]:
            inside |= (t >= a) & (t < b)
        if inside.any():
            for i, ax in enumerate(AXES):
                out[ax][stop] = 1e3 * signed_extreme(err[inside, i])
    return out


def rms(err: np.ndarray) -> dict[str, float]:
    """RMS of each axis of ``err`` (m), in mm."""
    return {ax: float(1e3 * np.sqrt(np.mean(err[:, i] ** 2))) for i, ax in enumerate(AXES)}


def velocity_estimation(qdot: np.ndarray, vhat: np.ndarray) -> dict[str, list[float]]:
    """Peak and RMS velocity-estimation error per joint, rad/s and % of ``max |q̇|``."""
    err = vhat - qdot
    amp = np.max(np.abs(qdot), axis=0)
    peak = np.max(np.abs(err), axis=0)
    r = np.sqrt(np.mean(err**2, axis=0))
    safe = np.where(amp > 0, amp, np.inf)
    return {"peak_rad_s": peak.tolist(), "rms_rad_s": r.tolist(),
            "amplitude_rad_s": amp.tolist(), "peak_percent": (100 * peak / safe).tolist(),
            "rms_percent": (100 * r / safe).tolist()}


def _dwell_vibration(t: np.ndarray, dev: np.ndarray, band: float) -> dict[str, float]:
    """Peak-to-peak, RMS, settling time and dominant frequency of one dwell's deviation.

    The oscillation is what is left after removing a cubic trend (the slow convergence of the
    tracking error); the settling time is that of the raw deviation into ``±band`` about its final
    value (the mean of the dwell's last fifth).
    """
    tau = t - t[0]
    oscillation = dev - np.polyval(np.polyfit(tau, dev, 3), tau)
    final = dev[int(0.8 * dev.size):].mean()
    outside = np.flatnonzero(np.abs(dev - final) > band)
    settle = float(tau[outside[-1]] + (t[1] - t[0])) if outside.size else 0.0
    spectrum = np.abs(np.fft.rfft(oscillation * np.hanning(dev.size), n=8192))
    freqs = np.fft.rfftfreq(8192, t[1] - t[0])
    usable = freqs > 5.0
    dominant = float(freqs[usable][np.argmax(spectrum[usable])]) if np.any(spectrum[usable] > 0) else 0.0
    return {"peak_to_peak": float(np.ptp(oscillation)), "rms": float(np.sqrt(np.mean(oscillation**2))),
            "settling_time_s": settle, "dominant_hz": dominant}


def residual_vibration(t: np.ndarray, dev: np.ndarray, dwells: np.ndarray, band: float) -> dict:
    """Worst residual vibration of ``dev`` over the dwell windows (units of ``dev``).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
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
        (of the dwell with the largest peak-to-peak), plus ``band``.
    """
    per = [_dwell_vibration(t[m], dev[m], band) for a, b in dwells
           if (m := (t >= a) & (t < b)).sum() >= 8]
    if not per:
        return {"peak_to_peak": float("nan"), "rms": float("nan"), "settling_time_s": float("nan"),
                "dominant_hz": float("nan"), "band": band}
    worst = max(per, key=lambda d: d["peak_to_peak"])
    return {"peak_to_peak": worst["peak_to_peak"], "rms": max(d["rms"] for d in per),
            "settling_time_s": max(d["settling_time_s"] for d in per),
            "dominant_hz": worst["dominant_hz"], "band": band}


PLATFORM_BAND_MM = 0.1
MOTOR_BAND_MRAD = 0.1


def run_metrics(signals: dict[str, np.ndarray], windows: np.ndarray,
                dwells: np.ndarray | None = None) -> dict:
    """Every metric of one run, as JSON-ready nested dicts.

    Parameters
    ----------
    signals : dict
        A :class:`~pkmctl.run.Run`'s signals (``t``, ``e_X_measured``, ``e_X_true``, ``qdot``,
        ``qdot_hat``, ``tau``, ``q_m``, ``q_d``).
    windows : ndarray
        Stop windows, s.
    dwells : ndarray, optional
        Dwell windows, s: adds the residual-vibration metrics.
    """
    t = signals["t"]
    out = {}
    for label in ("measured", "true"):
        e = signals[f"e_X_{label}"]
        out[label] = {"error_peaks_mm": error_peaks(t, e),
                      "stop_point_errors_mm": stop_point_errors(t, e, windows),
                      "rms_mm": rms(e)}
    out["peak_abs_torque_Nm"] = np.max(np.abs(signals["tau"]), axis=0).tolist()
    out["torque_roughness_Nm"] = np.sqrt(np.mean(np.diff(signals["tau"], axis=0) ** 2, axis=0)).tolist()
    out["velocity_estimation"] = velocity_estimation(signals["qdot"], signals["qdot_hat"])
    if dwells is not None:
        motor = 1e3 * (signals["q_m"] - signals["q_d"])
        out["vibration"] = {
            "platform_x_mm": residual_vibration(t, -1e3 * signals["e_X_true"][:, 0], dwells,
                                                PLATFORM_BAND_MM),
            "motor_mrad": max((residual_vibration(t, motor[:, j], dwells, MOTOR_BAND_MRAD)
                               for j in range(motor.shape[1])), key=lambda d: d["peak_to_peak"]),
        }
    return out
