"""The compiled sampled-data closed loop (:func:`closed_loop`, and :func:`closed_loop_batch` for many
runs at once) and the plant's fixed-step RK4 integration over a period with the torque held
(:func:`rk4_step`, :func:`integrate_period`, :func:`step_plant`, :func:`integrate_held`). The
sample semantics, and the Python side that prepares and runs it, are :mod:`pkmctl.loop`'s.
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np
from numba import njit, prange, types
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.experimental import structref

from pkmctl.bundles import LOOP, LOOPS, run_of
from pkmctl.compiler import kernel
from pkmctl.kernels import (
    PLANT_DERIV,
)
from pkmctl.period import control_period_aux
from pkmctl.plant.auxiliary import AuxPacked, read_aux
from pkmctl.plant.sensors import read_angle, start_encoder
from pkmctl.supervisor import STOPPED as SUPERVISOR_STOPPED
from pkmctl.supervisor import TORQUE_OFF as SUPERVISOR_TORQUE_OFF

__all__ = [
    "BATCH_SIGNATURE",
    "BOUND_DERIV",
    "BoundDeriv",
    "BoundDerivType",
    "INVALID_CONFIGURATION",
    "LOOP_SIGNATURE",
    "NON_FINITE",
    "OK",
    "STOPPED",
    "bind_deriv",
    "closed_loop",
    "closed_loop_batch",
    "integrate_held",
    "integrate_period",
    "rk4_step",
    "step_plant",
]


OK, NON_FINITE, INVALID_CONFIGURATION, STOPPED = 0, 1, 2, 3


_V = types.float64[::1]


_M = types.float64[:, ::1]


_I = types.int64


LOOP_SIGNATURE = types.UniTuple(types.int64, 3)(LOOP)
"""``closed_loop(loop) -> (status, k, code)``."""


@njit(inline="always")
def _plant(plant):
    """A :class:`~pkmctl.bundles.Plant`'s fields, once."""
    return plant.deriv, plant.sense, plant.check, plant.params, plant.state


@njit(inline="always")
def _role(role):
    """A :class:`~pkmctl.bundles.Role`'s fields, once."""
    return role.step, role.params, role.state


@kernel
def rk4_step(deriv, pp, x, tau, h, k1, k2, k3, k4, tmp):
    """One classical RK4 step of ``ẋ = deriv(x, τ)`` with ``τ`` held; updates ``x`` in place.

    Parameters
    ----------
    deriv : PLANT_DERIV
        The plant's derivative, ``deriv(pp, x, tau, dx)``.
    pp : ndarray
        The plant's parameters.
    x : ndarray
        The plant's state, advanced in place by one step.
    tau : ndarray
        The plant's input held over the step (joint torques, N·m, then any auxiliary commands).
    h : float
        Step, s.
    k1, k2, k3, k4, tmp : ndarray
        Work arrays of the state's size (the four stages and the intermediate state).
    """
    nx = x.shape[0]
    deriv(pp, x, tau, k1)
    for j in range(nx):
        tmp[j] = x[j] + 0.5 * h * k1[j]
    deriv(pp, tmp, tau, k2)
    for j in range(nx):
        tmp[j] = x[j] + 0.5 * h * k2[j]
    deriv(pp, tmp, tau, k3)
    for j in range(nx):
        tmp[j] = x[j] + h * k3[j]
    deriv(pp, tmp, tau, k4)
    for j in range(nx):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


