"""The safety supervisor: reflexes compiled into every control period, like libfranka's.

Every period, after the controller, :func:`supervise` checks the measured state and the command
against the limits of the scenario's ``[safety]`` section and returns the torque to apply:

* **limits applied every period** (not faults) when the supervisor acts: the torque is saturated to
  ``±tau_max`` and its change per period limited to ``tau_rate_max·T_s``;
* **reflexes that trip**: a non-finite signal (measurement, estimate, command); a joint outside
  ``[q_min, q_max]``; the measured configuration leaving the working mode, or cond(J) above
  ``max_condition``; an estimated joint speed above ``v_max``; a Cartesian tracking error
  ``‖X_d − DGM(q_m)‖`` above ``e_max``; more than ``stale_budget`` lost or stale robot samples in
  all, or ``stale_run`` in a row; more than ``late_budget`` missed deadlines; and an operator stop
  (Ctrl-C, SIGTERM) requested by the runtime.

A trip **latches**: its reason, period, joint, value and limit stay in the supervisor's state, and
the **stop strategy** runs from the next period: damping toward standstill with the nominal model's
arm gravity held, ``τ = M_g·arm_gravity(q_m) − K_stop q̇̂``, within ``±tau_max`` (the
speed falls; there is no position target to overshoot), until the estimated speed stays below
``v_still`` for ``still_time``; then the torque is off (the robot's brakes hold it). Nothing is
abrupt at speed: the torque only goes to zero at standstill.

The supervisor also runs inside :func:`pkmctl.loop.simulate`: with ``in_simulation = "monitor"``
(default) it records the first trip without acting, so the paper's runs are unchanged and a sweep
tells which runs would have tripped; ``"act"`` stops the simulated robot like the real one; ``"off"``
skips the checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl.metrics import columns
from pkmctl.robots import model
from pkmctl.schema import param, validate


class Trip(IntEnum):
    """Why the supervisor tripped (0: it did not)."""

    NONE = 0
    NON_FINITE = 1
    JOINT_LIMIT = 2
    CONFIGURATION = 3
    CONDITIONING = 4
    SPEED = 5
    TRACKING = 6
    STALE_RUN = 7
    STALE_BUDGET = 8
    LATE_BUDGET = 9
    OPERATOR = 10


TRIP_TEXT = {
    Trip.NON_FINITE: "a signal became non-finite",
    Trip.JOINT_LIMIT: "a joint left its position limits",
    Trip.CONFIGURATION: "the measured configuration left the working mode or met a singularity",
    Trip.CONDITIONING: "cond(J) exceeded its limit",
    Trip.SPEED: "an estimated joint speed exceeded its limit",
    Trip.TRACKING: "the Cartesian tracking error exceeded its limit",
    Trip.STALE_RUN: "too many lost or stale robot samples in a row",
    Trip.STALE_BUDGET: "the budget of lost or stale robot samples was exhausted",
    Trip.LATE_BUDGET: "the budget of missed deadlines was exhausted",
    Trip.OPERATOR: "operator stop",
}
"""What each trip means, as a sentence."""


class Mode(IntEnum):
    """The supervisor's mode."""

    RUN = 0
    STOPPING = 1
    STOPPED = 2


class SupervisorState(IntEnum):
    """Layout of the supervisor's state vector (then the previous applied torque, n entries)."""

    MODE = 0
    REASON = 1
    PERIOD = 2
    JOINT = 3
    VALUE = 4
    LIMIT = 5
    STALE_TOTAL = 6
    STALE_RUN = 7
    LATE_TOTAL = 8
    STILL = 9
    TRIPS_SEEN = 10
    PREV_TAU = 11


class SupervisorPacked(IntEnum):
    """Layout of the supervisor's parameters (then ``q_min`` (n), ``q_max`` (n))."""

    ACT = 0
    TAU_MAX = 1
    DTAU_MAX = 2
    MAX_COND = 3
    V_MAX = 4
    E_MAX = 5
    STALE_BUDGET = 6
    STALE_RUN = 7
    LATE_BUDGET = 8
    K_STOP = 9
    V_STILL = 10
    STILL_PERIODS = 11
    M_G = 12
    ENABLED = 13
    Q_LIMITS = 14


