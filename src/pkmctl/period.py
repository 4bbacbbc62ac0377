"""One control period: measurement → observer → controller → supervisor → torque, compiled.

:func:`control_period` is the one place where a period's components are called in order; the
simulated closed loop (:mod:`pkmctl.loop`) and the real-time runtime (:mod:`pkmctl.runtime`) both
run it, so a robot runs exactly the kernels a simulation runs. At period k:

1. the observer is stepped with the measurement ``q_m,k`` and the torque **sent** in the previous
   period (not at k = 0, where its estimate is the known rest state);
2. the controller computes ``τ_k`` from ``q_m,k``, ``q̇̂_k`` and the reference row at ``t_k``;
3. (:func:`control_period_aux` only) the vibration-control stage reads the auxiliary measurements
   (the platform accelerometer), may add elastic feedback to ``τ_k`` and writes the auxiliary
   commands (the piezo voltages) (``VIBRATION_STEP``, :mod:`pkmctl.kernels`);
4. the supervisor checks the period and gives the torque to send (:func:`pkmctl.supervisor.supervise`).

:func:`control_period` is :func:`control_period_aux` without step 3 (what a robot without
auxiliary channels runs); both inline the same observer and controller calls.

On a robot the measurement comes as encoder counts: :func:`joint_angles` turns them into joint
angles exactly as the simulated encoder does (``q_m = Δ·counts``).
"""

from __future__ import annotations

from numba import njit

from pkmctl.supervisor import supervise

__all__ = ["control_period", "control_period_aux", "joint_angles"]


@njit(inline="always")
def control_period(k, counter, observe, qm, fresh, late, operator, ref, tau_prev, rp, obs_step, op, ostate,
                   vhat, ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out):
    """One period of the control: the observer (if ``observe``), the controller, the supervisor.

    Parameters
    ----------
    k : int
        The period.
    counter : int
        The robot's counter of the sample ``qm`` (its period number; in a simulation, ``k``): the
        supervisor's own speed estimate divides by the robot periods between two fresh samples.
    observe : bool
        Step the observer (False at k = 0, and when the velocity comes from an oracle).
    qm : ndarray, shape (n,)
        Measured joint angles, rad.
    fresh, late, operator : bool
        A fresh robot sample; a missed deadline; an operator stop request.
    ref : ndarray
        The reference row at ``t_k``.
    tau_prev : ndarray, shape (n,)
        The torque sent in the previous period, N·m (what the observer is told was applied).
    rp, obs_step, op, ostate, vhat, ctrl_step, cp, cstate
        The nominal robot's packed vector and the observer's and controller's kernels, parameters
        and states; ``vhat`` holds the velocity estimate (rad/s).
    tau_cmd : ndarray, shape (n,)
        The controller's command, N·m (written).
    sp, sst : ndarray
        The supervisor's parameters and state.
    X : ndarray, shape (m,)
        Working memory of the supervisor.
    tau_out : ndarray, shape (n,)
        The torque to send, N·m (written).
    """
    _observe_and_control(observe, qm, ref, tau_prev, rp, obs_step, op, ostate, vhat, ctrl_step, cp, cstate,
                         tau_cmd)
    supervise(sp, sst, rp, k, counter, qm, vhat, ref, tau_cmd, fresh, late, operator, X, tau_out)


@njit(inline="always")
def _observe_and_control(observe, qm, ref, tau_prev, rp, obs_step, op, ostate, vhat, ctrl_step, cp, cstate,
                         tau_cmd):
    """Steps 1 and 2: the observer (if ``observe``), then the controller."""
    if observe:
        obs_step(rp, op, ostate, qm, tau_prev, ref, vhat)
    ctrl_step(rp, cp, cstate, qm, vhat, ref, tau_cmd)


@njit(inline="always")
def control_period_aux(k, counter, observe, qm, fresh, late, operator, ref, tau_prev, rp, obs_step, op,
                       ostate, vhat, ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out, stage, vib_step, vp,
                       vstate, y_aux, u_aux):
    """:func:`control_period` with the vibration-control stage between the controller and the supervisor.

    Parameters
    ----------
    k, counter, observe, qm, fresh, late, operator, ref, tau_prev, rp, obs_step, op, ostate, vhat, \
ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out
        As in :func:`control_period`.
    stage : bool
        Run the vibration-control stage (False: this is :func:`control_period`).
    vib_step : VIBRATION_STEP
        The stage's compiled step.
    vp, vstate : ndarray
        Its parameters and state.
    y_aux : ndarray, shape (a,)
        The auxiliary measurements of this period (m/s² for the accelerometer).
    u_aux : ndarray, shape (p,)
        The auxiliary commands (V for the piezo amplifiers), written.
    """
    _observe_and_control(observe, qm, ref, tau_prev, rp, obs_step, op, ostate, vhat, ctrl_step, cp, cstate,
                         tau_cmd)
    if stage:
        vib_step(rp, vp, vstate, qm, vhat, y_aux, ref, tau_prev, tau_cmd, u_aux)
    supervise(sp, sst, rp, k, counter, qm, vhat, ref, tau_cmd, fresh, late, operator, X, tau_out)


@njit(inline="always")
def joint_angles(counts, joint_per_count, direction, offset, qm):
    """Encoder counts to joint angles: ``q_m = direction · Δ · (counts − offset)`` into ``qm``.

    Parameters
    ----------
    counts : ndarray, shape (n,)
        Encoder counts read from the drives.
    joint_per_count : ndarray, shape (n,)
        ``Δ``: joint angle of one count, rad (through the gear).
    direction : ndarray, shape (n,)
        ``±1``: the sign of each encoder relative to its joint.
    offset : ndarray, shape (n,)
        Counts at ``q = 0``.
    qm : ndarray, shape (n,)
        Measured joint angles, rad (written).
    """
    for i in range(qm.shape[0]):
        qm[i] = direction[i] * joint_per_count[i] * float(counts[i] - offset[i])
