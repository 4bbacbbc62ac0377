r"""``[vibration] kind = "composite"``: the flexibility-aware controller of the paper's section 7.3 —
computed torque on the rigid coordinates plus feedback of the rigid **and elastic** coordinates,
estimated by a Kalman filter of the flexible robot from the encoders and the platform accelerometer.

**Source of the idea.** The paper (section 7.3, its Figure 31) proposes to account for the arms'
flexibility and to feed back the non-collocated end-point velocity. The design here is the
linear-quadratic-Gaussian form of that idea, as Cannon & Schmitz first ran it on a flexible arm
with end-point sensing (1984, IJRR 3(3) 62–75): a model-based estimator of the rigid and elastic
states from the hub and end-point sensors, and an LQ state feedback of both. The slow part is the
rigid model's computed torque along the reference, the fast part the feedback of the deviation of
every coordinate from its slow manifold (the composite, two-time-scale structure of Siciliano &
Book 1988, IJRR 7(4) 79–90). The state is the arms' **tip** angles ``q`` (what the platform's
position depends on: :mod:`pkmctl.plant.bending`) and the modal coordinates ``η``; the feedback of
``q̇ − q̇_d`` is, through the Jacobian ``Ẋ = J(q) q̇``, the feedback of the end-point velocity.

**Control**, every period::

    τ = τ_ff + K (x_d − x̂),        x = [q, q̇, η, η̇ (, τ_a)]
    τ_ff = M(q_d) q̈_d + h(q_d, q̇_d)                       (the rigid model, eq. (1))
    x_d = [q_d, q̇_d, η̄, Δη̄/T_s (, τ_ff)],   K_b η̄_i = −(c τ_ff,i + b q̈_d,i)

``η̄`` is the arms' quasi-static deflection under the feedforward torque and the reference's
acceleration (the η rows of :mod:`pkmctl.plant.bending`'s equations with ``η̈ = η̇ = 0``): at rest it
is the beams' sag under gravity. ``K`` is the discrete LQ gain (:mod:`pkmctl.control.linear_quadratic`)
of the zero-order-hold model, linearised at the first stop point of the reference, with Bryson's
weights: tip-angle error ``tip_error`` (rad), tip rate ``tip_rate`` (rad/s), deflection
``deflection`` (m), deflection rate ``deflection_rate`` (m/s), torque ``torque`` (N·m); a current-loop
state, if the drives have one, is weighted like the torque and referenced to ``τ_ff``.

**Observer.** The estimate ``x̂`` is the whole state of the nominal flexible plant (the model: the
scenario's robot without its payload, the configured bending, amplifier and accelerometer). Each
period it is corrected by the steady-state Kalman gain ``L`` with the innovation of the encoders
(the hub angles ``θ = q − Cη``) and of the accelerometer (its filtered specific force), then
predicted over the period by the nonlinear model itself (RK4, ``plant.substeps`` steps) under the
torque sent (saturated at ``plant.tau_max``). ``L`` comes from the same linearisation: process noise
a white torque disturbance of standard deviation ``torque_noise`` (N·m per period) on every motor,
measurement noise the encoder's rounding (``Δ²/12``) and the accelerometer's per-sample noise.

The stage computes the whole joint torque: the scenario's ``[controller]`` and ``[observer]`` still
run (the supervisor watches their velocity estimate), but their torque is replaced. It needs arm
bending (``plant.bending_hz > 0``) on rigid transmissions (``plant.model = "rigid"``) and the
accelerometer; it leaves the piezo patches, if any, at their bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.control.linear_quadratic import kalman_gain, linearise, lq_gain, zero_order_hold
from pkmctl.errors import ScenarioError
from pkmctl.kernels import VIBRATION_STEP, Component
from pkmctl.plant.accelerometer import accelerometer_of
from pkmctl.plant.bending import bending_deriv, bending_of, bending_sense, plant_of
from pkmctl.plant.rigid import holding_torque
from pkmctl.robots import model
from pkmctl.schema import param, validate

_H = 16
"""Header: ``[N, M, R, NX, NK, TS, SUB, TAU_MAX, O_ETA, O_PP, L_PP, O_K, O_L, O_GC, O_GB, O_CTRL]``."""
_ENC_FLOOR = 1e-9
"""Smallest encoder noise standard deviation assumed (an ideal sensor), rad."""
_ACC_FLOOR = 1e-4
"""Smallest accelerometer noise standard deviation assumed (a noiseless sensor), m/s²."""


@kernel
def _reference(vp, state, ref, n, r, nk, eta, ogc, ogb, octrl, tff, xd, nx, ob, Ts):
    """``x_d`` into ``state[xd:xd+nk]``, in the order of the controlled indices; ``η̄`` kept in the state."""
    primed = state[ob] > 0.0
    for j in range(nk):
        idx = int(vp[octrl + j])
        if idx < 2 * n:
            state[xd + j] = ref[idx]  # q_d, q̇_d
        elif idx < eta + n * r:  # η̄_i = −(gc τ_ff,i + gb q̈_d,i)
            k = idx - eta
            i, l = k // r, k % r
            bar = -(vp[ogc + l] * state[tff + i] + vp[ogb + l] * ref[2 * n + i])
            state[xd + j + n * r] = (bar - state[nx + k]) / Ts if primed else 0.0
            state[xd + j] = bar
            state[nx + k] = bar
        elif idx >= eta + 2 * n * r:  # a current-loop state: its steady state under τ_ff
            state[xd + j] = state[tff + (idx - (eta + 2 * n * r)) % n]
    state[ob] = 1.0


@kernel
def _predict(pp, state, xh, u, h, sub, k1, nx):
    """``x̂`` advanced by ``sub`` RK4 steps of ``h`` s of the nominal plant under ``u``."""
    a, b, c, d, tmp = k1, k1 + nx, k1 + 2 * nx, k1 + 3 * nx, k1 + 4 * nx
    for _ in range(sub):
        bending_deriv(pp, xh, u, state[a:a + nx])
        for i in range(nx):
            state[tmp + i] = xh[i] + 0.5 * h * state[a + i]
        bending_deriv(pp, state[tmp:tmp + nx], u, state[b:b + nx])
        for i in range(nx):
            state[tmp + i] = xh[i] + 0.5 * h * state[b + i]
        bending_deriv(pp, state[tmp:tmp + nx], u, state[c:c + nx])
        for i in range(nx):
            state[tmp + i] = xh[i] + h * state[c + i]
        bending_deriv(pp, state[tmp:tmp + nx], u, state[d:d + nx])
        for i in range(nx):
            xh[i] += h / 6.0 * (state[a + i] + 2.0 * state[b + i] + 2.0 * state[c + i] + state[d + i])


@kernel(VIBRATION_STEP)
def composite_step(rp, vp, state, q_m, vhat, y_aux, ref, tau, u_aux):
    """Correct ``x̂``, write ``τ = τ_ff + K (x_d − x̂)``, predict ``x̂`` (module docstring).

    ``state = [x̂ (nx), η̄ (n r) | primed, k1..k4, tmp (nx each), y (2n + m), u (n), τ_ff (n),
    x_d (nk)]``."""
    n, m, r, nx, nk = int(vp[0]), int(vp[1]), int(vp[2]), int(vp[3]), int(vp[4])
    Ts, sub, tmax, eta = vp[5], int(vp[6]), vp[7], int(vp[8])
    opp, lpp, oK, oL, ogc, ogb, octrl = (int(vp[9]), int(vp[10]), int(vp[11]), int(vp[12]), int(vp[13]),
                                         int(vp[14]), int(vp[15]))
    pp = vp[opp:opp + lpp]
    ob = nx + n * r  # the scratch
    k1, y, u = ob + 1, ob + 1 + 5 * nx, ob + 1 + 5 * nx + 2 * n + m
    tff, xd = u + n, u + 2 * n
    xh = state[:nx]
    bending_sense(pp, xh, state[y:y + 2 * n + m])
    ny = n + m
    for i in range(nx):  # the correction: x̂ += L (y − ŷ)
        dx = 0.0
        for j in range(n):
            dx += vp[oL + i * ny + j] * (q_m[j] - state[y + j])
        for a in range(m):
            dx += vp[oL + i * ny + n + a] * (y_aux[a] - state[y + 2 * n + a])
        state[i] += dx
    model.inverse_dynamics(rp, ref, 0, ref, 2 * n, state, tff)
    _reference(vp, state, ref, n, r, nk, eta, ogc, ogb, octrl, tff, xd, nx, ob, Ts)
    for i in range(n):
        t = state[tff + i]
        for j in range(nk):
            t += vp[oK + i * nk + j] * (state[xd + j] - state[int(vp[octrl + j])])
        t = min(max(t, -tmax), tmax)
        tau[i] = t
        state[u + i] = t
    _predict(pp, state, xh, state[u:u + n], Ts / sub, sub, k1, nx)
    for j in range(u_aux.shape[0]):
        u_aux[j] = 0.0


@dataclass(frozen=True)
class CompositeControl:
    """Computed torque plus LQ feedback of the estimated rigid and elastic coordinates (module docstring).

    Parameters
    ----------
    tip_error : float
        Bryson weight of the tip-angle error, rad.
    tip_rate : float
        Bryson weight of the tip-rate error, rad/s.
    deflection : float
        Bryson weight of the modal deflection's deviation from its quasi-static value, m.
    deflection_rate : float
        Bryson weight of the modal rate's deviation, m/s.
    torque : float
        Bryson weight of the feedback torque, N·m.
    torque_noise : float
        Standard deviation of the torque disturbance the Kalman filter assumes, N·m per period.
    """

    kind = "composite"
    section = "vibration"
    needs = ("accelerometer",)

    tip_error: float = param(1e-4, unit="rad", gt=0.0, max=10.0)
    tip_rate: float = param(0.1, unit="rad/s", gt=0.0, max=1e4)
    deflection: float = param(1e-4, unit="m", gt=0.0, max=1.0)
    deflection_rate: float = param(0.1, unit="m/s", gt=0.0, max=1e4)
    torque: float = param(100.0, unit="N·m", gt=0.0, max=1e6)
    torque_noise: float = param(1.0, unit="N·m", gt=0.0, max=1e6)

    def __post_init__(self) -> None:
        validate(self)

    def build(self, prepared) -> Component:
        """The compiled stage: the nominal flexible model, its LQ and Kalman gains.

        Raises
        ------
        ScenarioError
            If the plant has no arm bending or has compliant transmissions, or a gain is not stabilising.
        """
        design = composite_design(self, prepared)
        return Component("composite flexibility-aware control (LQ on rigid and elastic coordinates, "
                         "Kalman filter of encoders and accelerometer)", composite_step, design["vp"],
                         design["state0"], design["names"], scratch=design["scratch"])


def _nominal_plant(prepared):
    """The flexible model the stage believes: the scenario's plant on the nominal robot."""
    sc = prepared.scenario
    if bending_of(sc.plant) is None:
        raise ScenarioError('vibration.kind = "composite" models the arms\' bending: '
                            "set plant.bending_hz > 0")
    if sc.plant.model != "rigid":
        raise ScenarioError('vibration.kind = "composite" needs rigid transmissions in front of the bending '
                            'arms: set plant.model = "rigid"')
    return plant_of(sc, prepared.robot, prepared.reference.q[0])