_S, _P = SupervisorState, SupervisorPacked

# Plain integer constants for the compiled code (Numba compares floats with ints, not with enums).
RUN, STOPPING, STOPPED = int(Mode.RUN), int(Mode.STOPPING), int(Mode.STOPPED)
NONE, NON_FINITE, JOINT_LIMIT, CONFIGURATION, CONDITIONING, SPEED, TRACKING = (
    int(Trip.NONE), int(Trip.NON_FINITE), int(Trip.JOINT_LIMIT), int(Trip.CONFIGURATION),
    int(Trip.CONDITIONING), int(Trip.SPEED), int(Trip.TRACKING))
STALE_RUN, STALE_BUDGET, LATE_BUDGET, OPERATOR = (int(Trip.STALE_RUN), int(Trip.STALE_BUDGET),
                                                  int(Trip.LATE_BUDGET), int(Trip.OPERATOR))


@dataclass(frozen=True)
class SafetyConfig:
    """The ``[safety]`` section: the supervisor's limits, defaults that protect the Par2.

    Parameters
    ----------
    tau_max : float
        Torque saturation per joint, N·m (joint side; the Par2 motors saturate near 500 N·m).
    tau_rate_max : float
        Largest change of torque, N·m/s (0.5 MN·m/s: 250 N·m per 0.5 ms period, far above the
        paper's runs, which change by at most a few tens of N·m per period).
    q_margin : float
        Joint position limits around the reference's range of each joint, rad (default 0.35 rad,
        20°): ``q_min = min q_d − q_margin``, ``q_max = max q_d + q_margin``.
    max_condition : float
        Largest cond(J) of the measured configuration (the trajectory's own limit is 3).
    v_max : float
        Largest estimated joint speed, rad/s (the 20 G experiment peaks near 12 rad/s).
    e_max : float
        Largest Cartesian tracking error ``‖X_d − DGM(q_m)‖``, m (the PD's 20 G error peaks at
        31 mm).
    stale_budget : int
        Lost or stale robot samples allowed in all.
    stale_run : int
        Lost or stale robot samples in a row that stop the robot.
    late_budget : int
        Missed deadlines allowed.
    stop_damping : float
        Damping of the stop strategy, N·m·s/rad (joint side).
    v_still : float
        Speed below which the stop calls the robot at rest, rad/s.
    still_time : float
        Time the speed must stay below ``v_still`` before the torque goes off, s.
    in_simulation : str
        What the supervisor does in :func:`pkmctl.loop.simulate`: ``"monitor"`` records the first
        trip, ``"act"`` stops the robot as on the real one, ``"off"`` skips the checks.
    """

    tau_max: float = param(500.0, unit="N·m", gt=0.0)
    tau_rate_max: float = param(5e5, unit="N·m/s", gt=0.0)
    q_margin: float = param(0.35, unit="rad", min=0.0)
    max_condition: float = param(3.0, gt=1.0)
    v_max: float = param(25.0, unit="rad/s", gt=0.0)
    e_max: float = param(0.05, unit="m", gt=0.0)
    stale_budget: int = param(50, min=0)
    stale_run: int = param(5, min=1)
    late_budget: int = param(50, min=0)
    stop_damping: float = param(100.0, unit="N·m·s/rad", gt=0.0)
    v_still: float = param(0.1, unit="rad/s", gt=0.0)
    still_time: float = param(0.02, unit="s", min=0.0)
    in_simulation: str = param("monitor", choices=("monitor", "act", "off"))

    section = "safety"

    def __post_init__(self) -> None:
        validate(self)

    def build(self, robot, q_path: np.ndarray, Ts: float, act: bool) -> tuple[np.ndarray, np.ndarray]:
        """Parameters and initial state of the supervisor for ``robot`` on a joint path.

        Parameters
        ----------
        robot : Robot
            The nominal robot (its model gives the stop's gravity term).
        q_path : ndarray, shape (N, n)
            The reference's joint angles, rad (their range, widened by ``q_margin``, sets the limits).
        Ts : float
            Sampling period, s.
        act : bool
            Whether a trip stops the robot (False: record it only).
        """
        n = robot.n_joints
        p = np.zeros(_P.Q_LIMITS + 2 * n)
        p[_P.ACT], p[_P.TAU_MAX], p[_P.DTAU_MAX] = float(act), self.tau_max, self.tau_rate_max * Ts
        p[_P.MAX_COND], p[_P.V_MAX], p[_P.E_MAX] = self.max_condition, self.v_max, self.e_max
        p[_P.STALE_BUDGET], p[_P.STALE_RUN] = self.stale_budget, self.stale_run
        p[_P.LATE_BUDGET] = self.late_budget
        p[_P.K_STOP], p[_P.V_STILL] = self.stop_damping, self.v_still
        p[_P.STILL_PERIODS] = max(1, round(self.still_time / Ts))
        p[_P.M_G] = robot.nominal_parameters()[n + 1]
        p[_P.ENABLED] = float(self.in_simulation != "off" or act)
        extremes = columns(q_path)  # one compiled pass (numpy's column min and max: 90 µs a run)
        p[_P.Q_LIMITS:_P.Q_LIMITS + n] = extremes[0] - self.q_margin
        p[_P.Q_LIMITS + n:] = extremes[1] + self.q_margin
        state = np.zeros(_S.PREV_TAU + n)
        return p, state


