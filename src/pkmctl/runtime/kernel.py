"""The runtime's one compiled call per period: counts → joint angles → the control period → logs.

:func:`rt_period` converts the robot's encoder counts exactly as the simulated encoder quantizes
(:func:`pkmctl.period.joint_angles`; a period without a fresh sample extrapolates the last angles
along the velocity estimate instead), runs :func:`pkmctl.period.control_period` — the very kernel the
simulation runs — and writes the period's signals into preallocated logs at row ``k``. Python paces
the periods and moves the bytes; everything between the read and the write is this call.

A phase's components, logs and working arrays are bound once into a :class:`~pkmctl.bundles.Period`
(:func:`pkmctl.bundles.new_period`), whose steps are first-class function values: passing Numba
functions from Python on every call would cost tens of microseconds of typing per period, and
specialising the period on them would recompile it in every process; bound, the call takes nine
arguments and everything stays in the on-disk cache.
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit, types
from numba.core.errors import NumbaExperimentalFeatureWarning

from pkmctl.bundles import PERIOD, Period, new_period
from pkmctl.compiler import kernel
from pkmctl.period import control_period, joint_angles
from pkmctl.telemetry import ring as _ring

__all__ = [
    "MAX_CATCH_UP", "RECORD_FIXED", "bind", "record_signals", "rt_period", "stream_record", "work_arrays"
]


def work_arrays(n: int, m: int) -> dict[str, np.ndarray]:
    """A session's working arrays, zeroed, by the names :func:`bind` takes them.

    Parameters
    ----------
    n, m : int
        Joints; task coordinates.

    Returns
    -------
    dict of str to ndarray
        ``qm`` (rad), ``X`` (m), ``tau_prev``, ``tau_cmd``, ``tau_out`` (N·m), ``link`` (the link's memory,
        ``2 + 2n``) and ``facts`` (the telemetry record's phase, lateness, previous compute and I/O).
    """
    return {"qm": np.zeros(n), "X": np.zeros(m), "tau_prev": np.zeros(n), "tau_cmd": np.zeros(n),
            "tau_out": np.zeros(n), "link": np.zeros(2 + 2 * n), "facts": np.zeros(4)}


def bind(observer, controller, supervisor: tuple, vhat, rows, robot, drives: tuple, Ts: float, work: dict,
         logs: dict) -> Period:
    """A phase's :class:`~pkmctl.bundles.Period`, made once for the phase: what :func:`rt_period` runs.

    Parameters
    ----------
    observer, controller
        The phase's compiled components (their ``step``, ``params``, ``state0`` and ``logged``); each
        period advances a copy of their initial state.
    supervisor : tuple of ndarray
        The phase's supervisor parameters and the session's supervisor state (shared by its phases).
    vhat : ndarray, shape (n,)
        The velocity estimate to start from, rad/s (advanced in place).
    rows : ndarray, shape (N, 3n + 3m)
        The phase's reference rows.
    robot : ndarray
        The packed nominal robot.
    drives : tuple of ndarray
        Per drive: joint angle of one count (rad), ±1, counts at zero (int64).
    Ts : float
        The period, s.
    work : dict of str to ndarray
        The session's working arrays (:func:`work_arrays`).
    logs : dict of str to ndarray
        The session's logs (``q_m``, ``qdot_hat``, ``tau_all``, ``observer_state``, ``controller_state``,
        ``supervisor_mode``); the phase fills the columns of the state logs its components log.
    """
    jpc, direction, offset = drives
    return new_period(
        observer_step=observer.step, observer_params=observer.params, observer_state=observer.state0.copy(),
        controller_step=controller.step, controller_params=controller.params,
        controller_state=controller.state0.copy(), supervisor_params=supervisor[0],
        supervisor_state=supervisor[1],
        log_q_m=logs["q_m"], log_qdot_hat=logs["qdot_hat"], log_tau_all=logs["tau_all"],
        log_observer_state=logs["observer_state"][:, :observer.logged],
        log_controller_state=logs["controller_state"][:, :controller.logged],
        log_supervisor_mode=logs["supervisor_mode"], reference=np.ascontiguousarray(rows), robot=robot,
        vhat=vhat, joint_per_count=jpc, direction=direction, offset=offset, Ts=Ts, **work)


MAX_CATCH_UP = 4000
"""Most observer steps a period runs to catch up with the robot's counter (2 s at 2 kHz)."""


