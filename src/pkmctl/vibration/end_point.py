r"""``[vibration] kind = "end_point"``: the flexibility-aware controller of the paper's section 7.3 — the
DM on the rigid coordinates plus feedback of the non-collocated **end-point velocity** estimated by
a model-based observer from the encoders and the platform accelerometer.

**Source of the idea.** The paper (section 7.3, its Figure 31 after its reference [31]) proposes to
feed back the end-point velocity ``v_e`` of the flexible arm instead of the joint velocity ``v_a``.
The composite (two-time-scale) form used here follows the singular-perturbation design of flexible
manipulators (Siciliano & Book 1988, IJRR 7(4) 79–90; Spong 1987, J. Dyn. Sys. Meas. Control 109):
the control is ``τ = τ_s + τ_f``, the **slow** part ``τ_s`` the rigid-model controller (the
scenario's DM, unchanged, on the encoders), the **fast** part ``τ_f`` a feedback of the elastic
motion that the rigid model ignores, which damps the boundary-layer (elastic) dynamics. The
non-collocated output is the platform velocity, mapped to the joints by the rigid Jacobian's
transpose (virtual damper at the end point, Cannon & Schmitz 1984, IJRR 3(3) for the end-point
sensing):

    τ_f = −J(q_m)ᵀ F,   F = LP_{f_f}[D_e (v̂_e − s·J(q_m) q̂̇)]     (s = 1: elastic, s = 0: end point)

with ``D_e`` (N·s/m) diagonal on the task axes and ``LP`` a first-order low-pass of bandwidth
``f_f`` (the fast feedback is non-collocated with the arms' bending: rolled off before it).
``feedback = "elastic"`` (``s = 1``) feeds back only
the elastic part of the end-point velocity, ``v̂_e − J q̂̇`` (the arms' bending seen at the
platform): the fast subsystem's feedback of the composite design, zero on the rigid manifold.
``feedback = "end_point"`` (``s = 0``, with ``Ẋ_d`` subtracted) damps the whole end-point velocity
error ``v̂_e − Ẋ_d``, which also damps the rigid closed loop's own ringing.

**Observer.** The end-point velocity is estimated by a kinematic observer driven by the measured
specific force ``f`` (the accelerometer, ``Ẍ = f + g_vec``) and corrected by the encoders' rigid
estimate ``J(q_m) q̂̇`` (``q̂̇`` the scenario's velocity observer):

    v̂⁺ = v̂ + T_s (f + g_vec) + T_s ω_o (J(q_m) q̂̇ − v̂)

a complementary filter of crossover ``ω_o = 2π f_o`` (Higgins 1975, IEEE Trans. Aerosp. Electron.
Syst. 11(3)): below ``f_o`` the estimate follows the encoders (no accelerometer drift), above it the
accelerometer (the elastic motion the encoders on the motors cannot see). Its error obeys
``ė = −ω_o e + n_f``: stable for any ``ω_o > 0``, the accelerometer's noise ``n_f`` low-passed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.kernels import VIBRATION_STEP, Component
from pkmctl.plant.accelerometer import plane_gravity
from pkmctl.robots import model
from pkmctl.schema import param, validate

__all__ = ["EndPointFeedback", "end_point_step"]

_H = 8
"""Header: ``[N, M, TS, OMEGA, ELASTIC, G, VERT, LP]``, then ``D_e (m)``; ``LP = exp(−2π f_f T_s)``."""


@kernel(VIBRATION_STEP)
def end_point_step(rp, vp, state, q_m, vhat, y_aux, ref, tau_prev, tau, u_aux):
    """``τ += −Jᵀ F``, ``F`` the low-passed ``D_e (v̂_e − s J q̂̇ − (1 − s) Ẋ_d)``;
    ``state = [v̂ (m), F (m) | J (m·n), X (m), J̇q̇ (m)]``.

    Parameters
    ----------
    rp : ndarray
        The nominal robot's packed parameters (:mod:`pkmctl.robots.model`).
    vp : ndarray
        The stage's parameters: ``[n, m, T_s (s), ω_o (rad/s), s (1: elastic feedback), g (m/s²),
        vertical axis, low-pass pole]``, then the damping ``D_e`` of each axis (N·s/m, m entries).
    state : ndarray
        The stage's state, updated in place: see above (``v̂`` m/s, ``F`` N).
    q_m : ndarray
        Quantized measured joint positions (rad), shape (n,).
    vhat : ndarray
        The observer's joint-velocity estimate (rad/s), shape (n,).
    y_aux : ndarray
        The auxiliary measurements (the platform accelerometer, m/s²), shape (a,).
    ref : ndarray
        The reference row (:data:`pkmctl.kernels.REFERENCE_ROW`).
    tau_prev : ndarray
        The joint torque sent in the previous period (N·m), shape (n,).
    tau : ndarray
        The controller's joint torque (N·m), shape (n,); ``−Jᵀ F`` is added.
    u_aux : ndarray
        Output: the auxiliary commands (the piezo amplifiers' input voltages, V), shape (p,).
    """
    n, m = int(vp[0]), int(vp[1])
    Ts, w, s, g, vert, lp = vp[2], vp[3], vp[4], vp[5], int(vp[6]), vp[7]
    oJ = 2 * m
    J = state[oJ:oJ + m * n].reshape((m, n))
    X = state[oJ + m * n:oJ + m * n + m]
    jd = state[oJ + m * n + m:oJ + m * n + 2 * m]
    model.kinematics(rp, q_m, vhat, X, J, jd)
    od = 3 * n + m  # Ẋ_d in the reference row
    for a in range(m):
        rigid = 0.0
        for k in range(n):
            rigid += J[a, k] * vhat[k]
        err = state[a] - s * rigid - (1.0 - s) * ref[od + a]
        state[m + a] = lp * state[m + a] - (1.0 - lp) * vp[_H + a] * err
        for k in range(n):
            tau[k] += J[a, k] * state[m + a]
        acc = y_aux[a] + (g if a == vert else 0.0)
        state[a] += Ts * acc + Ts * w * (rigid - state[a])
    for j in range(u_aux.shape[0]):
        u_aux[j] = 0.0


@dataclass(frozen=True)
class EndPointFeedback:
    """DM on the rigid coordinates plus end-point velocity feedback (module docstring).

    Parameters
    ----------
    feedback : str
        ``"elastic"`` (the composite controller's fast feedback) or ``"end_point"``.
    damping : float
        ``D_e`` on every task axis, N·s/m.
    observer_hz : float
        Crossover ``f_o`` of the end-point velocity observer, Hz.
    filter_hz : float
        Bandwidth ``f_f`` of the first-order low-pass on the feedback force, Hz: it rolls the
        non-collocated feedback off before the arms' bending mode, which it would destabilise.
    """

    kind = "end_point"
    section = "vibration"
    needs = ("accelerometer",)

    feedback: str = param("end_point", choices=("elastic", "end_point"))
    damping: float = param(100.0, unit="N·s/m", min=0.0, max=1e6)
    observer_hz: float = param(5.0, unit="Hz", gt=0.0, max=1e4)
    filter_hz: float = param(500.0, unit="Hz", gt=0.0, max=1e5)

    def __post_init__(self) -> None:
        validate(self)

    def build(self, prepared) -> Component:
        """The compiled stage.

        Parameters
        ----------
        prepared : PreparedRun
            The run: its nominal robot, sampling period, reference and initial velocity estimate.
        """
        robot = prepared.robot
        n, m = prepared.n, len(robot.axes)
        Ts = prepared.scenario.simulation.Ts
        vp = np.concatenate([[n, m, Ts, 2 * np.pi * self.observer_hz, float(self.feedback == "elastic"),
                              plane_gravity(robot), robot.vertical_axis,
                              np.exp(-2 * np.pi * self.filter_hz * Ts)],
                             np.full(m, self.damping)])
        q0 = prepared.reference.q[0]
        v0 = robot.jacobian(q0) @ prepared.vhat0
        state0 = np.concatenate([v0, np.zeros(m + m * n + 2 * m)])
        names = tuple(f"vhat_e_{ax}" for ax in robot.axes) + tuple(f"F_{ax}" for ax in robot.axes)
        return Component(f"end-point velocity feedback ({self.feedback}, D_e = {self.damping:g} N·s/m)",
                         end_point_step, vp, state0, names, scratch=m * n + 2 * m)
