r"""``[vibration] kind = "loop_shaping"``: piezo active damping by Glover–McFarlane H∞ loop shaping
(the paper's section 7.2), with observer-form anti-windup and an optional schedule over the workspace.

**Design** (built once per scenario, before the run):

1. At each design point ``X_i`` (the trajectory's stop points, or ``schedule_points`` points evenly
   spread over the segment between them, ends included), the identification experiment of
   :mod:`pkmctl.vibration.identification` is run on the simulated robot held there by its own
   controller: a periodic PRBS (or chirp) along the input direction ``d_i ∝ J(q_i)⁻¹ e_a`` into the
   amplifiers, the accelerometer reading on the motion axis ``a`` out; a modal model with
   ``fit_modes`` modes is fitted in ``fit_band_hz`` (:func:`pkmctl.vibration.reduced_model.identify`).
2. The model is sampled with a zero-order hold at ``T_s`` and shaped by ``W_1`` = the band-pass of
   :func:`pkmctl.lti.band_pass_weight` at the identified mode, gain
   ``weight_gain`` V/(m/s²), Tustin-prewarped there; the central controller of the **direct
   discrete** route is synthesised at ``γ = (1 + margin) γ_min`` (discrete Riccati equations,
   McFarlane & Glover 1992, IEEE TAC 37(6); Gu, Petkov & Konstantinov 2005, ch. 9 —
   :func:`pkmctl.control.glover_mcfarlane.loop_shaping_design`).
3. Verification in discrete time on the identified model: the closed-loop poles inside the unit
   circle and the achieved margin ``b(G_s, K_∞) ≥ 1/γ`` (its claim); a design that fails either is
   refused (:class:`~pkmctl.errors.SynthesisError`).

**Run** (compiled, :func:`loop_shaping_stage_step`): the measurement is the accelerometer's reading
on axis ``a`` less the reference's specific force there, ``y = f_a − (Ẍ_d,a − g_a)``: what the
motion does not explain (the vibration). Each design's controller runs
(:func:`pkmctl.control.anti_windup.loop_shaping_step`): ``u = C_k x + D_k y`` clipped to the
amplifier's input limit and, with ``anti_windup = true``, the observer form
``x⁺ = A_k x + B_k y + H (sat(u) − u)`` with the model-consistent ``H`` (Åström & Wittenmark 1997,
ch. 9); without it the state ignores the saturation. The voltage ``v = Σ w_i u_i`` is sent along
``Σ w_i d_i`` to the amplifiers: ``schedule = "nearest"`` takes the design point nearest to the
measured joint angles (``w`` one-hot), ``"interpolated"`` blends them with inverse-squared-distance
weights (Shepard 1968); with a single design point the two are the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.control.anti_windup import loop_shaping_step, pack_controller
from pkmctl.control.glover_mcfarlane import LoopShapingDesign, loop_shaping_design
from pkmctl.errors import ScenarioError, SynthesisError
from pkmctl.kernels import VIBRATION_STEP, Component
from pkmctl.lti import StateSpace, band_pass_weight, c2d
from pkmctl.plant.accelerometer import plane_gravity
from pkmctl.plant.bending import piezo_of
from pkmctl.schema import param, validate
from pkmctl.vibration.identification import Experiment, Identified, identify_cached

__all__ = [
    "Design", "LoopShapingDamping", "checked", "design_on", "loop_shaping_stage_step", "peak_mode_hz",
    "stage", "verification"
]

_H = 9
"""Header of the stage's parameters: ``[ND, P, N, AXIS, COLUMN, F0, SCHED, CP_LEN, ST_LEN]``."""


