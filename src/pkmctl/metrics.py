"""The paper's performance metrics (Tables 4 and 6, Figures 18–19; REFERENCE §8).

* error peaks ``[min, max]`` per task axis over the whole run, mm;
* errors around the stop points: in every stop window (the first 50 ms of each dwell), the signed
  error of largest magnitude; for each of the two stop points, the worst over the cycles, mm;
* RMS tracking error per axis, mm; peak ``|τ|`` per joint, N·m;
* torque roughness: RMS of the change of applied torque from one period to the next, per joint,
  N·m — a number for the paper's "more noisy / more oscillating / smoother" control signals;
* velocity-estimation error: peak and RMS of ``|q̇̂ − q̇|``, also as a percentage of the velocity
  amplitude ``max |q̇|`` (the paper's 5 % claim).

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


def run_metrics(signals: dict[str, np.ndarray], windows: np.ndarray) -> dict:
    """Every metric of one run, as JSON-ready nested dicts.

    Parameters
    ----------
    signals : dict
        A :class:`~pkmctl.run.Run`'s signals (``t``, ``e_X_measured``, ``e_X_true``, ``qdot``,
        ``qdot_hat``, ``tau``).
    windows : ndarray
        Stop windows, s.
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
    return out