def _indices(names: tuple[str, ...], n: int, r: int) -> tuple[list[int], list[int], int]:
    """The controlled state indices (mechanical, then current-loop), the measured ones' count and the
    first current-loop index (−1: none)."""
    mech = list(range(2 * n + 2 * n * r))
    lag = [k for k, s in enumerate(names) if s.startswith("tau_a")]
    return mech + lag, lag, (lag[0] if lag else -1)


def _output_matrix(plant, n: int, m: int) -> np.ndarray:
    """``C`` (n + m, nx): the encoders' hub angles and the accelerometer's reading (the plant's
    sense, linear in the state)."""
    nx = plant.state0.size
    pp = plant.params.copy()
    y0, y1 = np.zeros(2 * n + m), np.zeros(2 * n + m)
    C = np.empty((n + m, nx))
    for j in range(nx):
        x = plant.state0.copy()
        bending_sense(pp, x, y0)
        x[j] += 1.0
        bending_sense(pp, x, y1)
        d = y1 - y0
        C[:, j] = np.concatenate([d[:n], d[2 * n:]])
    return C


def composite_design(kind: CompositeControl, prepared) -> dict:
    """The stage's parameter vector, initial state and names, and the design's matrices.

    Returns
    -------
    dict
        ``vp``, ``state0``, ``names``, ``scratch``; ``K`` (n, nk), ``L`` (nx, n + m), the discrete
        model ``Phi``, ``Gam`` (torque input), ``C`` and the controlled indices ``ctrl``.
    """
    sc, robot = prepared.scenario, prepared.robot
    plant = _nominal_plant(prepared)
    acc = accelerometer_of(sc.sensor)
    n, m, Ts = prepared.n, len(robot.axes), sc.simulation.Ts
    names = plant.state_names
    r = sum(1 for s in names if s.startswith("eta1_"))
    nx = plant.state0.size
    ctrl, lag, _ = _indices(names, n, r)
    hold = holding_torque(robot, prepared.reference.q[0])
    A, B = linearise(plant.deriv, plant.params, plant.state0, hold)
    Phi, Gam = zero_order_hold(A, B, Ts)
    weights = ([kind.tip_error] * n + [kind.tip_rate] * n + [kind.deflection] * (n * r)
               + [kind.deflection_rate] * (n * r) + [kind.torque] * len(lag))
    c = np.ix_(ctrl, ctrl)
    K = lq_gain(Phi[c], Gam[ctrl], np.diag(1.0 / np.square(weights)), np.eye(n) / kind.torque**2,
                'vibration.kind = "composite": the LQ design')
    C = _output_matrix(plant, n, m)
    noise = [max(prepared.delta / math.sqrt(12.0), _ENC_FLOOR)] * n + [max(acc.noise_std, _ACC_FLOOR)] * m
    W = kind.torque_noise**2 * Gam @ Gam.T + 1e-18 * np.eye(nx)
    L = kalman_gain(Phi, C, W, np.diag(np.square(noise)), 'vibration.kind = "composite": the Kalman filter')
    mi, Kb, _ = bending_of(sc.plant).matrices(robot)
    I_h = robot.dynamics.I_mot
    Kinv = np.linalg.inv(Kb)
    gc, gb = Kinv @ mi.c, Kinv @ (mi.s - I_h * mi.c)
    pp = plant.params
    arrays = [K.ravel(), L.ravel(), gc, gb, np.asarray(ctrl, dtype=float), pp]
    offsets = np.cumsum([_H] + [a.size for a in arrays])
    oK, oL, ogc, ogb, octrl, opp = offsets[:6]
    head = [n, m, r, nx, len(ctrl), Ts, sc.plant.substeps, sc.plant.tau_max, 2 * n, opp, pp.size, oK, oL, ogc,
            ogb, octrl]
    vp = np.concatenate([np.asarray(head, dtype=float), *arrays])
    eta0 = plant.state0[2 * n:2 * n + n * r]
    scratch = 1 + 5 * nx + 2 * n + m + 2 * n + len(ctrl)
    state0 = np.concatenate([plant.state0, eta0, np.zeros(scratch)])
    bars = tuple(f"eta_bar{i + 1}_{j + 1}" for i in range(n) for j in range(r))
    logged = tuple(f"{s}_hat" for s in names) + bars
    return {"vp": vp, "state0": state0, "names": logged, "scratch": scratch, "K": K, "L": L, "Phi": Phi,
            "Gam": Gam, "C": C, "ctrl": ctrl}
