"""The sampled-data closed loop: the one place that wires plant, encoder, observer, controller.

Sample semantics (also in ``docs/sample-semantics.md``). At ``t_k = k·T_s``, for k = 0 … N−1:

1. the encoder samples the plant: ``q_m,k = Δ·round(q_k/Δ)`` (``Δ = 0``: ideal sensor);
2. the observer updates with ``q_m,k`` and the saturated torque of the previous period
   ``τ^s_{k−1}`` and returns ``q̇̂_k`` (at k = 0 the observer is not stepped: ``q̇̂_0`` is its
   initial estimate, the known rest state); an oracle instead copies the true rates;
3. the controller computes ``τ_k`` from ``q_m,k``, ``q̇̂_k`` and the reference row at ``t_k``;
4. the vibration-control stage, when the scenario has one, reads the auxiliary measurements (the
   platform accelerometer, noisy and clipped to its range, :func:`pkmctl.plant.auxiliary.read_aux`),
   may add elastic feedback to ``τ_k`` and writes the auxiliary commands (the piezo amplifiers' input
   voltages), which are applied at once, held over the period;
5. the actuator saturates the torque to ``±τ_max`` and applies it after ``delay`` periods; the applied
   torque is held constant (zero-order hold) over ``[t_k, t_{k+1})``;
6. the plant is integrated over the period with fixed-step RK4 (``substeps`` steps), its input the
   applied torques followed by the auxiliary commands (just the torques without them).

Logs are at the sampling rate and hold the values at ``t_k`` (before step 5). Every component is a
first-class compiled function of the types in :mod:`pkmctl.kernels`, so the loop is compiled once and
cached; the per-period path contains no Python. The loop stops early when the plant state becomes
non-finite or leaves the valid configurations, and returns when and why.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit, prange, types
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.experimental import structref

from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.kernels import (
    CONTROLLER_STEP,
    OBSERVER_STEP,
    PLANT_CHECK,
    PLANT_DERIV,
    PLANT_SENSE,
    VIBRATION_STEP,
)
from pkmctl.period import control_period_aux
from pkmctl.plant.auxiliary import NO_AUX, AuxPacked, read_aux
from pkmctl.plant.sensors import read_angle, start_encoder
from pkmctl.run import assemble_run
from pkmctl.schema import derived
from pkmctl.supervisor import STOPPED as SUPERVISOR_STOPPED
from pkmctl.supervisor import TORQUE_OFF as SUPERVISOR_TORQUE_OFF

__all__ = [
    "BATCH_SIGNATURE", "BOUND_DERIV", "BoundDeriv", "BoundDerivType", "INVALID_CONFIGURATION",
    "LOOP_SIGNATURE", "NON_FINITE", "OK", "PreparedRun", "STOPPED", "bind_deriv", "built", "check_memory",
    "closed_loop", "closed_loop_batch", "command_delay", "divergence", "estimate_memory", "integrate_held",
    "integrate_period", "loop_arguments", "model_robot", "nominal_robot", "prepare", "rk4_step",
    "run_batch", "run_compiled", "simulate", "step_plant"
]

OK, NON_FINITE, INVALID_CONFIGURATION, STOPPED = 0, 1, 2, 3

_V = types.float64[::1]
_M = types.float64[:, ::1]
_I = types.int64
LOOP_SIGNATURE = types.UniTuple(types.int64, 3)(
    types.FunctionType(PLANT_DERIV), types.FunctionType(PLANT_SENSE),
    types.FunctionType(PLANT_CHECK), _V, _V, _V,
    types.FunctionType(OBSERVER_STEP), _V, _V, _V,
    types.FunctionType(CONTROLLER_STEP), _V, _V, _V, _V,
    _M, types.float64, _I, _V, _I, _V, _I, types.float64,
    _M, _M, _M, _M, _M, _M, _V,
    types.FunctionType(VIBRATION_STEP), _V, _V, _V, _M, _M, _M,
)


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


@kernel(LOOP_SIGNATURE)
def closed_loop(deriv, sense, check, pp, x0, rp,
                obs_step, op, ostate, vhat0,
                ctrl_step, cp, cstate, sp, sst,
                ref, Ts, substeps, tau_max, delay, enc, oracle, compute_delay,
                log_x, log_qm, log_vhat, log_tau, log_ostate, log_cstate, log_mode,
                vib_step, vp, vstate, aux, log_aux, log_vstate, log_X):
    """Run ``ref.shape[0]`` sampling periods; returns ``(status, k, code)``.

    ``status`` is :data:`OK`, :data:`NON_FINITE`, :data:`INVALID_CONFIGURATION` (then ``code`` is
    the robot's status code) or :data:`STOPPED` (the supervisor, acting, brought the robot to rest);
    ``k`` is the period at which the run stopped (N when it completed). ``ostate``, ``cstate``,
    ``vstate``, the supervisor's ``sst`` and the noise generator in ``aux`` are advanced in place.
    ``log_tau`` holds the controller's command (after the vibration stage) in its first n columns and
    the applied torque in the last n; ``log_mode`` the supervisor's mode; ``log_aux`` the ``p``
    auxiliary commands then the ``a`` auxiliary measurements (``aux``, :mod:`pkmctl.plant.auxiliary`);
    ``log_X`` the supervisor's ``DGM(q_m)`` of the period (valid where it checked:
    :func:`measured_positions`).

    Parameters
    ----------
    deriv, sense, check : PLANT_DERIV, PLANT_SENSE, PLANT_CHECK
        The plant's derivative, its sensed vector and its validity check (:mod:`pkmctl.kernels`).
    pp : ndarray
        The plant's parameters (the truth, payload included).
    x0 : ndarray, shape (nx,)
        The plant's initial state, ``[q (rad), q̇ (rad/s), ...]``; not modified.
    rp : ndarray
        The packed nominal robot (what the observer, controller and supervisor believe).
    obs_step : OBSERVER_STEP
        The velocity observer's step.
    op, ostate : ndarray
        The observer's parameters and state (advanced in place).
    vhat0 : ndarray, shape (n,)
        The observer's estimate at k = 0, rad/s.
    ctrl_step : CONTROLLER_STEP
        The controller's step.
    cp, cstate : ndarray
        The controller's parameters and state (advanced in place).
    sp, sst : ndarray
        The supervisor's parameters and state (``sst[0]`` its mode; advanced in place).
    ref : ndarray, shape (N, 3n + 3m)
        The reference rows (:data:`pkmctl.kernels.REFERENCE_ROW`), one per period; N sets the run's length.
    Ts : float
        Sampling period, s.
    substeps : int
        RK4 steps per period.
    tau_max : ndarray, shape (n,)
        Actuator torque limit per joint, N·m.
    delay : int
        Periods between a saturated torque and its application (``plant.delay_samples``).
    enc : ndarray
        The encoder's parameters (:class:`pkmctl.plant.sensors.EncoderPacked`), angles in joint rad.
    oracle : int
        1: the velocity estimate is the plant's true joint rate (the observer is not stepped).
    compute_delay : float
        Fraction of the period during which the previous input still acts (0: none).
    log_x : ndarray, shape (N, nx)
        Out: the plant state at ``t_k``.
    log_qm, log_vhat : ndarray, shape (N, n)
        Out: the measured joint angles, rad, and the velocity estimate, rad/s.
    log_tau : ndarray, shape (N, 2n)
        Out: the commanded torque then the applied torque, N·m.
    log_ostate, log_cstate : ndarray, shape (N, logged)
        Out: the logged part of the observer's and the controller's state.
    log_mode : ndarray, shape (N,)
        Out: the supervisor's mode.
    vib_step : VIBRATION_STEP
        The vibration-control stage's step (run only when ``aux`` enables the stage).
    vp, vstate : ndarray
        The vibration stage's parameters and state (advanced in place).
    aux : ndarray
        The auxiliary channels (:class:`pkmctl.plant.auxiliary.AuxPacked`); its noise generator
        advances in place.
    log_aux : ndarray, shape (N, p + a)
        Out: the auxiliary commands then the auxiliary measurements.
    log_vstate : ndarray, shape (N, logged)
        Out: the logged part of the vibration stage's state.
    log_X : ndarray, shape (N, m)
        Out: the supervisor's measured task position ``DGM(q_m)`` (m, rad for orientations).
    """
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


_T = types.float64[:, :, ::1]
BATCH_SIGNATURE = types.void(
    types.FunctionType(PLANT_DERIV), types.FunctionType(PLANT_SENSE),
    types.FunctionType(PLANT_CHECK), _M, _M, _M,
    types.FunctionType(OBSERVER_STEP), _M, _M, _M,
    types.FunctionType(CONTROLLER_STEP), _M, _M, _M, _M,
    _T, types.float64, _I, _M, _I, _M, _I, types.float64,
    _T, _T, _T, _T, _T, _T, _M,
    types.FunctionType(VIBRATION_STEP), _M, _M, _M, _T, _T, _T, types.int64[:, ::1],
)


def _closed_loop_batch(deriv, sense, check, PP, X0, RP, obs_step, OP, OS, VHAT0, ctrl_step, CP, CS, SP, SST,
                       REFS, Ts, substeps, TAU_MAX, delay, ENC, oracle, compute_delay,
                       LX, LQM, LV, LTAU, LOS, LCS, LMODE, vib_step, VP, VS, AUX, LAUX, LVS, LXM, STATUS):
    """:func:`closed_loop` for a batch of runs that share their components' kinds and shapes.

    Every argument that differs between runs has the run along its first axis; runs are spread
    over Numba's threads (``prange``), so one call costs one dispatch however many runs it holds.
    ``STATUS[r] = (status, k, code)`` of run ``r``.
    """
    for r in prange(PP.shape[0]):
        st, k, code = closed_loop(deriv, sense, check, PP[r], X0[r], RP[r], obs_step, OP[r], OS[r], VHAT0[r],
                                  ctrl_step, CP[r], CS[r], SP[r], SST[r], REFS[r], Ts, substeps, TAU_MAX[r],
                                  delay, ENC[r], oracle, compute_delay, LX[r], LQM[r], LV[r], LTAU[r],
                                  LOS[r], LCS[r], LMODE[r], vib_step, VP[r], VS[r], AUX[r], LAUX[r], LVS[r],
                                  LXM[r])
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


_WHY = {NON_FINITE: "the plant state became non-finite"}

_FLOATS_PER_PERIOD = (16, 10, 27)
"""Upper bound of the float64 values one period keeps, ``a + b·m + c·n`` (m task axes, n joints): the
reference (task and joint space), the loop's logs (plant state ≤ 4n, observer state ≤ 3n,
controller state ≤ n + 2, the measured task position m), the Run's task-space signals and the
metrics' temporaries."""


