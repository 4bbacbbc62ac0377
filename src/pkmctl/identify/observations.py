"""One experiment's log turned into the filtered, decimated equations ``Y = W θ`` of the IDIM: the
inputs checked (finite, one column per joint, long enough for the filters), steps 2–4 of
:mod:`pkmctl.identify.idim` applied (:mod:`pkmctl.identify.filtering`), and the samples near rest
marked for step 7 (``|q̇̂_j| ≤ low_speed``, where ``sign(q̇)`` is uncertain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.errors import IdentificationError
from pkmctl.identify.filtering import align_torque, filter_settings, joint_derivatives, parallel_filter
from pkmctl.identify.regressor import extended_regressor, parameter_names, stack
from pkmctl.identify.settings import (
    EDGE_PERIODS,
    MAX_LEFT_OUT,
    FilterSettings,
    check_settings,
    is_number,
    named,
)

__all__ = ["Experiment", "check_inputs", "prepare_experiment"]


@dataclass(frozen=True, eq=False)
class Experiment:
    """One trajectory's data: the regressor at the sampling rate and both sides decimated."""

    W_raw: np.ndarray
    tau: np.ndarray
    slow: np.ndarray
    Yd: np.ndarray
    Wd: np.ndarray
    settings: FilterSettings

    def left_out(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Y_0, M`` stacked for the raw samples ``mask`` left out (:mod:`pkmctl.identify.idim`, step 7).

        A left-out sample's torque is the model's prediction ``W_raw θ``, so the filtered torque is
        ``Y_0 + M θ`` with ``Y_0`` the filtered torque of the other samples and ``M`` the filtered
        regressor of the left-out ones: the fixed point solves ``Wᵀ G² (W − M) θ = Wᵀ G² Y_0``.

        Parameters
        ----------
        mask : ndarray of bool, shape (N, n)
            The raw samples (time, joint) left out.
        """
        Y0 = parallel_filter(np.where(mask, 0.0, self.tau), self.settings)
        M = parallel_filter(self.W_raw * mask[:, :, None], self.settings)
        return stack(Y0, M)

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Y, W`` stacked joint by joint, and the joint of each row."""
        Y, W = stack(self.Yd, self.Wd)
        return Y, W, np.repeat(np.arange(self.Yd.shape[1]), self.Yd.shape[0])


def check_inputs(q_m, tau, Ts: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The positions and torques as float arrays of shape (N, n), checked.

    Parameters
    ----------
    q_m, tau : array_like, shape (N, n)
        Measured joint positions (rad) and applied torques (N·m).
    Ts : float
        Sampling period, s.
    n : int
        Joints of the robot.

    Returns
    -------
    q_m, tau : ndarray, shape (N, n)

    Raises
    ------
    IdentificationError
        If an array is not numeric, not of shape (N, n), not finite, or the two differ in shape, or
        ``Ts`` is not a positive number.
    """
    arrays = []
    for name, a in (("q_m", q_m), ("tau", tau)):
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise IdentificationError(f"{name} is not numeric (dtype {np.asarray(a).dtype})") from None
        if a.ndim != 2 or a.shape[1] != n:
            raise IdentificationError(f"{name} must have shape (N, {n}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise IdentificationError(f"{name} contains non-finite values")
        arrays.append(a)
    q_m, tau = arrays
    if q_m.shape != tau.shape:
        raise IdentificationError(f"q_m {q_m.shape} and tau {tau.shape} must have the same shape")
    if not (is_number(Ts) and math.isfinite(Ts) and Ts > 0):
        raise IdentificationError(f"Ts must be a positive number of seconds, got {Ts!r}")
    return q_m, tau


def prepare_experiment(q_m, tau, Ts: float, robot, offsets: bool, settings: FilterSettings | None,
                       low_speed: float, labels: dict | None = None) -> Experiment:
    """One log's equations: the inputs checked, the filters chosen (or given), steps 2–4 applied and
    the samples near rest marked.

    Parameters
    ----------
    q_m, tau : array_like, shape (N, n)
        Measured joint positions (rad) and applied torques (N·m).
    Ts : float
        Sampling period, s.
    robot : Robot
        Gives the regressor.
    offsets : bool
        Identify a torque offset per motor too.
    settings : FilterSettings or None
        The filters; None chooses them from the trajectory's bandwidth.
    low_speed : float
        Joint speed at or below which a sample is left out of its joint's equation, rad/s.
    labels : dict, optional
        The caller's names of the settings, for its messages.

    Raises
    ------
    IdentificationError
        Naming the input or the setting that cannot be used.
    """
    q_m, tau = check_inputs(q_m, tau, Ts, robot.n_joints)
    check_settings(low_speed=low_speed, labels=labels)
    s = settings if settings is not None else filter_settings(q_m, Ts, labels=labels)
    if not math.isclose(s.Ts, Ts, rel_tol=1e-9):
        raise IdentificationError(f"the filter settings are for Ts = {s.Ts} s, the data for Ts = {Ts} s")
    n_params = len(parameter_names(robot, offsets))
    if (q_m.shape[0] - 2 * s.edge) // s.decimation < 2 * n_params:
        raise IdentificationError(
            f"{q_m.shape[0]} samples are too few: after dropping {s.edge} at each end "
            f"({EDGE_PERIODS:g} periods of the {named(labels, 'decimation_cutoff_hz')} cut-off, "
            f"{s.decimation_cutoff_hz:.4g} Hz) and keeping 1 in {s.decimation} "
            f"({named(labels, 'decimation')}), fewer than {2 * n_params} remain for {n_params} parameters")
    tau = align_torque(tau, s.torque_delay)
    q, qd, qdd = joint_derivatives(q_m, Ts, s.cutoff_hz, s.order)
    slow = np.abs(qd) <= low_speed
    _check_low_speed(slow, qd, low_speed, labels)
    W_raw = extended_regressor(robot, q, qd, qdd, offsets, low_speed)
    return Experiment(W_raw, tau, slow, parallel_filter(tau, s), parallel_filter(W_raw, s), s)


def _check_low_speed(slow: np.ndarray, qd: np.ndarray, low_speed: float, labels: dict | None) -> None:
    """Refuse a low-speed threshold that leaves out most of a joint's samples (a joint that does not
    move at all is the rank check's to report, naming the parameters it leaves undetermined)."""
    moving = np.abs(qd).max(axis=0) > 0.0
    fraction = np.where(moving, slow.mean(axis=0), 0.0)
    j = int(np.argmax(fraction))
    if fraction[j] > MAX_LEFT_OUT:
        raise IdentificationError(
            f"{named(labels, 'low_speed')} = {low_speed:g} rad/s leaves out {100 * fraction[j]:.0f} % of "
            f"joint {j + 1}'s samples (at most {100 * MAX_LEFT_OUT:.0f} %; its speed peaks at "
            f"{np.abs(qd[:, j]).max():.3g} rad/s): lower it")