@kernel(VIBRATION_STEP)
def loop_shaping_stage_step(rp, vp, state, q_m, vhat, y_aux, ref, tau_prev, tau, u_aux):
    """The scheduled loop-shaping stage (module docstring); ``state = [v, w (ND) | per design …]``.

    Parameters
    ----------
    rp : ndarray
        The nominal robot's packed parameters (:mod:`pkmctl.robots.model`).
    vp : ndarray
        The stage's parameters: ``[ND, p, n, axis, reference column, f_0 (m/s²), scheduled, controller
        length, state length]``, then per design its input direction, its joint position (rad) and its
        packed controller.
    state : ndarray
        The stage's state, updated in place: see above.
    q_m : ndarray
        Quantized measured joint positions (rad), shape (n,).
    vhat : ndarray
        The observer's joint-velocity estimate (rad/s), shape (n,).
    y_aux : ndarray
        The platform accelerometer (m/s²), shape (a,); the entry ``axis`` is fed back.
    ref : ndarray
        The reference row (:data:`pkmctl.kernels.REFERENCE_ROW`).
    tau_prev : ndarray
        The joint torque sent in the previous period (N·m), shape (n,).
    tau : ndarray
        The controller's joint torque (N·m), left untouched.
    u_aux : ndarray
        Output: the auxiliary commands (the piezo amplifiers' input voltages, V), shape (p,).
    """
    nd, p, n = int(vp[0]), int(vp[1]), int(vp[2])
    axis, col, f0, sched = int(vp[3]), int(vp[4]), vp[5], int(vp[6])
    lc, lst = int(vp[7]), int(vp[8])
    od = _H
    oq = od + nd * p
    oc = oq + nd * n
    y = y_aux[axis] - ref[col] - f0
    best, total = 0, 0.0
    dmin = 1e300
    for i in range(nd):
        s = 0.0
        for j in range(n):
            e = q_m[j] - vp[oq + i * n + j]
            s += e * e
        if s < dmin:
            dmin, best = s, i
        state[1 + i] = 1.0 / max(s, 1e-300)
        total += state[1 + i]
    for i in range(nd):
        if sched == 0 or dmin < 1e-18:
            state[1 + i] = 1.0 if i == best else 0.0
        else:
            state[1 + i] /= total
    for j in range(p):
        u_aux[j] = 0.0
    v = 0.0
    base = 1 + nd
    for i in range(nd):
        o = base + i * (lst + 2)
        state[o + lst] = y
        loop_shaping_step(vp[oc + i * lc:oc + (i + 1) * lc], state[o:o + lst], state[o + lst:o + lst + 1],
                             state[o + lst + 1:o + lst + 2])
        w = state[1 + i]
        v += w * state[o + lst + 1]
        for j in range(p):
            u_aux[j] += w * vp[od + i * p + j] * state[o + lst + 1]
    state[0] = v


@dataclass(frozen=True)
class Design:
    """One design point's identified model and controller.

    Parameters
    ----------
    identified : Identified
        The experiment and the fitted model.
    design : LoopShapingDesign
        The discrete Glover–McFarlane design on it.
    """

    identified: Identified
    design: LoopShapingDesign

    @property
    def mode_hz(self) -> float:
        """The identified mode the weight is centred on, Hz."""
        return peak_mode_hz(self.identified.fit)

    def verification(self) -> dict:
        """``{"stable", "epsilon_max", "epsilon_claimed", "epsilon_achieved"}`` in discrete time."""
        return verification(self.design)


def peak_mode_hz(fit) -> float:
    """The mode of an identified model whose response peaks highest, Hz (where the weight is centred).

    Parameters
    ----------
    fit : ModalFit
        The identified model (:func:`pkmctl.vibration.reduced_model.identify`).
    """
    return float(fit.frequencies_hz[np.argmax(np.abs(fit.freqresp(fit.frequencies_hz)))])


def design_on(fit, Ts: float, weight_gain: float, weight_zeta: float, margin: float) -> LoopShapingDesign:
    """The discrete Glover–McFarlane design on an identified model (module docstring, step 2).

    Parameters
    ----------
    fit : ModalFit
        The identified model, V → m/s² (continuous).
    Ts : float
        Sampling period, s (the model is sampled with a zero-order hold).
    weight_gain : float
        Gain of the band-pass weight ``W_1`` at the identified mode, V/(m/s²).
    weight_zeta : float
        Damping of the weight.
    margin : float
        ``γ = (1 + margin) γ_min``.
    """
    f_mode = peak_mode_hz(fit)
    G = c2d(StateSpace(*fit.abcd), Ts, "zoh")
    W1 = c2d(band_pass_weight(f_mode, weight_gain, weight_zeta), Ts, "tustin", f_mode)
    return loop_shaping_design(G, W1, None, margin, route="discrete")