def nominal_robot(scenario):
    """``scenario.robot.robot()``, built once per robot section (the robot is immutable: a sweep's
    points share it).

    Parameters
    ----------
    scenario : Scenario
        Its ``[robot]`` section builds the robot.
    """
    return derived(scenario.robot, "_robot", scenario.robot.robot)


def estimate_memory(scenario) -> tuple[float, float]:
    """``(periods, bytes)`` a simulation of ``scenario`` allocates, estimated from its size alone.

    Parameters
    ----------
    scenario : Scenario
        Its robot (joints and task axes), ``trajectory.total_time`` (s) and ``simulation.Ts`` (s).
    """
    robot = nominal_robot(scenario)
    periods = scenario.trajectory.total_time / scenario.simulation.Ts
    a, b, c = _FLOATS_PER_PERIOD
    per_period = 8 * (a + b * len(robot.axes) + c * robot.n_joints)
    return periods, 1.25 * periods * per_period


def check_memory(scenario) -> None:
    """Refuse, before allocating, a run estimated above ``simulation.memory_limit_mb``.

    Parameters
    ----------
    scenario : Scenario
        The run to check (:func:`estimate_memory`), with its limit in MiB.

    Raises
    ------
    ResourceError
        With the estimate, the run's length and the limit.
    """
    from pkmctl.errors import ResourceError

    periods, need = estimate_memory(scenario)
    limit = scenario.simulation.memory_limit_mb
    if need / 2**20 > limit:
        raise ResourceError(
            f"run {scenario.name!r} would need about {need / 2**20:,.0f} MiB for {periods:,.0f} periods "
            f"({scenario.trajectory.total_time:g} s at Ts = {scenario.simulation.Ts:g} s), above "
            f"simulation.memory_limit_mb = {limit:g}; shorten it or raise the limit with "
            "--set simulation.memory_limit_mb=...")