@njit(inline="always")
def _latch(st, reason, k, joint, value, limit):
    """Record a trip (the first one wins) and, when acting, start the stop."""
    st[_S.TRIPS_SEEN] += 1.0
    if st[_S.REASON] == NONE:
        st[_S.REASON], st[_S.PERIOD], st[_S.JOINT] = reason, k, joint
        st[_S.VALUE], st[_S.LIMIT] = value, limit


@njit(inline="always")
def _check(sp, st, rp, k, q_m, vhat, ref, tau, fresh, late, operator, X):
    """The reflexes of one period; returns the trip reason (0 when none). ``X = DGM(q_m)`` whatever
    trips: the configuration is evaluated first (a run's loop logs it as the measured task position),
    the reflexes are judged in their order."""
    n = q_m.shape[0]
    code, cond = model.configuration(rp, q_m, X)
    for i in range(n):
        if not (math.isfinite(q_m[i]) and math.isfinite(vhat[i]) and math.isfinite(tau[i])):
            return NON_FINITE, i, 0.0, 0.0
    if operator:
        return OPERATOR, -1, 0.0, 0.0
    if fresh:
        st[_S.STALE_RUN] = 0.0
    else:
        st[_S.STALE_RUN] += 1.0
        st[_S.STALE_TOTAL] += 1.0
        if st[_S.STALE_RUN] >= sp[_P.STALE_RUN]:
            return STALE_RUN, -1, st[_S.STALE_RUN], sp[_P.STALE_RUN]
        if st[_S.STALE_TOTAL] > sp[_P.STALE_BUDGET]:
            return STALE_BUDGET, -1, st[_S.STALE_TOTAL], sp[_P.STALE_BUDGET]
    if late:
        st[_S.LATE_TOTAL] += 1.0
        if st[_S.LATE_TOTAL] > sp[_P.LATE_BUDGET]:
            return LATE_BUDGET, -1, st[_S.LATE_TOTAL], sp[_P.LATE_BUDGET]
    lo, hi = _P.Q_LIMITS, _P.Q_LIMITS + n
    for i in range(n):
        if q_m[i] < sp[lo + i]:
            return JOINT_LIMIT, i, q_m[i], sp[lo + i]
        if q_m[i] > sp[hi + i]:
            return JOINT_LIMIT, i, q_m[i], sp[hi + i]
        if abs(vhat[i]) > sp[_P.V_MAX]:
            return SPEED, i, vhat[i], sp[_P.V_MAX]
    if code != 0:
        return CONFIGURATION, -1, float(code), 0.0
    if cond > sp[_P.MAX_COND]:
        return CONDITIONING, -1, cond, sp[_P.MAX_COND]
    e2 = 0.0
    r0 = 3 * n
    for j in range(X.shape[0]):
        e = ref[r0 + j] - X[j]
        e2 += e * e
    if e2 > sp[_P.E_MAX] * sp[_P.E_MAX]:
        return TRACKING, -1, math.sqrt(e2), sp[_P.E_MAX]
    return NONE, -1, 0.0, 0.0