def rt_period(k, row, counter, counts, fresh, late, operator, period, ring):
    """One period on the robot; returns the supervisor's mode after it.

    Parameters
    ----------
    k : int
        The period of the current phase (the observer is not stepped at k = 0).
    row : int
        The row of the session's logs to write.
    counter : int
        The robot's counter of the sample read (one increment per robot period).
    counts : ndarray of int64, shape (n,)
        The encoder counts read this period.
    fresh, late, operator : bool
        A fresh sample; a missed deadline; an operator stop request. Without a fresh sample the
        controller and the supervisor see the measurement extrapolated along the estimate,
        ``q_m ← q_m + q̇̂ T_s`` (and it is logged so), and the observer waits: a repeated sample
        would tell it the robot had stopped. When a fresh sample comes ``g`` robot periods after
        the previous one (the robot's counter says so), the observer is stepped ``g`` times — on the
        samples interpolated between the two, under the torque sent last — so that a gap of many
        periods never looks like one (at most :data:`MAX_CATCH_UP` steps).
    period : Period
        The phase's bundle (:func:`pkmctl.bundles.new_period`): its observer, controller and supervisor
        (each advanced in place), the session's logs (``tau_all``: command then sent torque; the state
        logs get the phase's own widths, never more than the states hold), the reference rows, the
        packed robot, the velocity estimate, the drives' conversion (joint angle of one count in rad,
        ±1, counts at zero), ``Ts`` (s) and the working arrays: the task position, the joint angles,
        the torque sent last period (updated to this period's), the command, the torque to send, the
        link's memory (kept across phases: the counter of the last fresh sample, whether there was one,
        its joint angles and working memory) and the record's facts (the phase, the wake-up lateness
        (s), the previous period's compute and I/O times (s)).
    ring : ndarray of float64
        The telemetry ring (:mod:`pkmctl.telemetry.ring`; :func:`~pkmctl.telemetry.ring.off` when
        nothing streams): the period's record is written into it (:func:`stream_record`).
    """
    obs_step, op, ostate = period.observer.step, period.observer.params, period.observer.state
    ctrl_step, cp, cstate = period.controller.step, period.controller.params, period.controller.state
    sp, sst, logs = period.supervisor.params, period.supervisor.state, period.logs
    rows, rp = period.reference, period.robot
    vhat, Ts, qm, X, link = period.vhat, period.Ts, period.qm, period.X, period.link
    tau_prev, tau_cmd, tau_out = period.tau_prev, period.tau_cmd, period.tau_out
    log_ostate, log_cstate = logs.observer_state, logs.controller_state
    n = qm.shape[0]
    ref = rows[min(k, rows.shape[0] - 1)]
    if fresh or k == 0:
        joint_angles(counts, period.joint_per_count, period.direction, period.offset, qm)
        if k > 0 and link[1] > 0.0:
            _catch_up(counter - link[0], qm, link, rp, obs_step, op, ostate, tau_prev, ref, vhat)
        link[0], link[1] = counter, 1.0
        for i in range(n):
            link[2 + i] = qm[i]
    else:  # no new sample: the measurement goes on along the estimate instead of standing still
        for i in range(n):
            qm[i] += vhat[i] * Ts
    control_period(k, counter, k > 0 and fresh, qm, fresh, late, operator, ref, tau_prev, rp, obs_step, op,
                   ostate, vhat, ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out)
    for i in range(n):
        tau_prev[i] = tau_out[i]
        logs.q_m[row, i] = qm[i]
        logs.qdot_hat[row, i] = vhat[i]
        logs.tau_all[row, i] = tau_cmd[i]
        logs.tau_all[row, n + i] = tau_out[i]
    for j in range(log_ostate.shape[1]):
        log_ostate[row, j] = ostate[j]
    for j in range(log_cstate.shape[1]):
        log_cstate[row, j] = cstate[j]
    logs.supervisor_mode[row] = sst[0]
    stream_record(ring, row, counter, fresh, sst[0], period.facts, qm, vhat, tau_cmd, tau_out, ref,
                  log_ostate.shape[1], ostate, log_cstate.shape[1], cstate)
    return int(sst[0])



RECORD_FIXED = ("row", "phase", "counter", "fresh", "supervisor_mode", "lateness", "compute", "io")
"""The first words of a period's record (after its sequence number); then ``q_m``, ``qdot_hat``,
``tau_cmd``, ``tau``, ``q_d``, ``qdot_d`` (n each), ``X_d`` (m), the observer's and the controller's
states (as wide as the ring's layout words 0 and 1 say, zero beyond a phase's own)."""