def verification(design: LoopShapingDesign) -> dict:
    """``{"stable", "epsilon_max", "epsilon_claimed", "epsilon_achieved"}`` of a discrete design on its model.

    Parameters
    ----------
    design : LoopShapingDesign
        A ``"discrete"``-route design.
    """
    return {"stable": bool(np.all(np.abs(design.closed_loop_poles()) < 1.0)),
            "epsilon_max": design.epsilon_max, "epsilon_claimed": design.epsilon_claimed,
            "epsilon_achieved": design.achieved_margin()}


def checked(design: LoopShapingDesign, where: str) -> LoopShapingDesign:
    """``design`` if it is stable on its model and achieves its claimed margin, else refused.

    Parameters
    ----------
    design : LoopShapingDesign
        A ``"discrete"``-route design.
    where : str
        Where it was designed, for the error's message.

    Raises
    ------
    SynthesisError
        If the design fails its discrete verification.
    """
    check = verification(design)
    if not check["stable"] or check["epsilon_achieved"] < check["epsilon_claimed"] * (1 - 1e-6):
        raise SynthesisError(f"the loop-shaping design {where} fails its discrete verification: {check}")
    return design


@dataclass(frozen=True)
class LoopShapingDamping:
    """Piezo active damping by H∞ loop shaping on an identified reduced model (module docstring).

    Parameters
    ----------
    anti_windup : bool
        Observer-form anti-windup on the amplifier's saturation.
    margin : float
        ``γ = (1 + margin) γ_min``.
    weight_gain : float
        Gain of the band-pass weight ``W_1`` at the mode, V/(m/s²).
    weight_zeta : float
        Damping of the band-pass weight.
    schedule : str
        ``"nearest"`` or ``"interpolated"`` (module docstring).
    schedule_points : int
        Design points: 1 (the trajectory's last stop point), 2 (both stop points) or more (evenly
        spread over the segment between them).
    axis : int
        Task axis of the measurement and of the damping (0: x, the motion's axis).
    signal : str
        Identification excitation, ``"prbs"`` or ``"chirp"``.
    amplitude : float
        Excitation level, V.
    fit_modes : int
        Modes of the reduced model.
    fit_band_hz : list of float
        Band of the fit, Hz.
    """

    kind = "loop_shaping"
    section = "vibration"
    needs = ("piezo", "accelerometer")

    anti_windup: bool = param(True)
    margin: float = param(0.3, gt=0.0, max=100.0)
    weight_gain: float = param(1.0, unit="V/(m/s²)", gt=0.0, max=1e4)
    weight_zeta: float = param(0.7, gt=0.0, max=10.0)
    schedule: str = param("nearest", choices=("nearest", "interpolated"))
    schedule_points: int = param(1, min=1, max=9)
    axis: int = param(0, min=0, max=2)
    signal: str = param("prbs", choices=("prbs", "chirp"))
    amplitude: float = param(6.0, unit="V", gt=0.0, max=1e3)
    fit_modes: int = param(1, min=1, max=4)
    fit_band_hz: tuple[float, float] = param((20.0, 200.0), unit="Hz", gt=0.0, max=1e4)

    def __post_init__(self) -> None:
        validate(self)
        lo, hi = self.fit_band_hz
        if not lo < hi:
            raise ScenarioError(f"vibration.fit_band_hz = [{lo:g}, {hi:g}] Hz must be [low, high] with low < "
                                "high")

    def check_band(self, Ts: float, experiment: Experiment) -> None:
        """Refuse a fit band the identification cannot resolve at the sampling period ``Ts`` (s): above
        the Nyquist frequency, or narrower than four of the excitation's frequency lines.

        Parameters
        ----------
        Ts : float
            Sampling period, s.
        experiment : Experiment
            The identification experiment (its excitation's period sets the line spacing).
        """
        lo, hi = self.fit_band_hz
        nyquist = 0.5 / Ts
        if hi > nyquist:
            raise ScenarioError(f"vibration.fit_band_hz = [{lo:g}, {hi:g}] Hz reaches above the Nyquist "
                                f"frequency {nyquist:g} Hz of simulation.Ts = {Ts:g} s")
        spacing = experiment.resolution_hz(1.0 / Ts)
        if hi - lo < 4 * spacing:
            raise ScenarioError(f"vibration.fit_band_hz = [{lo:g}, {hi:g}] Hz holds fewer than 4 of the "
                                f"identification's frequency lines ({spacing:.3g} Hz apart): widen it")

    def design_points(self, prepared) -> list[np.ndarray]:
        """The design points, m (class docstring).

        Parameters
        ----------
        prepared : PreparedRun
            The run whose trajectory's end points span the design points.
        """
        Xi, Xf = prepared.scenario.trajectory.for_robot(prepared.robot).endpoints()
        if self.schedule_points == 1:
            return [np.asarray(Xf, dtype=float)]
        return [Xi + s * (Xf - Xi) for s in np.linspace(0.0, 1.0, self.schedule_points)]

    def designs(self, prepared, points=None) -> list[Design]:
        """Identify and design at each point (default :meth:`design_points`), verified.

        Parameters
        ----------
        prepared : PreparedRun
            The run identified on.
        points : list of ndarray, optional
            Platform positions of the designs (m); default :meth:`design_points`.

        Raises
        ------
        SynthesisError
            If a design is unstable on its model or misses its claimed margin.
        """
        Ts = prepared.scenario.simulation.Ts
        experiment = Experiment(self.signal, self.amplitude, 4, self.fit_modes, tuple(self.fit_band_hz))
        self.check_band(Ts, experiment)
        out = []
        for X in points if points is not None else self.design_points(prepared):
            idf = identify_cached(prepared, X, self.axis, experiment)
            out.append(self._design(idf, Ts))
        return out

    def _design(self, idf: Identified, Ts: float) -> Design:
        d = design_on(idf.fit, Ts, self.weight_gain, self.weight_zeta, self.margin)
        return Design(idf, checked(d, f"at X = {np.round(idf.X, 4).tolist()} m"))

    def build(self, prepared, designs: list[Design] | None = None) -> Component:
        """The compiled stage for ``prepared`` (designs identified on it unless given).

        Parameters
        ----------
        prepared : PreparedRun
            The run.
        designs : list of Design, optional
            Verified designs; identified on ``prepared`` (:meth:`designs`) when not given.
        """
        designs = designs if designs is not None else self.designs(prepared)
        return stage(prepared, designs, self.anti_windup, self.schedule, self.axis)