@dataclass(frozen=True)
class PreparedRun:
    """Everything the compiled loop needs for one scenario, built outside the per-period path.

    Parameters
    ----------
    scenario : Scenario
        The scenario it was built from.
    robot : Robot
        The nominal robot: what the controller and the observer believe.
    reference : Reference
        The sampled reference, task and joint space.
    plant : Plant
        The simulated robot (the truth, payload included).
    observer : Component
        The velocity observer.
    vhat0 : ndarray, shape (n,)
        The observer's estimate at k = 0, rad/s.
    controller : Component
        The controller.
    delta : float
        Encoder resolution at the joint, rad (0: ideal sensor).
    encoder : ndarray
        The encoder's parameters (:class:`pkmctl.plant.sensors.EncoderPacked`).
    tau_max : ndarray, shape (n,)
        Actuator torque limit per joint, N·m.
    supervisor : tuple of ndarray
        The supervisor's parameters and initial state (:mod:`pkmctl.supervisor`).
    vibration : Component
        The vibration-control stage (``VIBRATION_STEP``); the no-op of ``[vibration] kind = "none"``
        by default.
    aux : ndarray
        The auxiliary channels (:func:`pkmctl.plant.auxiliary.aux_channels`): how many commands and
        measurements, their noise and ranges, whether the stage runs; none by default.
    """

    scenario: object
    robot: object
    reference: object
    plant: object
    observer: object
    vhat0: np.ndarray
    controller: object
    delta: float
    encoder: np.ndarray
    tau_max: np.ndarray
    supervisor: tuple
    vibration: object = None
    aux: np.ndarray = dataclasses.field(default_factory=NO_AUX.copy)

    def __post_init__(self) -> None:
        if self.vibration is None:
            from pkmctl.vibration import NO_VIBRATION

            object.__setattr__(self, "vibration", NO_VIBRATION)

    @property
    def aux_counts(self) -> tuple[int, int]:
        """``(p, a)``: auxiliary commands and auxiliary measurements."""
        return int(self.aux[AuxPacked.N_CMD]), int(self.aux[AuxPacked.N_MEAS])

    @property
    def n(self) -> int:
        """Joints."""
        return self.vhat0.size

    @property
    def periods(self) -> int:
        """Sampling periods of the run."""
        return self.reference.t.size

    def replace(self, **changes) -> PreparedRun:
        """A copy with some parts replaced (e.g. another controller on the same plant).

        Parameters
        ----------
        **changes
            New values of fields, by name (``controller=...``).
        """
        return dataclasses.replace(self, **changes)

    def logs(self, runs: int | None = None) -> dict[str, np.ndarray]:
        """Zeroed log arrays for this run (or a leading batch axis of ``runs``).

        Parameters
        ----------
        runs : int, optional
            Length of a leading batch axis; None: a single run's logs.
        """
        lead = () if runs is None else (runs,)
        N, n = self.periods, self.n
        return {"x": np.zeros((*lead, N, self.plant.state0.size)), "q_m": np.zeros((*lead, N, n)),
                "qdot_hat": np.zeros((*lead, N, n)), "tau_all": np.zeros((*lead, N, 2 * n)),
                "observer_state": np.zeros((*lead, N, self.observer.logged)),
                "controller_state": np.zeros((*lead, N, self.controller.logged)),
                "supervisor_mode": np.zeros((*lead, N)), "aux": np.zeros((*lead, N, sum(self.aux_counts))),
                "vibration_state": np.zeros((*lead, N, self.vibration.logged)),
                "X_measured": np.zeros((*lead, N, len(self.robot.axes)))}

    def kernels(self) -> tuple:
        """The compiled kernels, in the loop's order (they are the same for a whole batch)."""
        plant = self.plant
        return (plant.deriv, plant.sense, plant.check, self.observer.step, self.controller.step,
                self.vibration.step)

    def arrays(self) -> tuple:
        """The per-run arrays, in the loop's order (stacked along a batch axis by :func:`run_batch`)."""
        sp, sst = self.supervisor
        return (self.plant.params, self.plant.state0, self.robot.packed(), self.observer.params,
                self.observer.state0.copy(), self.vhat0, self.controller.params,
                self.controller.state0.copy(), sp, sst.copy(), self.reference.rows(), self.tau_max,
                self.encoder, self.vibration.params, self.vibration.state0.copy(), self.aux.copy())

    def settings(self) -> tuple:
        """The scalar settings, in the loop's order (shared by a batch)."""
        sc = self.scenario
        return (sc.simulation.Ts, sc.plant.substeps, sc.plant.delay_samples, int(sc.observer.oracle),
                sc.plant.compute_delay)

    def batch_key(self) -> tuple:
        """Runs with equal keys can share one compiled batch call."""
        return (tuple(id(k) for k in self.kernels()), self.settings(),
                tuple(a.shape for a in self.arrays()))

    def run(self) -> dict[str, np.ndarray]:
        """:func:`run_compiled` on this run: its raw logs (what a component that builds a prepared run,
        such as a vibration stage's identification experiment, runs it with)."""
        return run_compiled(self)