def closed_loop(loop):
    """Run ``loop.reference.shape[0]`` sampling periods; returns ``(status, k, code)``.

    ``status`` is :data:`OK`, :data:`NON_FINITE`, :data:`INVALID_CONFIGURATION` (then ``code`` is
    the robot's status code) or :data:`STOPPED` (the supervisor, acting, brought the robot to rest);
    ``k`` is the period at which the run stopped (N when it completed). The observer's, the
    controller's, the vibration stage's and the supervisor's states and the noise generator in
    ``loop.aux`` are advanced in place. ``logs.tau_all`` holds the controller's command (after the
    vibration stage) in its first n columns and the applied torque in the last n;
    ``logs.supervisor_mode`` the supervisor's mode; ``loop_logs.aux`` the ``p`` auxiliary commands then
    the ``a`` auxiliary measurements (:mod:`pkmctl.plant.auxiliary`); ``loop_logs.X_measured`` the
    supervisor's ``DGM(q_m)`` of the period (valid where it checked: :func:`measured_positions`).

    Parameters
    ----------
    loop : Loop
        The run (:func:`pkmctl.bundles.new_loop`): the plant, the observer, the controller, the
        vibration-control stage and the supervisor (each its step, parameters and state), the logs, the
        nominal robot, the reference rows (``N`` of them set the run's length), the initial estimate, the
        torque limits, the encoder, the auxiliary channels and the settings. Its components' states are
        advanced in place; the plant's initial state is not modified. Its fields are read once, before
        the first period: a field read costs a reference count, which a period must not pay.
    """
    deriv, sense, check, pp, x0 = _plant(loop.plant)
    obs_step, op, ostate = _role(loop.observer)
    ctrl_step, cp, cstate = _role(loop.controller)
    vib_step, vp, vstate = _role(loop.vibration)
    sp, sst = loop.supervisor.params, loop.supervisor.state
    logs, more = loop.logs, loop.loop_logs
    log_qm, log_vhat, log_tau, log_mode = logs.q_m, logs.qdot_hat, logs.tau_all, logs.supervisor_mode
    log_ostate, log_cstate = logs.observer_state, logs.controller_state
    log_x, log_aux, log_vstate, log_X = more.x, more.aux, more.vibration_state, more.X_measured
    rp, ref, vhat0, tau_max = loop.robot, loop.reference, loop.vhat0, loop.tau_max
    enc, aux, Ts, substeps = loop.encoder, loop.aux, loop.Ts, loop.substeps
    delay, oracle, compute_delay = loop.delay, loop.oracle, loop.compute_delay
    n = vhat0.shape[0]
    nx = x0.shape[0]
    m = (ref.shape[1] - 3 * n) // 3
    p, a = int(aux[AuxPacked.N_CMD]), int(aux[AuxPacked.N_MEAS])
    stage = aux[AuxPacked.STAGE] > 0.0
    x = x0.copy()
    y = np.empty(2 * n + a)
    qm = np.empty(n)
    vhat = vhat0.copy()
    tau_cmd, tau_out, X = np.empty(n), np.empty(n), np.zeros(m)  # X: zeros where the supervisor is off
    y_aux, u_aux, u_in = np.empty(a), np.zeros(p), np.empty(n + p)
    tau_sat_prev = np.zeros(n)
    buffer = np.zeros((delay + 1, n))
    previous = np.zeros(n + p)  # the input applied at the end of the previous period
    k1, k2, k3, k4, tmp = (np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx))
    h = Ts / substeps
    h_late, h_new = compute_delay * Ts / substeps, (1.0 - compute_delay) * Ts / substeps
    steps = ref.shape[0]
    start_encoder(enc)
    for k in range(steps):
        for j in range(nx):
            if not math.isfinite(x[j]):
                return NON_FINITE, k, 0
        code = check(pp, x)
        if code != 0:
            return INVALID_CONFIGURATION, k, code
        sense(pp, x, y)
        for i in range(n):
            qm[i] = read_angle(enc, y[i])
        for j in range(a):
            y_aux[j] = read_aux(aux, j, y[2 * n + j])
        r = ref[k]
        if oracle:
            for i in range(n):
                vhat[i] = y[n + i]
        control_period_aux(k, k, k > 0 and not oracle, qm, True, False, False, r, tau_sat_prev, rp, obs_step,
                           op, ostate, vhat, ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out, stage,
                           vib_step, vp, vstate, y_aux, u_aux)
        slot = k % (delay + 1)
        for i in range(n):
            sat = min(max(tau_out[i], -tau_max[i]), tau_max[i])
            tau_sat_prev[i] = sat
            buffer[slot, i] = sat
        applied = buffer[(k + 1) % (delay + 1)] if delay > 0 else buffer[slot]
        if p > 0:  # the plant's input: the applied torques, then the auxiliary commands
            for i in range(n):
                u_in[i] = applied[i]
            for j in range(p):
                u_in[n + j] = u_aux[j]
            applied = u_in
        for j in range(nx):
            log_x[k, j] = x[j]
        for i in range(n):
            log_qm[k, i] = qm[i]
            log_vhat[k, i] = vhat[i]
            log_tau[k, i] = tau_cmd[i]
            log_tau[k, n + i] = applied[i]
        for j in range(log_ostate.shape[1]):  # the logged part; a step's working memory is not
            log_ostate[k, j] = ostate[j]
        for j in range(log_cstate.shape[1]):
            log_cstate[k, j] = cstate[j]
        for j in range(p):
            log_aux[k, j] = u_aux[j]
        for j in range(a):
            log_aux[k, p + j] = y_aux[j]
        for j in range(log_vstate.shape[1]):
            log_vstate[k, j] = vstate[j]
        log_mode[k] = sst[0]
        for j in range(m):
            log_X[k, j] = X[j]
        if sst[0] == SUPERVISOR_STOPPED or sst[0] == SUPERVISOR_TORQUE_OFF:
            return STOPPED, k + 1, 0
        if compute_delay > 0.0:  # the previous torque still acts until the new one is computed
            for _ in range(substeps):
                rk4_step(deriv, pp, x, previous, h_late, k1, k2, k3, k4, tmp)
            for _ in range(substeps):
                rk4_step(deriv, pp, x, applied, h_new, k1, k2, k3, k4, tmp)
            for i in range(n + p):
                previous[i] = applied[i]
        else:
            for _ in range(substeps):
                rk4_step(deriv, pp, x, applied, h, k1, k2, k3, k4, tmp)
    return OK, steps, 0


