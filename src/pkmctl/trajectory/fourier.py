"""Periodic joint trajectories: a finite Fourier series per joint (``[trajectory] kind = "fourier"``).

The exciting trajectories of identification (Swevers, Ganseman, Tükel, De Schutter & Van Brussel
1997, "Optimal robot excitation and identification", IEEE Trans. Robotics and Automation 13(5)).
Joint ``i`` follows ``H`` harmonics of the base pulsation ``ω_f = 2π f_f``::

    q_i(t)  = q0_i + Σ_{k=1..H} (a_ik/(ω_f k)) sin(ω_f k t) − (b_ik/(ω_f k)) (cos(ω_f k t) − 1)
    q̇_i(t)  = Σ_k a_ik cos(ω_f k t) + b_ik sin(ω_f k t)
    q̈_i(t)  = Σ_k ω_f k (b_ik cos(ω_f k t) − a_ik sin(ω_f k t))

so ``q(0) = q0`` and every period starts and ends there. A scenario's series must start at rest,
``q̇(0) = Σ_k a_ik = 0`` and ``q̈(0) = ω_f Σ_k k b_ik = 0``, so that the robot can follow it from a
standstill (``pkmctl excite`` designs such series). The task-space reference is the direct
geometric model, ``X_d = DGM(q_d)``, ``Ẋ_d = J q̇_d``, ``Ẍ_d = J q̈_d + J̇ q̇_d``; every sample is
checked for the working and assembly modes and the conditioning before anything runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pkmctl import ranges
from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.robots import G_EARTH, model
from pkmctl.schema import param, validate
from pkmctl.trajectory.reference import Reference, check_duration, check_reachable

__all__ = ["FourierTrajectory", "REST_TOLERANCE", "series", "task_reference_batch"]

REST_TOLERANCE = 1e-9
"""Largest ``|q̇(0)|`` (rad/s) and ``|q̈(0)|`` (rad/s²) of a series that starts at rest."""


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic joint trajectory, a finite Fourier series per joint.

    Parameters
    ----------
    base_hz : float
        Base frequency ``f_f``, Hz; one period lasts ``1/f_f``.
    q0 : list of float
        Joint angles at the start of every period, rad; by default the joints at the robot's
        workspace centre.
    a : list of lists of float
        Velocity amplitudes of the sine terms, rad/s: one list per joint (one list: every joint),
        one entry per harmonic.
    b : list of lists of float
        Velocity amplitudes of the cosine terms, rad/s, shaped like ``a``.
    cycles : int
        Periods in one run.
    max_condition : float
        Largest cond(J_m) allowed anywhere on the trajectory.
    """

    base_hz: float = param(0.5, unit="Hz", gt=0.0, max=100.0)
    q0: tuple[float, ...] | None = param(None, unit="rad", min=-ranges.JOINT_ANGLE, max=ranges.JOINT_ANGLE)
    a: tuple[tuple[float, ...], ...] = param(((0.5, -0.5),), unit="rad/s", min=-1e3, max=1e3)
    b: tuple[tuple[float, ...], ...] = param(((0.0, 0.0),), unit="rad/s", min=-1e3, max=1e3)
    cycles: int = param(1, min=1, max=10_000)
    max_condition: float = param(3.0, gt=1.0, max=ranges.CONDITION)

    kind = "fourier"
    section = "trajectory"

    def __post_init__(self) -> None:
        validate(self)
        a, b = np.asarray(self.a, dtype=float), np.asarray(self.b, dtype=float)
        if a.ndim != 2 or a.shape[1] < 1:
            raise ScenarioError("trajectory.a must be one list per joint, each with one entry per harmonic "
                                f"(the same number in every list), got {self.a!r}")
        if b.shape != a.shape:
            raise ScenarioError(f"trajectory.b must have the shape of trajectory.a {a.shape}, got "
                                f"{np.shape(self.b) if b.dtype != object else self.b!r}")
        if self.q0 is not None and a.shape[0] not in (1, len(self.q0)):
            raise ScenarioError(f"trajectory.a has {a.shape[0]} lists, trajectory.q0 {len(self.q0)} joints")
        qd0, qdd0 = a.sum(axis=1), 2 * math.pi * self.base_hz * (b @ np.arange(1, a.shape[1] + 1))
        if np.max(np.abs(qd0)) > REST_TOLERANCE or np.max(np.abs(qdd0)) > REST_TOLERANCE:
            raise ScenarioError(f"the series must start at rest (Σ_k a_ik = 0 and Σ_k k·b_ik = 0 for every "
                                f"joint): q̇(0) = {_vector(qd0)} rad/s, q̈(0) = {_vector(qdd0)} rad/s²")

    @property
    def harmonics(self) -> int:
        """Harmonics ``H``."""
        return len(self.a[0])

    @property
    def period(self) -> float:
        """One period, s."""
        return 1.0 / self.base_hz

    @property
    def duration(self) -> float:
        """All cycles, s."""
        return self.cycles * self.period

    total_time = duration

    @property
    def cycle_time(self) -> float:
        """One cycle (a period), s."""
        return self.period

    @property
    def bandwidth_hz(self) -> float:
        """Highest harmonic ``H f_f``, Hz."""
        return self.harmonics * self.base_hz

    def for_robot(self, robot) -> FourierTrajectory:
        """This trajectory with ``q0`` and one list of ``a``, ``b`` per joint of ``robot``.

        Parameters
        ----------
        robot : Robot
            The robot that follows the trajectory (its ``n_joints``, and its workspace centre for ``q0``).

        Raises
        ------
        ScenarioError
            If ``q0`` or the lists do not match the robot's joints.
        """
        n = robot.n_joints
        q0 = tuple(float(v) for v in robot.igm(robot.centre)) if self.q0 is None else self.q0
        if len(q0) != n:
            raise ScenarioError(f"trajectory.q0 must have {n} joint angles for the {robot.kind}, "
                                f"got {len(q0)}")
        if len(self.a) not in (1, n):
            raise ScenarioError(f"trajectory.a must have 1 or {n} lists (one per joint) for the "
                                f"{robot.kind}, got {len(self.a)}")
        a, b = (m * n if len(m) == 1 else m for m in (self.a, self.b))
        return replace(self, q0=q0, a=a, b=b)

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q, q̇, q̈`` at times ``t`` (``q0`` and one list per joint given: see :meth:`for_robot`).

        Parameters
        ----------
        t : array_like, shape (N,)
            Times, s.

        Returns
        -------
        q, qd, qdd : ndarray, shape (N, n)
            rad, rad/s, rad/s².
        """
        return series(np.asarray(t, dtype=float), self.base_hz, np.asarray(self.q0, dtype=float),
                      np.asarray(self.a, dtype=float), np.asarray(self.b, dtype=float))

    def sample(self, Ts: float, cycles: int | None = None):
        """Samples ``t_k = k T_s`` over ``cycles`` periods (default :attr:`cycles`).

        Parameters
        ----------
        Ts : float
            Sampling period, s.
        cycles : int, optional
            Periods to sample.

        Returns
        -------
        t : ndarray, shape (N,)
            s.
        q, qd, qdd : ndarray, shape (N, n)
            rad, rad/s, rad/s².
        """
        duration = (self.cycles if cycles is None else cycles) * self.period
        t = np.arange(int(round(duration / Ts))) * Ts
        return (t, *self.evaluate(t))

    def cartesian(self, robot, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Platform ``X, Ẋ, Ẍ`` at times ``t`` through the robot's DGM and Jacobian.

        Parameters
        ----------
        robot : Robot
            Gives ``dgm``, ``jacobian`` and ``jdot_qdot``.
        t : array_like, shape (N,)
            Times, s.

        Returns
        -------
        X, Xd, Xdd : ndarray, shape (N, m)
            m, m/s, m/s² (``Ẋ = J q̇``, ``Ẍ = J q̈ + J̇ q̇``).
        """
        q, qd, qdd = self.for_robot(robot).evaluate(t)
        J = robot.jacobian(q)
        Xd = np.einsum("nij,nj->ni", J, qd)
        return robot.dgm(q), Xd, np.einsum("nij,nj->ni", J, qdd) + robot.jdot_qdot(q, qd)

    def reference(self, robot, Ts: float) -> Reference:
        """Sample every cycle at ``T_s``, with the task-space reference of each sample.

        Parameters
        ----------
        robot : Robot
            The robot whose direct geometric model and Jacobian map the joints.
        Ts : float
            Sampling period, s.

        Returns
        -------
        Reference
            Without stop points (``stop_windows`` and ``dwell_windows`` are empty).

        Raises
        ------
        KinematicsError
            If a sample leaves the working or assembly mode, is singular, or has cond(J) above
            ``max_condition``; the message names the time and point.
        """
        traj = self.for_robot(robot)
        check_duration(traj.duration, Ts, "lower trajectory.base_hz or add trajectory.cycles")
        t, q, qd, qdd = traj.sample(Ts)
        n, m = len(t), len(robot.axes)
        X, Xd, Xdd, cond = np.empty((n, m)), np.empty((n, m)), np.empty((n, m)), np.zeros(n)
        status = task_reference_batch(robot.packed(), q, qd, qdd, X, Xd, Xdd, cond)
        worst = check_reachable(t, X, status, cond, robot, traj.max_condition)
        peak = float(np.max(np.linalg.norm(Xdd, axis=1)) / G_EARTH)
        none = np.zeros((0, 2))
        return Reference(t=t, X=X, Xd=Xd, Xdd=Xdd, q=q, qd=qd, qdd=qdd, stop_windows=none, dwell_windows=none,
                         cycle_time=traj.period, peak_g_requested=peak, peak_g_sampled=peak,
                         peak_g_analytic=peak, max_condition=float(cond[worst]))


