"""A sampled reference in task and joint space, as the closed loop reads it.

Rows as :data:`pkmctl.kernels.REFERENCE_ROW` says.

Every kind of trajectory (:data:`pkmctl.trajectory.TRAJECTORIES`) samples itself into a
:class:`Reference`; :func:`check_reachable` is the one check of reachability and conditioning
they all apply before anything is simulated.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from pkmctl.errors import KinematicsError, ScenarioError

__all__ = ["MIN_MOTION_PERIODS", "Reference", "check_duration", "check_reachable", "point_text"]

MIN_MOTION_PERIODS = 4
"""A motion must last at least this many sampling periods."""


@dataclass(frozen=True)
class Reference:
    """A sampled reference in task and joint space.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times ``t_k = k·T_s``, s.
    X, Xd, Xdd : ndarray, shape (N, m)
        Cartesian position, velocity, acceleration, m, m/s, m/s².
    q, qd, qdd : ndarray, shape (N, n)
        Joint position, velocity, acceleration, rad, rad/s, rad/s².
    stop_windows : ndarray, shape (M, 2)
        Stop-point windows, s (none for a trajectory without stops).
    dwell_windows : ndarray, shape (M, 2)
        The dwells at the stop points, s: where the residual oscillation is measured.
    cycle_time : float
        Duration of one cycle of the reference, s.
    peak_g_requested : float
        Requested peak acceleration, G (the sampled peak for a trajectory without a request).
    peak_g_sampled : float
        Largest ``‖Ẍ_d‖`` over the samples, G (≤ the analytic peak by sampling).
    peak_g_analytic : float
        Peak of the continuous profile, G (equals the requested value).
    max_condition : float
        Largest cond(J_m) over the samples.
    """

    t: np.ndarray
    X: np.ndarray
    Xd: np.ndarray
    Xdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    stop_windows: np.ndarray
    dwell_windows: np.ndarray
    cycle_time: float
    peak_g_requested: float
    peak_g_sampled: float
    peak_g_analytic: float
    max_condition: float

    def head(self, periods: int) -> Reference:
        """The first ``periods`` samples (a run the supervisor stopped early); itself if all; beyond the
        end, the last sample held at rest (a robot's stop that outlasted the reference).

        Parameters
        ----------
        periods : int
            How many samples.
        """
        N = self.t.size
        if periods == N:
            return self
        if periods < N:
            cut = {name: getattr(self, name)[:periods] for name in ("t", "X", "Xd", "Xdd", "q", "qd", "qdd")}
            return dataclasses.replace(self, **cut)
        extra = periods - N
        Ts = float(self.t[1] - self.t[0]) if N > 1 else 0.0
        held = {"t": np.concatenate([self.t, self.t[-1] + Ts * np.arange(1, extra + 1)])}
        for name in ("X", "q"):
            a = getattr(self, name)
            held[name] = np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])
        for name in ("Xd", "Xdd", "qd", "qdd"):
            a = getattr(self, name)
            held[name] = np.concatenate([a, np.zeros((extra, a.shape[1]))])
        return dataclasses.replace(self, **held)

    def joint_rows(self) -> np.ndarray:
        """The joint reference: rows ``[q_d, q̇_d, q̈_d]``, shape (N, 3n)."""
        return np.ascontiguousarray(np.hstack([self.q, self.qd, self.qdd]))

    def rows(self) -> np.ndarray:
        """The reference as the closed loop reads it (:data:`pkmctl.kernels.REFERENCE_ROW`): rows
        ``[q_d, q̇_d, q̈_d, X_d, Ẋ_d, Ẍ_d]``, shape (N, 3n + 3m).

        Built once per reference and shared (every run of a sweep with the same trajectory reads the
        same rows): read it, do not write it.
        """
        rows = self.__dict__.get("_rows")
        if rows is None:  # a frozen dataclass: the cache goes around __setattr__, as cached_property's
            rows = np.ascontiguousarray(np.hstack([self.q, self.qd, self.qdd, self.X, self.Xd, self.Xdd]))
            self.__dict__["_rows"] = rows
        return rows


def check_duration(duration: float, Ts: float, what: str) -> None:
    """Refuse a motion shorter than :data:`MIN_MOTION_PERIODS` sampling periods.

    Parameters
    ----------
    duration : float
        The motion's duration, s.
    Ts : float
        Sampling period, s.
    what : str
        How to lengthen it, for the message.
    """
    if not duration >= MIN_MOTION_PERIODS * Ts:
        raise ScenarioError(f"the motion lasts {duration:.3g} s, less than {MIN_MOTION_PERIODS} sampling "
                            f"periods of {Ts:g} s: {what}")


def check_reachable(t, X, status, cond, robot, max_condition: float) -> int:
    """Refuse a reference with an unreachable or singular sample, or cond(J) above ``max_condition``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    X : ndarray, shape (N, m)
        Platform positions, m.
    status : ndarray of int, shape (N,)
        The robot's configuration status of each sample (0: regular).
    cond : ndarray, shape (N,)
        cond(J) of each sample.
    robot : Robot
        Gives the status texts.
    max_condition : float
        Largest cond(J) allowed.

    Returns
    -------
    int
        The sample of the largest cond(J).

    Raises
    ------
    KinematicsError
        Naming the time and point of the first bad sample.
    """
    bad = np.flatnonzero(status)
    if bad.size:
        k = bad[0]
        raise KinematicsError(f"trajectory at t = {t[k]:.4f} s: point X = {point_text(X[k])} m "
                              f"{robot.status_text(status[k])}")
    worst = int(np.argmax(cond))
    if cond[worst] > max_condition:
        raise KinematicsError(
            f"trajectory at t = {t[worst]:.4f} s: point X = {point_text(X[worst], 4)} m has "
            f"cond(J) = {cond[worst]:.3g} above trajectory.max_condition = {max_condition:g}")
    return worst


def point_text(X: np.ndarray, digits: int = 6) -> str:
    """``(x, z)``-style text of a point.

    Parameters
    ----------
    X : ndarray
        The point's coordinates, m.
    digits : int
        Significant digits of each coordinate.
    """
    return "(" + ", ".join(f"{v:.{digits}g}" for v in X) + ")"