def loop_arguments(kernels: tuple, arrays: tuple, settings: tuple, logs: dict) -> tuple:
    """The arguments of :func:`closed_loop` (or, with stacked arrays, of the kernel
    :func:`closed_loop_batch` returns).

    Parameters
    ----------
    kernels : tuple
        :meth:`PreparedRun.kernels`.
    arrays : tuple
        :meth:`PreparedRun.arrays` (or each stacked along a batch axis).
    settings : tuple
        :meth:`PreparedRun.settings`.
    logs : dict of str to ndarray
        :meth:`PreparedRun.logs`, filled in place by the loop.
    """
    deriv, sense, check, obs_step, ctrl_step, vib_step = kernels
    pp, x0, rp, op, ostate, vhat0, cp, cstate, sp, sst, rows, tau_max, enc, vp, vstate, aux = arrays
    Ts, substeps, delay, oracle, compute_delay = settings
    return (deriv, sense, check, pp, x0, rp, obs_step, op, ostate, vhat0, ctrl_step, cp, cstate, sp, sst,
            rows, Ts, substeps, tau_max, delay, enc, oracle, compute_delay,
            logs["x"], logs["q_m"], logs["qdot_hat"], logs["tau_all"], logs["observer_state"],
            logs["controller_state"], logs["supervisor_mode"],
            vib_step, vp, vstate, aux, logs["aux"], logs["vibration_state"], logs["X_measured"])