@njit(inline="always")
def _stop_torque(sp, st, rp, q_m, vhat, out):
    """Damping toward standstill with the nominal arm gravity held; torque off once still."""
    n = q_m.shape[0]
    speed = 0.0
    for i in range(n):
        speed = max(speed, abs(vhat[i]))
    st[_S.STILL] = st[_S.STILL] + 1.0 if speed < sp[_P.V_STILL] else 0.0
    if st[_S.STILL] >= sp[_P.STILL_PERIODS]:
        st[_S.MODE] = STOPPED
    for i in range(n):
        if st[_S.MODE] == STOPPED or not math.isfinite(vhat[i]):
            out[i] = 0.0
        else:
            out[i] = sp[_P.M_G] * model.arm_gravity(rp, q_m, i) - sp[_P.K_STOP] * vhat[i]


@njit(inline="always")
def supervise(sp, st, rp, k, q_m, vhat, ref, tau_cmd, fresh, late, operator, X, out):
    """One period of the supervisor: reflexes, latching, stop strategy and limits; torque in ``out``.

    Parameters
    ----------
    sp, st : ndarray
        Parameters and state (:class:`SupervisorPacked`, :class:`SupervisorState`).
    rp : ndarray
        The nominal robot's packed vector.
    k : int
        The period.
    q_m, vhat, tau_cmd : ndarray, shape (n,)
        Measured joints (rad), estimated rates (rad/s) and the controller's command (N·m).
    ref : ndarray
        The reference row (joint reference, then ``X_d``).
    fresh, late, operator : bool
        A fresh robot sample this period; a missed deadline; an operator stop request.
    X : ndarray, shape (m,)
        Working memory (the measured task position).
    out : ndarray, shape (n,)
        The torque to apply, N·m.
    """
    n = q_m.shape[0]
    if sp[_P.ENABLED] > 0.0 and st[_S.MODE] == RUN:
        reason, joint, value, limit = _check(sp, st, rp, k, q_m, vhat, ref, tau_cmd, fresh, late, operator, X)
        if reason != NONE:
            _latch(st, reason, k, joint, value, limit)
            if sp[_P.ACT] > 0.0:
                st[_S.MODE] = STOPPING
    if sp[_P.ACT] == 0.0:  # monitoring: the command goes through untouched
        for i in range(n):
            out[i] = tau_cmd[i]
        return
    if st[_S.MODE] == RUN:
        for i in range(n):
            out[i] = tau_cmd[i]
    else:
        _stop_torque(sp, st, rp, q_m, vhat, out)
    tmax, dmax = sp[_P.TAU_MAX], sp[_P.DTAU_MAX]
    for i in range(n):
        prev = st[_S.PREV_TAU + i]
        limited = min(max(out[i], -tmax), tmax)
        if st[_S.MODE] != STOPPED:
            limited = min(max(limited, prev - dmax), prev + dmax)
        out[i] = limited
        st[_S.PREV_TAU + i] = limited


def trip_report(state: np.ndarray, Ts: float, robot=None) -> dict | None:
    """The latched trip of a supervisor state as plain data (None when it never tripped)."""
    reason = Trip(int(state[_S.REASON]))
    if reason == Trip.NONE:
        return None
    joint = int(state[_S.JOINT])
    return {"reason": reason.name.lower(), "text": TRIP_TEXT[reason], "period": int(state[_S.PERIOD]),
            "t": float(state[_S.PERIOD] * Ts), "joint": joint + 1 if joint >= 0 else None,
            "value": float(state[_S.VALUE]), "limit": float(state[_S.LIMIT]),
            "mode": Mode(int(state[_S.MODE])).name.lower(), "trips_seen": int(state[_S.TRIPS_SEEN]),
            "stale_total": int(state[_S.STALE_TOTAL]), "late_total": int(state[_S.LATE_TOTAL])}