def stage(prepared, designs: list[Design], anti_windup: bool, schedule: str, axis: int) -> Component:
    """The compiled stage of ``designs`` on the run ``prepared`` (its amplifier, its reference layout).

    Parameters
    ----------
    prepared : PreparedRun
        The run: its amplifier's input limit (V), its robot and reference layout.
    designs : list of Design
        The designs, of the same order, one per scheduling point.
    anti_windup : bool
        Pack the controllers with the anti-windup on the amplifier's limit.
    schedule : str
        ``"nearest"`` (the design nearest the joint position) or ``"interpolated"``.
    axis : int
        Task axis of the measurement and of the damping (0: x).
    """
    amp = piezo_of(prepared.scenario.plant).amplifier
    n, m = prepared.n, len(prepared.robot.axes)
    packed = [pack_controller(d.design, amp.input_limit, anti_windup=anti_windup) for d in designs]
    lc, lst = packed[0][0].size, packed[0][1].size
    if any(cp.size != lc for cp, _ in packed):
        raise SynthesisError("the scheduled designs must have the same order")
    vert = prepared.robot.vertical_axis
    g = plane_gravity(prepared.robot)
    f0 = -g if axis == vert else 0.0
    head = [len(designs), n, n, axis, 3 * n + 2 * m + axis, f0, 0 if schedule == "nearest" else 1, lc, lst]
    vp = np.concatenate([head, *[d.identified.direction for d in designs], *[d.identified.q for d in designs],
                         *[cp for cp, _ in packed]])
    nd = len(designs)
    state0 = np.zeros(1 + nd + nd * (lst + 2))
    names = ("v", *[f"w{i + 1}" for i in range(nd)])
    aw = "with" if anti_windup else "without"
    return Component(f"loop_shaping ({nd} design{'s' * (nd > 1)}, {aw} anti-windup)", loop_shaping_stage_step,
                     vp, state0, names, scratch=state0.size - len(names))