def command_delay(scenario) -> int:
    """Periods between a sample and the torque computed from it acting on the simulated plant:
    ``plant.delay_samples``, one more when a computation delay holds the previous torque for part of
    the period (what the supervisor's controlled stop is checked against).

    Parameters
    ----------
    scenario : Scenario
        Its ``[plant]`` section's delays.
    """
    return int(scenario.plant.delay_samples) + (1 if scenario.plant.compute_delay > 0.0 else 0)


def prepare(scenario) -> PreparedRun:
    """Build the robot, the reference and every component of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (:func:`pkmctl.scenario.load_scenario`).

    Raises
    ------
    ResourceError
        If the run would exceed ``simulation.memory_limit_mb`` (checked before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit.
    """
    from pkmctl.plant import Encoder
    from pkmctl.plant.select import plant_of
    from pkmctl.trajectory import sample_reference
    from pkmctl.vibration.stage import attach

    check_memory(scenario)
    Ts = scenario.simulation.Ts
    truth = nominal_robot(scenario)
    robot = model_robot(scenario.model, truth)
    reference = sample_reference(scenario.trajectory, truth, Ts)
    truth = truth.with_payload(scenario.plant.payload)
    plant = plant_of(scenario, truth, reference.q[0])
    gear = scenario.robot.gear_ratio
    s = scenario.sensor
    encoder = Encoder(s.counts_per_rev, gear, s.quantize, s.noise_counts, s.interpolation_counts, s.seed)
    observer, vhat0 = built("observer", scenario.observer, robot, Ts, reference.q[0], encoder.resolution)
    supervisor = scenario.safety.build(robot, reference.q, Ts, act=scenario.safety.in_simulation == "act",
                                       resolution=encoder.resolution, command_delay=command_delay(scenario))
    prepared = PreparedRun(scenario, robot, reference, plant, observer, vhat0,
                           built("controller", scenario.controller, robot, Ts, gear), encoder.resolution,
                           encoder.packed(),
                           np.full(robot.n_joints, scenario.plant.tau_max), supervisor)
    return attach(prepared)  # the auxiliary channels and the vibration-control stage