def record_signals(n: int, m: int, observer_width: int, controller_width: int) -> dict[str, list[int]]:
    """Where each signal is in a period's record: ``{name: [first word, columns (None: 1-D)]}``.

    Parameters
    ----------
    n, m : int
        Joints; task coordinates.
    observer_width, controller_width : int
        The states' widths (the widest phase's).
    """
    out, at = {}, 1
    for name in RECORD_FIXED:
        out[name], at = [at, None], at + 1
    widths = (("q_m", n), ("qdot_hat", n), ("tau_cmd", n), ("tau", n), ("q_d", n), ("qdot_d", n), ("X_d", m),
              ("observer_state", observer_width), ("controller_state", controller_width))
    for name, width in widths:
        out[name], at = [at, width], at + width
    return out


@njit(inline="always")
def stream_record(ring, row, counter, fresh, mode, facts, qm, vhat, tau_cmd, tau_out, ref, wo, ostate, wc,
                  cstate):
    """The period's one fixed record into the telemetry ring (:func:`record_signals`'s layout), or
    nothing if the ring is off or full (then the drop is counted): stores only.

    Parameters
    ----------
    ring : ndarray of float64
        The telemetry ring (:mod:`pkmctl.telemetry.ring`).
    row, counter : int
        The row of the session's logs; the robot's counter of the sample read.
    fresh : bool
        Whether the period had a fresh sample (stored as 1.0 or 0.0).
    mode : float
        The supervisor's mode after the period.
    facts : ndarray, shape (4,)
        The phase, the wake-up lateness (s), the previous period's compute and I/O times (s).
    qm, vhat : ndarray, shape (n,)
        Joint angles (rad) and velocity estimate (rad/s).
    tau_cmd, tau_out : ndarray, shape (n,)
        The controller's command and the torque sent (N·m).
    ref : ndarray, shape (3n + 3m,)
        The period's reference row (:data:`pkmctl.kernels.REFERENCE_ROW`); its ``q_d`` (rad),
        ``qdot_d`` (rad/s) and ``X_d`` (m) are stored.
    wo, ostate : int, ndarray
        How many of the observer's state words to store (the rest of the layout's width is zero); the
        observer's state.
    wc, cstate : int, ndarray
        The same for the controller's state.
    """
    base = _ring.reserve(ring)
    if base < 0:
        return
    n = qm.shape[0]
    m = (ref.shape[0] - 3 * n) // 3
    ring[base], ring[base + 1], ring[base + 2] = row, facts[0], counter
    ring[base + 3], ring[base + 4] = 1.0 if fresh else 0.0, mode
    ring[base + 5], ring[base + 6], ring[base + 7] = facts[1], facts[2], facts[3]
    at = base + len(RECORD_FIXED)
    for i in range(n):
        ring[at + i], ring[at + n + i], ring[at + 2 * n + i] = qm[i], vhat[i], tau_cmd[i]
        ring[at + 3 * n + i], ring[at + 4 * n + i], ring[at + 5 * n + i] = tau_out[i], ref[i], ref[n + i]
    at += 6 * n
    for j in range(m):
        ring[at + j] = ref[3 * n + j]
    at += m
    width = _ring.load_word(ring, _ring.W_LAYOUT)
    for j in range(width):
        ring[at + j] = ostate[j] if j < wo else 0.0
    at += width
    for j in range(_ring.load_word(ring, _ring.W_LAYOUT + 1)):
        ring[at + j] = cstate[j] if j < wc else 0.0
    _ring.commit(ring)


@njit(inline="always")
def _catch_up(gap, qm, link, rp, obs_step, op, ostate, tau_prev, ref, vhat):
    """The observer steps of the robot periods between the last fresh sample and this one but the
    last (which the period itself runs), on the interpolated samples."""
    n = qm.shape[0]
    extra = int(min(max(gap - 1.0, 0.0), MAX_CATCH_UP))
    for j in range(1, extra + 1):
        f = j / gap
        for i in range(n):
            link[2 + n + i] = link[2 + i] + f * (qm[i] - link[2 + i])
        obs_step(rp, op, ostate, link[2 + n:], tau_prev, ref, vhat)


with warnings.catch_warnings():  # Numba calls reading a step out of a bundle "experimental": said once, here
    warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
    rt_period = kernel(types.int64(types.int64, types.int64, types.int64, types.int64[::1], types.boolean,
                                   types.boolean, types.boolean, PERIOD, types.float64[::1]))(rt_period)
