"""The logs a calibration fits: each a saved :class:`~pkmctl.run.Run` with its own scenario.

A log is read by the one validated loader (:meth:`pkmctl.run.Run.load`: a truncated or
altered file, NaN samples, a time that does not increase are refused there), then checked for what
output-error calibration needs besides: a sampling without gaps at the scenario's period, the
encoder positions ``q_m`` and the torque ``tau`` (the command sent to the drives), and every log of
one calibration being of the same robot (its kind and its ``[robot]`` section). A run that ended in
a stop (:func:`pkmctl.run.stop_reason`) is refused: its data after the trip are the stop's, not the
trajectory's, and the same rule refuses it to ``identify``. The scenario of each
log (its controller, gains, observer and reference) is the one in its metadata, with the ``--with``
layers laid over it: that is the prior model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pkmctl.errors import CalibrationLogError, PkmctlError

__all__ = ["CalibrationLog", "check_same_robot", "load_calibration_log", "MEASURED_SIGNALS"]

MEASURED_SIGNALS = ("q_m", "tau")
"""Signals every calibration log must hold (encoder positions, rad; torque sent, N·m)."""
ACCELEROMETER = "y_aux"
"""The accelerometer's signal (m/s²), fitted too when the log and the model both have it."""
GAP_TOLERANCE = 1e-3
"""Largest relative deviation of a sample spacing from the period before it counts as a gap."""


@dataclass(frozen=True, eq=False)
class CalibrationLog:
    """One log's measured signals and prior scenario.

    Attributes
    ----------
    path : Path
        The file.
    data : dict
        The prior scenario's plain data (the log's scenario with the ``--with`` layers), validated.
    signals : dict of str to ndarray
        The fitted signals, ``(N, columns)`` each: ``q_m`` (rad), ``tau`` (N·m), ``y_aux`` (m/s²) if
        logged.
    Ts : float
        Sampling period, s.
    n_motors : int
        Motors (joints) of the robot.
    resolution : float
        Encoder resolution at the joint, rad (0 when the log's sensor is not quantized).
    source : str
        ``"simulation"`` or ``"robot"``.
    """

    path: Path
    data: dict
    signals: dict
    Ts: float
    n_motors: int
    resolution: float
    source: str

    @property
    def samples(self) -> int:
        """Samples in the log."""
        return next(iter(self.signals.values())).shape[0]

    @property
    def robot(self) -> tuple:
        """What identifies the robot: its kind and ``[robot]`` section."""
        return (self.data.get("robot", {}).get("kind"), repr(sorted(self.data.get("robot", {}).items())))


def load_calibration_log(path, layers=()) -> CalibrationLog:
    """Read and check one log (module docstring), its scenario with ``layers`` laid over it.

    Parameters
    ----------
    path : str or Path
        ``.npz`` or ``.mcap`` run file.
    layers : sequence of Path
        ``--with`` files.

    Raises
    ------
    PkmctlError
        Naming the file and the problem.
    """
    from pkmctl.run import Run, stop_reason
    from pkmctl.scenario import layer_items, scenario_from_dict, set_keys

    path = Path(path)
    run = Run.load(path, signals=MEASURED_SIGNALS, purpose="to calibrate from", scenario=True)
    stopped = stop_reason(run.meta)
    if stopped:
        raise CalibrationLogError(f"{path}: {stopped}: its data end in a stop, not in the trajectory; "
                                  "calibrate from a run that completed")
    data = dict(run.meta["scenario"])
    for layer in layers:
        data, _ = set_keys(data, layer_items(Path(layer)))
    try:
        scenario = scenario_from_dict(data)
    except PkmctlError as err:
        raise CalibrationLogError(f"{path}: its scenario with the --with layers is invalid: {err}") from None
    Ts = float(scenario.simulation.Ts)
    _check_sampling(path, np.asarray(run["t"], dtype=float), Ts)
    signals = {name: _columns(run[name]) for name in MEASURED_SIGNALS}
    if ACCELEROMETER in run.signals and scenario.sensor.accelerometer:
        signals[ACCELEROMETER] = _columns(run[ACCELEROMETER])
    n = signals["q_m"].shape[1]
    delta = run.meta.get("encoder_resolution_rad")
    resolution = float(delta) if isinstance(delta, int | float) else 0.0
    return CalibrationLog(
        path, scenario.to_dict(), signals, Ts, n, resolution, str(run.meta.get("source", "simulation"))
    )


def _columns(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a


def _check_sampling(path: Path, t: np.ndarray, Ts: float) -> None:
    """Refuse a log whose samples are not one period apart (a gap, a repeated or a dropped sample)."""
    step = np.diff(t)
    bad = np.flatnonzero(np.abs(step - Ts) > GAP_TOLERANCE * Ts)
    if bad.size:
        k = int(bad[0])
        raise CalibrationLogError(
            f"{path}: a gap in the samples at t = {t[k]:.6g} s (the next sample "
            f"{step[k]:.6g} s later, the period is {Ts:g} s); output-error "
            "calibration needs every period"
        )
    if t.size < 20:
        raise CalibrationLogError(f"{path}: only {t.size} samples, too few to calibrate from")


def check_same_robot(logs: list[CalibrationLog], other: CalibrationLog | None = None) -> None:
    """Refuse logs of different robots (kind or ``[robot]`` section), or of different periods.

    Parameters
    ----------
    logs : list of CalibrationLog
        The calibration logs.
    other : CalibrationLog, optional
        A validation log, which must be of the same robot.
    """
    first = logs[0]
    for log in [*logs[1:], *([other] if other else [])]:
        if log.robot != first.robot:
            kind, first_kind = log.robot[0], first.robot[0]
            what = (
                f"robot {kind!r}, the first log's {first_kind!r}"
                if kind != first_kind
                else "a [robot] section different from the first log's"
            )
            raise CalibrationLogError(
                f"{log.path} is a log of another robot ({what}): one calibration is of one robot"
            )
        if log.Ts != first.Ts:
            raise CalibrationLogError(
                f"{log.path} is sampled at Ts = {log.Ts:g} s, the first log at {first.Ts:g} s"
            )