def built(section: str, config, *args):
    """``config.build(*args)``; a component from outside pkmctl (a plugin) whose build fails, or exits,
    is refused in one line naming it (pkmctl's own components raise as they are: a failure there is a
    bug to see whole).

    Parameters
    ----------
    section : str
        The scenario section (``"controller"``, ``"observer"``).
    config : object
        The section's frozen parameters, with a ``build`` method.
    *args
        The build's arguments.
    """
    from pkmctl.errors import PkmctlError

    module = type(config).__module__
    if module.startswith("pkmctl."):
        return config.build(*args)
    try:
        return config.build(*args)
    except PkmctlError:
        raise
    except (Exception, SystemExit) as err:
        raise PkmctlError(f"{section}.kind = {config.kind!r} (the plugin module {module!r}) failed to build: "
                          f"{type(err).__name__}: {' '.join(str(err).split())}") from None


def model_robot(model, robot):
    """The robot as the controller and the observer model it: ``robot`` with the ``[model]``
    section's base parameters (``robot`` itself when the section is empty).

    Parameters
    ----------
    model : ModelConfig
        The scenario's ``[model]`` section.
    robot : Robot
        The nominal robot.

    Raises
    ------
    ScenarioError
        If a per-joint list has neither 1 nor ``n`` values, or the values are not the robot's.
    """
    from pkmctl.robots.base import with_base_parameters

    if model.is_nominal:
        return robot
    values = model.base_parameters()
    for key, value in values.items():
        if isinstance(value, list) and len(value) not in (1, robot.n_joints):
            raise ScenarioError(f"model.{key} must have 1 or {robot.n_joints} values (one per joint), "
                                f"got {len(value)}")
    try:
        return with_base_parameters(robot, values)
    except ValueError as err:
        raise ScenarioError(str(err)) from None


def run_compiled(prepared: PreparedRun) -> dict[str, np.ndarray]:
    """Run the compiled loop on a prepared run; returns the raw logs.

    Parameters
    ----------
    prepared : PreparedRun
        The run (:func:`prepare`).

    Raises
    ------
    DivergenceError
        When the run leaves the valid state space; says when and why.
    """
    logs = prepared.logs()
    arrays = prepared.arrays()
    status, k, code = closed_loop(*loop_arguments(prepared.kernels(), arrays, prepared.settings(), logs))
    if status not in (OK, STOPPED):
        raise divergence(prepared, logs, status, k, code)
    logs["supervisor_state"] = arrays[9]
    logs["periods"] = k
    return logs


def divergence(prepared: PreparedRun, logs: dict, status: int, k: int, code: int):
    """The :class:`~pkmctl.errors.DivergenceError` saying when and why a run stopped.

    Parameters
    ----------
    prepared : PreparedRun
        The run.
    logs : dict of str to ndarray
        Its raw logs, filled up to period ``k``.
    status : int
        The loop's status (:data:`NON_FINITE` or :data:`INVALID_CONFIGURATION`).
    k : int
        The period at which the loop stopped.
    code : int
        The robot's status code (with :data:`INVALID_CONFIGURATION`).
    """
    from pkmctl.errors import DivergenceError

    why = _WHY.get(status) or f"the robot's configuration {prepared.robot.status_text(code)}"
    cause = _non_finite_cause(logs, k, prepared.n)
    if cause:
        why = f"{cause}, and the plant driven by it became non-finite" if status == NON_FINITE else cause
    q = logs["x"][max(k - 1, 0), :prepared.n]
    return DivergenceError(
        f"run {prepared.scenario.name!r} diverged at t = {prepared.reference.t[k]:.4f} s (period {k}): "
        f"{why}; last valid joints q = ({', '.join(f'{v:.4g}' for v in q)}) rad")


