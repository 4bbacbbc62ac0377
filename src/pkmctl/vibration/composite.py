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
of the zero-order-hold model, linearised where the reference starts (at rest, at a stop point of the
cycle), with Bryson's
weights: tip-angle error ``tip_error`` (rad), tip rate ``tip_rate`` (rad/s), deflection
``deflection`` (m), deflection rate ``deflection_rate`` (m/s), torque ``torque`` (N·m); a current-loop
state, if the drives have one, is weighted like the torque and referenced to ``τ_ff``.

**Observer.** The estimate ``x̂`` is the whole state of the nominal flexible plant: the model is the
scenario's robot without its payload, with the configured bending, current loop, amplifier and
accelerometer, and without the drives' imperfections a designer does not know (Coulomb friction,
extra viscous friction, torque-constant error and offset). Each period ``x̂`` is first predicted
from the last estimate by the nonlinear model itself (RK4, ``plant.substeps`` steps) under the torque
the robot was **sent** in the previous period (after the supervisor's limits). It is then corrected
by the steady-state Kalman gain ``L`` with the innovation of the encoders (the hub angles
``θ = q − Cη``) and of the accelerometer (its filtered specific force). A channel read at the
accelerometer's range is clipped, and is left out of that period's correction. ``L`` comes from the
same linearisation. The process noise is a white torque disturbance of standard deviation
``torque_noise`` (N·m per period) on every motor. The measurement noise is the encoders' rounding
(``Δ²/12``), their white noise and interpolation error, and the accelerometer's per-sample noise (at
least a 16-bit ADC's rounding over its range).

**Checks.** The gains are fixed. The design refuses them, in one line, unless the closed loop
``Φ − ΓK`` and the estimator ``(I − LC)Φ`` are stable at the design point and at rest points along
one cycle of the reference, each linearised there.

**Reference rate.** ``Δη̄/T_s`` steps where the reference's jerk jumps, at the start and end of a
quintic move, and the torque steps with it (by about 300 N·m in one period on Par2 at 20 G). On a
robot the supervisor limits each step to ``tau_rate_max·T_s``, and the estimate follows the torque
actually sent. ``reference_hz`` low-passes that rate to smooth the steps, at some cost in residual
vibration.

The stage computes the whole joint torque: the scenario's ``[controller]`` and ``[observer]`` still
run (the supervisor watches their velocity estimate), but their torque is replaced. It needs arm
bending (``plant.bending_hz > 0``) on rigid transmissions (``plant.model = "rigid"``), the
accelerometer, and no delay between the torque computed and the torque applied
(``plant.delay_samples = plant.compute_delay = 0``). It leaves the piezo patches, if any, at their
bias. The Bryson weights are absolute: the defaults are tuned for Par2 at 2 kHz.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.control.linear_quadratic import (
    estimator_radius,
    kalman_gain,
    linearise,
    lq_gain,
    regulator_radius,
    zero_order_hold,
)
from pkmctl.errors import ScenarioError
from pkmctl.kernels import VIBRATION_STEP, Component
from pkmctl.plant.accelerometer import accelerometer_of
from pkmctl.plant.bending import bending_deriv, bending_of, bending_sense
from pkmctl.plant.rigid import holding_torque
from pkmctl.plant.select import plant_of
from pkmctl.plant.sensors import EncoderPacked
from pkmctl.robots import model
from pkmctl.schema import param, validate

__all__ = ["CompositeControl", "composite_design", "composite_step"]

_H = 17
"""Header: ``[N, M, R, NX, NK, TS, SUB, O_ETA, O_PP, L_PP, O_K, O_L, O_GC, O_GB, O_CTRL, O_RANGE, LP]``,
``LP = exp(−2π f_r T_s)`` (0: no low-pass)."""
_ENC_FLOOR = 1e-9
"""Smallest encoder noise standard deviation assumed (an ideal sensor), rad."""
_ADC_BITS = 16
"""A noiseless accelerometer is still read by an ADC: its rounding, ``2·range/2¹⁶/√12``, is the smallest
noise the filter assumes."""
_PATH_POINTS = 12
"""Operating points along one cycle of the reference at which the fixed gains are checked."""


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
            raw = (bar - state[nx + k]) / Ts if primed else 0.0
            state[nx + n * r + k] = vp[16] * state[nx + n * r + k] + (1.0 - vp[16]) * raw
            state[xd + j + n * r] = state[nx + n * r + k]
            state[xd + j] = bar
            state[nx + k] = bar
        elif idx >= eta + 2 * n * r:  # a current-loop state: its steady state under τ_ff
            state[xd + j] = state[tff + (idx - (eta + 2 * n * r)) % n]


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


@kernel
def _correct(vp, state, xh, q_m, y_aux, n, m, nx, oL, orng, y):
    """``x̂ += L (y − ŷ)``; an accelerometer channel read at its range (clipped) is left out."""
    ny = n + m
    for i in range(nx):
        dx = 0.0
        for j in range(n):
            dx += vp[oL + i * ny + j] * (q_m[j] - state[y + j])
        for a in range(m):
            if abs(y_aux[a]) < vp[orng + a]:
                dx += vp[oL + i * ny + n + a] * (y_aux[a] - state[y + 2 * n + a])
        xh[i] += dx


@kernel(VIBRATION_STEP)
def composite_step(rp, vp, state, q_m, vhat, y_aux, ref, tau_prev, tau, u_aux):
    """Predict ``x̂`` under the torque sent, correct it, write ``τ = τ_ff + K (x_d − x̂)`` (module docstring).

    ``state = [x̂ (nx), η̄ (n r), its filtered rate (n r) | primed, k1..k4, tmp (nx each), y (2n + m),
    τ_ff (n), x_d (nk)]``.

    Parameters
    ----------
    rp : ndarray
        The nominal robot's packed parameters (:mod:`pkmctl.robots.model`).
    vp : ndarray
        The stage's parameters: the head ``[n, m, r, nx, nk, T_s (s), substeps, offset of η in the
        state, offset and length of the plant parameters, offsets of K, L, g_c, g_b, the controlled
        indices and the accelerometer ranges, reference low-pass pole]``, then the blocks ``K`` (n·nk),
        ``L`` (nx·(n + m)), ``g_c``, ``g_b`` (r each), the controlled indices (nk), the ranges (m/s², m)
        and the nominal plant parameters.
    state : ndarray
        The stage's state, updated in place: see above (``x̂`` in the SI units of the plant state).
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
        The controller's joint torque (N·m), shape (n,), replaced by ``τ_ff + K (x_d − x̂)``.
    u_aux : ndarray
        Output: the auxiliary commands (the piezo amplifiers' input voltages, V), shape (p,).
    """
    n, m, r, nx, nk = int(vp[0]), int(vp[1]), int(vp[2]), int(vp[3]), int(vp[4])
    Ts, sub, eta = vp[5], int(vp[6]), int(vp[7])
    opp, lpp, oK, oL, ogc, ogb, octrl, orng = (int(vp[8]), int(vp[9]), int(vp[10]), int(vp[11]),
                                               int(vp[12]), int(vp[13]), int(vp[14]), int(vp[15]))
    pp = vp[opp:opp + lpp]
    ob = nx + 2 * n * r  # the scratch
    k1, y = ob + 1, ob + 1 + 5 * nx
    tff, xd = y + 2 * n + m, y + 3 * n + m
    xh = state[:nx]
    if state[ob] > 0.0:  # x̂(k | k−1): the last estimate under the torque the robot was sent
        _predict(pp, state, xh, tau_prev, Ts / sub, sub, k1, nx)
    bending_sense(pp, xh, state[y:y + 2 * n + m])
    _correct(vp, state, xh, q_m, y_aux, n, m, nx, oL, orng, y)
    model.inverse_dynamics(rp, ref, 0, ref, 2 * n, state, tff)
    _reference(vp, state, ref, n, r, nk, eta, ogc, ogb, octrl, tff, xd, nx, ob, Ts)
    for i in range(n):
        t = state[tff + i]
        for j in range(nk):
            t += vp[oK + i * nk + j] * (state[xd + j] - state[int(vp[octrl + j])])
        tau[i] = t  # the command; the supervisor and the drives limit what is sent
    state[ob] = 1.0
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
    reference_hz : float
        Bandwidth of a first-order low-pass on the deflection-rate reference ``Δη̄/T_s``, Hz (0: none).
        It smooths the torque's steps where the reference's jerk jumps (the ends of a quintic move);
        far below 1 Hz it holds the rate reference at 0.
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
    reference_hz: float = param(0.0, unit="Hz", min=0.0, max=1e5)

    def __post_init__(self) -> None:
        validate(self)

    def build(self, prepared) -> Component:
        """The compiled stage: the nominal flexible model, its LQ and Kalman gains.

        Parameters
        ----------
        prepared : PreparedRun
            The run: its scenario (plant, sensors, simulation), nominal robot and reference.

        Raises
        ------
        ScenarioError
            If the plant has no arm bending or has compliant transmissions, or a gain is not stabilising.
        """
        design = composite_design(self, prepared)
        return Component("composite flexibility-aware control (LQ on rigid and elastic coordinates, "
                         "Kalman filter of encoders and accelerometer)", composite_step, design["vp"],
                         design["state0"], design["names"], scratch=design["scratch"])


_DRIVE_TRUTH = ("coulomb", "viscous_extra", "torque_constant_error", "torque_offset")
"""The drives' imperfections a designer does not know: the model leaves them out."""


def _model_scenario(sc):
    """The scenario as the stage models it, refused if the stage cannot model it: the drives' unknown
    imperfections cleared (their current loop, a known bandwidth, is kept).

    Raises
    ------
    ScenarioError
        Without arm bending, with compliant transmissions, or with a delay between the torque computed
        and the torque applied (the prediction assumes the torque sent acts over the next period).
    """
    p = sc.plant
    if bending_of(p) is None:
        raise ScenarioError('vibration.kind = "composite" models the arms\' bending: '
                            "set plant.bending_hz > 0")
    if p.model != "rigid":
        raise ScenarioError('vibration.kind = "composite" needs rigid transmissions in front of the bending '
                            'arms: set plant.model = "rigid"')
    if p.delay_samples or p.compute_delay:
        raise ScenarioError('vibration.kind = "composite" predicts the robot under the torque sent over the '
                            "next period: set plant.delay_samples = 0 and plant.compute_delay = 0")
    return sc.replace(plant=dataclasses.replace(p, **{k: () for k in _DRIVE_TRUTH}))


def _indices(names: tuple[str, ...], n: int, r: int) -> tuple[list[int], list[int]]:
    """The controlled state indices (mechanical, then current-loop) and the current-loop ones."""
    mech = list(range(2 * n + 2 * n * r))
    lag = [k for k, s in enumerate(names) if s.startswith("tau_a")]
    return mech + lag, lag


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


def _discrete_model(plant, robot, q, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Φ, Γ)`` of ``plant`` (at rest at tip angles ``q``) under the torque, held over ``Ts`` s."""
    A, B = linearise(plant.deriv, plant.params, plant.state0, holding_torque(robot, q))
    return zero_order_hold(A, B, Ts)


def _measurement_noise(prepared, acc, n: int, m: int) -> np.ndarray:
    """Standard deviations of the encoder readings (rounding, white noise, interpolation error; rad)
    and of the accelerometer's (its noise, or at least a 16-bit ADC's rounding; m/s²)."""
    enc = prepared.encoder
    var = prepared.delta**2 / 12.0 + enc[EncoderPacked.NOISE] ** 2 + enc[EncoderPacked.INTERP] ** 2 / 2.0
    adc = 2.0 * acc.range / 2**_ADC_BITS / math.sqrt(12.0)
    return np.array([max(math.sqrt(var), _ENC_FLOOR)] * n + [max(acc.noise_std, adc)] * m)


def _check_path(sc, prepared, K, L, C, ctrl) -> dict:
    """The spectral radii of the fixed-gain loop and estimator at :data:`_PATH_POINTS` rest points along
    one cycle of the reference (the worst of each).

    Raises
    ------
    ScenarioError
        Naming the first point where either is not stable.
    """
    ref, robot, Ts = prepared.reference, prepared.robot, sc.simulation.Ts
    last = max(1, int(np.searchsorted(ref.t, ref.cycle_time)) - 1)
    c = np.ix_(ctrl, ctrl)
    worst = {"closed_loop": 0.0, "estimator": 0.0}
    for k in np.linspace(0, min(last, ref.t.size - 1), _PATH_POINTS).astype(int):
        Phi, Gam = _discrete_model(plant_of(sc, robot, ref.q[k]), robot, ref.q[k], Ts)
        for part, rho in (("closed_loop", regulator_radius(Phi[c], Gam[ctrl], K)),
                          ("estimator", estimator_radius(Phi, C, L))):
            if not rho < 1.0:
                what = "closed loop" if part == "closed_loop" else "Kalman filter"
                raise ScenarioError('vibration.kind = "composite": the gains designed where the reference '
                                    f"starts leave the {what} unstable at t = {ref.t[k]:.3f} s of it "
                                    f"(spectral radius {rho:.3f}); change the weights or the robot")
            worst[part] = max(worst[part], rho)
    return worst


def composite_design(kind: CompositeControl, prepared) -> dict:
    """The stage's parameter vector, initial state and names, and the design's matrices.

    Parameters
    ----------
    kind : CompositeControl
        The stage's weights and settings.
    prepared : PreparedRun
        The run: its scenario (plant, sensors, simulation), nominal robot and reference.

    Returns
    -------
    dict
        ``vp``, ``state0``, ``names``, ``scratch``; ``K`` (n, nk), ``L`` (nx, n + m), the discrete
        model ``Phi``, ``Gam`` (torque input), ``C`` at the design point, the controlled indices ``ctrl``
        and ``radii``, the worst spectral radii of the loop and the estimator along the reference.

    Raises
    ------
    ScenarioError
        If the robot is one the stage cannot model (:func:`_model_scenario`), or a gain does not
        stabilise the loop or the estimator at the design point or along the reference.
    """
    sc, robot = _model_scenario(prepared.scenario), prepared.robot
    q0 = prepared.reference.q[0]
    plant = plant_of(sc, robot, q0)
    acc = accelerometer_of(sc.sensor)
    n, m, Ts = prepared.n, len(robot.axes), sc.simulation.Ts
    names = plant.state_names
    r = sum(1 for s in names if s.startswith("eta1_"))
    nx = plant.state0.size
    ctrl, lag = _indices(names, n, r)
    Phi, Gam = _discrete_model(plant, robot, q0, Ts)
    weights = ([kind.tip_error] * n + [kind.tip_rate] * n + [kind.deflection] * (n * r)
               + [kind.deflection_rate] * (n * r) + [kind.torque] * len(lag))
    c = np.ix_(ctrl, ctrl)
    K = lq_gain(Phi[c], Gam[ctrl], np.diag(1.0 / np.square(weights)), np.eye(n) / kind.torque**2,
                'vibration.kind = "composite": the LQ design')
    C = _output_matrix(plant, n, m)
    W = kind.torque_noise**2 * Gam @ Gam.T + 1e-18 * np.eye(nx)
    V = np.diag(np.square(_measurement_noise(prepared, acc, n, m)))
    L = kalman_gain(Phi, C, W, V, 'vibration.kind = "composite": the Kalman filter')
    radii = _check_path(sc, prepared, K, L, C, ctrl)
    mi, Kb, _ = bending_of(sc.plant).matrices(robot)
    Kinv = np.linalg.inv(Kb)
    gc, gb = Kinv @ mi.c, Kinv @ (mi.s - robot.dynamics.I_mot * mi.c)
    pp = plant.params
    arrays = [K.ravel(), L.ravel(), gc, gb, np.asarray(ctrl, dtype=float), np.full(m, acc.range), pp]
    offsets = np.cumsum([_H] + [a.size for a in arrays])
    oK, oL, ogc, ogb, octrl, orng, opp = offsets[:7]
    lp = math.exp(-2 * math.pi * kind.reference_hz * Ts) if kind.reference_hz else 0.0
    head = [n, m, r, nx, len(ctrl), Ts, sc.plant.substeps, 2 * n, opp, pp.size, oK, oL, ogc, ogb, octrl,
            orng, lp]
    vp = np.concatenate([np.asarray(head, dtype=float), *arrays])
    scratch = 1 + 5 * nx + 3 * n + m + len(ctrl)
    eta0 = plant.state0[2 * n:2 * n + n * r]
    state0 = np.concatenate([plant.state0, eta0, np.zeros(n * r), np.zeros(scratch)])
    bars = tuple(f"eta_bar{i + 1}_{j + 1}" for i in range(n) for j in range(r))
    bars += tuple(f"eta_bar_dot{i + 1}_{j + 1}" for i in range(n) for j in range(r))
    return {"vp": vp, "state0": state0, "names": tuple(f"{s}_hat" for s in names) + bars, "scratch": scratch,
            "K": K, "L": L, "Phi": Phi, "Gam": Gam, "C": C, "ctrl": ctrl, "radii": radii}