def series(t, base_hz, q0, a, b):
    """The Fourier series' ``q, q̇, q̈`` (module docstring) at ``t`` (N,) for ``a, b`` of shape (n, H).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times, s.
    base_hz : float
        Base frequency ``f_f``, Hz.
    q0 : ndarray, shape (n,)
        Joint angles at the start of every period, rad.
    a, b : ndarray, shape (n, H)
        Velocity amplitudes of the sine and cosine terms, rad/s.
    """
    w = 2.0 * math.pi * base_hz * np.arange(1, a.shape[1] + 1)      # (H,)
    S, C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))           # (N, H)
    q = q0 + S @ (a / w).T - (C - 1.0) @ (b / w).T
    return q, C @ a.T + S @ b.T, (C * w) @ b.T - (S * w) @ a.T


@kernel
def task_reference_batch(p, Q, Qd, Qdd, X, Xd, Xdd, cond):
    """``X = DGM(q)``, ``Ẋ = J q̇``, ``Ẍ = J q̈ + J̇ q̇`` and cond(J) of every row; returns each row's
    configuration status (0: regular; then the other outputs of that row are not meaningful).

    Parameters
    ----------
    p : ndarray
        The robot's packed parameter vector.
    Q, Qd, Qdd : ndarray, shape (N, n)
        Joint angles (rad), rates (rad/s) and accelerations (rad/s²), one sample per row.
    X, Xd, Xdd : ndarray, shape (N, m)
        Written: the platform position (m), velocity (m/s) and acceleration (m/s²) of each row.
    cond : ndarray, shape (N,)
        Written: cond(J) of each row.
    """
    n, m = Q.shape[1], X.shape[1]
    status = np.zeros(Q.shape[0], dtype=np.int64)
    J, jdqd = np.empty((m, n)), np.empty(m)
    for k in range(Q.shape[0]):
        st, c = model.configuration(p, Q[k], X[k])
        status[k], cond[k] = st, c
        if st != 0:
            continue
        model.kinematics(p, Q[k], Qd[k], X[k], J, jdqd)
        for i in range(m):
            v, acc = 0.0, jdqd[i]
            for j in range(n):
                v += J[i, j] * Qd[k, j]
                acc += J[i, j] * Qdd[k, j]
            Xd[k, i], Xdd[k, i] = v, acc
    return status


def _vector(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