with warnings.catch_warnings():  # Numba calls reading a step out of a bundle "experimental": said once, here
    warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
    closed_loop = kernel(LOOP_SIGNATURE)(closed_loop)


BATCH_SIGNATURE = types.void(LOOPS, types.int64[:, ::1])
"""``closed_loop_batch()(loops, status)``."""


def _closed_loop_batch(loops, STATUS):
    """:func:`closed_loop` for a batch of runs that share their components' kinds and shapes.

    ``loops`` is a :data:`~pkmctl.bundles.LOOPS`: every array that differs between runs has the run
    along its first axis; runs are spread over Numba's threads (``prange``), so one call costs one
    dispatch however many runs it holds. ``STATUS[r] = (status, k, code)`` of run ``r``.
    """
    for r in prange(STATUS.shape[0]):
        st, k, code = closed_loop(run_of(loops, r))
        STATUS[r, 0], STATUS[r, 1], STATUS[r, 2] = st, k, code


@functools.cache
def closed_loop_batch():
    """The compiled :func:`_closed_loop_batch`, loaded on first use.

    Loading a parallel kernel starts Numba's thread pool, so it is not done at import: a process that
    only runs single simulations (the command line, the simulated robot, the runtime) neither pays
    for the pool nor carries it into a ``fork()`` (the OpenMP layer kills a forked child that uses a
    pool its parent started). Numba calls the first-class function type "experimental" when it
    compiles the batch (once, into the on-disk cache): said here, not to every user.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
        return njit(BATCH_SIGNATURE, cache=True, parallel=True)(_closed_loop_batch)


@kernel(types.void(types.FunctionType(PLANT_DERIV), _V, _V, _V, types.float64, types.int64,
                   _V, _V, _V, _V, _V))
def integrate_period(deriv, pp, x, tau, h, substeps, k1, k2, k3, k4, tmp):
    """``substeps`` steps of :func:`rk4_step` of ``h`` s with ``tau`` held; ``x`` in place.

    The plant's ``deriv`` comes in as a first-class function of type ``PLANT_DERIV``, as in
    :func:`closed_loop`, so that this kernel is compiled once, into the cache, for every plant (a
    kernel typed by the plant's dispatcher would be compiled again in every new process). From
    Python, call :func:`step_plant` with the derivative bound once: the conversion of a dispatcher
    argument costs about 30 µs per call.

    Parameters
    ----------
    deriv : PLANT_DERIV
        The plant's derivative.
    pp : ndarray
        The plant's parameters.
    x : ndarray
        The plant's state, advanced in place.
    tau : ndarray
        The plant's input held over the steps (joint torques, N·m, then any auxiliary commands).
    h : float
        Step, s.
    substeps : int
        Steps.
    k1, k2, k3, k4, tmp : ndarray
        Work arrays of the state's size.
    """
    for _ in range(substeps):
        rk4_step(deriv, pp, x, tau, h, k1, k2, k3, k4, tmp)


@structref.register
class BoundDerivType(types.StructRef):
    """Numba type of :class:`BoundDeriv`."""

    def preprocess_fields(self, fields):
        """The fields with literal types widened, so every bound derivative has one Numba type.

        Parameters
        ----------
        fields : sequence of (str, numba type)
            The struct's field names and types.
        """
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class BoundDeriv(structref.StructRefProxy):
    """A plant's derivative bound once as a first-class function value (see :func:`bind_deriv`)."""


structref.define_proxy(BoundDeriv, BoundDerivType, ["deriv"])


BOUND_DERIV = BoundDerivType([("deriv", types.FunctionType(PLANT_DERIV))])


@kernel(BOUND_DERIV(types.FunctionType(PLANT_DERIV)))
def _bind_deriv(deriv):
    bound = structref.new(BOUND_DERIV)
    bound.deriv = deriv
    return bound


def bind_deriv(deriv) -> BoundDeriv:
    """``deriv`` (a ``PLANT_DERIV`` kernel) bound once, for :func:`step_plant`.

    Passing the plant's dispatcher to :func:`integrate_period` from Python converts it to a
    first-class function on every call (about 30 µs); bound, a simulated robot's period costs a few
    microseconds.

    Parameters
    ----------
    deriv : numba dispatcher
        The plant's derivative.
    """
    return _bind_deriv(deriv)


@kernel(types.void(BOUND_DERIV, _V, _V, _V, types.float64, types.int64, _V, _V, _V, _V, _V))
def step_plant(bound, pp, x, tau, h, substeps, k1, k2, k3, k4, tmp):
    """:func:`integrate_period` with the derivative of :func:`bind_deriv` (same arguments after it).

    Parameters
    ----------
    bound : BoundDeriv
        The plant's derivative, bound by :func:`bind_deriv`.
    pp : ndarray
        The plant's parameters.
    x : ndarray
        The plant's state, advanced in place.
    tau : ndarray
        The plant's input held over the steps (joint torques, N·m, then any auxiliary commands).
    h : float
        Step, s.
    substeps : int
        Steps.
    k1, k2, k3, k4, tmp : ndarray
        Work arrays of the state's size.
    """
    integrate_period(bound.deriv, pp, x, tau, h, substeps, k1, k2, k3, k4, tmp)


def integrate_held(deriv, pp, x0, tau, Ts, substeps):
    """Open-loop replay: integrate the plant over periods with the inputs ``tau`` held.

    Used to check the integrator against SciPy and to measure the integration error of a substep
    count.

    Parameters
    ----------
    deriv : PLANT_DERIV
        The plant's derivative.
    pp : ndarray
        The plant's parameters.
    x0 : array_like
        The initial state.
    tau : array_like, shape (N, n)
        The input of each period (joint torques, N·m, then any auxiliary commands).
    Ts : float
        Period, s.
    substeps : int
        RK4 steps per period.

    Returns
    -------
    ndarray, shape (N, nx)
        The state at the start of every period.
    """
    x = np.array(x0, dtype=float)
    return _integrate_held(deriv, np.ascontiguousarray(pp, dtype=float), x,
                           np.ascontiguousarray(tau, dtype=float), float(Ts), int(substeps))


@kernel(_M(types.FunctionType(PLANT_DERIV), _V, _V, _M, types.float64, types.int64))
def _integrate_held(deriv, pp, x, tau, Ts, substeps):
    nx = x.shape[0]
    out = np.empty((tau.shape[0], nx))
    k1, k2, k3, k4, tmp = (np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx))
    h = Ts / substeps
    for k in range(tau.shape[0]):
        out[k] = x
        integrate_period(deriv, pp, x, tau[k], h, substeps, k1, k2, k3, k4, tmp)
    return out