def _non_finite_cause(logs: dict, k: int, n: int) -> str | None:
    """Which signal became non-finite first before period ``k`` (the controller's torque, the velocity
    estimate, the measurement), as words with the period; None when none did."""
    names = (("tau_all", "the controller's torque", slice(0, n)), ("qdot_hat", "the velocity estimate", None),
             ("q_m", "the measured joint angle", None))
    first = None
    for key, words, cols in names:
        a = logs[key][:k + 1] if cols is None else logs[key][:k + 1, cols]
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), words)
    if first is None:
        return None
    return (f"{first[1]} became non-finite at period {first[0]} (the supervisor's non-finite reflex trips "
            'on it with safety.in_simulation = "act"; in "monitor" the command goes through)')


def run_batch(scenarios: list) -> list:
    """Simulate many scenarios with one compiled call per group of compatible runs.

    Parameters
    ----------
    scenarios : list of Scenario
        Validated scenarios; those of equal :meth:`PreparedRun.batch_key` share a call.

    Returns
    -------
    list
        For each scenario, its :class:`~pkmctl.run.Run`, or the exception that stopped it (a
        :class:`~pkmctl.errors.PkmctlError` before simulating, ``DivergenceError`` after).
    """
    from pkmctl.errors import PkmctlError

    results: list = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    prepared: dict[int, PreparedRun] = {}
    for i, sc in enumerate(scenarios):
        try:
            _compiled_plant(sc)
            prepared[i] = prepare(sc)
        except PkmctlError as err:
            results[i] = err
            continue
        groups.setdefault(prepared[i].batch_key(), []).append(i)
    for members in groups.values():
        group = [prepared[i] for i in members]
        for i, logs, (status, k, code) in zip(members, *_run_group(group), strict=True):
            results[i] = (assemble_run(prepared[i], logs) if status in (OK, STOPPED)
                          else divergence(prepared[i], logs, status, k, code))
    return results


def _run_group(group: list[PreparedRun]) -> tuple[list[dict], np.ndarray]:
    first = group[0]
    per_run = [p.arrays() for p in group]
    arrays = tuple(np.ascontiguousarray(np.stack(col), dtype=float) for col in zip(*per_run, strict=True))
    logs = first.logs(len(group))
    status = np.zeros((len(group), 3), dtype=np.int64)
    closed_loop_batch()(*loop_arguments(first.kernels(), arrays, first.settings(), logs), status)
    per_run = [{name: arr[r] for name, arr in logs.items()} for r in range(len(group))]
    for r, run_logs in enumerate(per_run):
        run_logs["supervisor_state"], run_logs["periods"] = arrays[9][r], int(status[r, 1])
    return per_run, status


def simulate(scenario):
    """Simulate ``scenario`` in closed loop and return its :class:`~pkmctl.run.Run`.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (:func:`pkmctl.scenario.load_scenario`).

    Returns
    -------
    Run

    Raises
    ------
    ResourceError
        If the run would exceed its memory limit (before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit (before simulating).
    DivergenceError
        If the closed loop diverges (says when and why).
    """
    _compiled_plant(scenario)
    prepared = prepare(scenario)
    return assemble_run(prepared, run_compiled(prepared))


def _compiled_plant(scenario) -> None:
    """Refuse a plant this loop does not integrate: MuJoCo's runs behind the runtime's drives."""
    if scenario.plant.model == "mujoco":
        from pkmctl.errors import ScenarioError

        raise ScenarioError("plant.model = 'mujoco' runs MuJoCo behind simulated drives: use "
                            "pkmctl.simulate (pkmctl.simulation), not pkmctl.loop.simulate")
