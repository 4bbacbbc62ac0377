r"""Arm bending: the assumed modes of each arm, a beam clamped at its hub carrying the elbow (section 7).

**Kinematics.** Arm ``i`` is a uniform Euler–Bernoulli beam of length ``l`` clamped at the hub, whose
angle is ``θ_i``; its deflection is ``w_i(x, t) = Σ_j φ_j(x/l) η_ij(t)`` (``r`` = 1 or 2 assumed modes,
``η`` in m). The forearm is pinned at the beam's tip, so the rest of the robot sees the **tip angle**
``q_i = θ_i + w_i(l)/l = θ_i + Σ_j c_j η_ij``, ``c_j = φ_j(1)/l`` (exact to first order in ``w``: the
tip's radius changes by ``w²/2l``, a micrometre for a millimetre of deflection). The plant's state
starts with the tip angles ``[q, q̇]``, so the platform position the loop logs (``X_true``) includes
the arms' bending; the encoders are on the motors, which turn with the hubs.

**Mode shapes** (Meirovitch 2001, *Fundamentals of Vibrations*, §8.13; Blevins 1979, *Formulas for
Natural Frequency and Mode Shape*, table 8-1): with the tip mass ratio ``μ = m_t/(ρl)``,
``φ(ξ) = cosh βlξ − cos βlξ − σ(sinh βlξ − sin βlξ)``, ``σ = (cosh βl + cos βl)/(sinh βl + sin βl)``,
``βl`` the roots of ``1 + cos βl cosh βl + μβl (cos βl sinh βl − sin βl cosh βl) = 0``; each shape is
scaled to ``max |φ| = 1``. The tip mass is what the elbow carries at the workspace centre: the
arm-side inertia beyond the arm's own, ``m_t = (M_arm(q_c) − I_arm)_ii / l²`` (Par2: the plate and
the half forearms through ``J_mᵀ M_tot J_m``, 0.66 kg). The beam's density makes its rigid
inertia the arm's, ``ρl³/3 = I_arm`` (Table 2 lumps the elbow's half forearm into ``I_arm``; it is
spread along the beam here).

**Dynamics** (Lagrange's equations; Book 1984, IJRR 3(3); De Luca & Siciliano 1991, IEEE SMC
21(4), without their second-order foreshortening terms). With ``ψ_j(ξ) = φ_j(ξ) − φ_j(1)ξ`` the
deflection from the chord, the beam's kinetic energy is
``½ I_arm q̇² + q̇ Σ s_j η̇_j + ½ η̇ᵀ m η̇``, ``s_j = ρl² ∫ξψ_j``, ``m_jk = ρl ∫ψ_jψ_k``; its strain
energy ``½ ηᵀ K η``, ``K_jk = (EI/l³) ∫φ_j''φ_k''``. The hub carries the hub inertia ``I_h``
(the rotor, ``I_mot``, when the transmission is rigid; 0 when a compliant transmission
(:mod:`pkmctl.plant.flexible`) separates the rotor) and the hub torque ``τ_h`` acts on
``θ = q − Cη``. In the coordinates ``(q, η)``::

    [𝒜(q)  ℬ ] [q̈]   [ τ_h − h(q, q̇)                            ]
    [ℬᵀ    𝒟 ] [η̈] = [ −Cᵀτ_h − Kη − Dη̇ + B_p (V − V_mid)          ]

``𝒜 = M_arm(q) + I_h·1`` and ``h`` (Coriolis, gravity at the tip angles) are the robot's own full
model (with ``I_mot = I_h``, no friction), ``ℬ = blockdiag(s − I_h c)``, ``𝒟 = blockdiag(m + I_h c cᵀ)``;
``B_p`` the piezo patches' modal forces (:mod:`pkmctl.plant.piezo`). The derivative solves it by the
Schur complement of ``𝒜``, whose inverse comes from ``n + 1`` calls of the robot's forward dynamics
(robot-independent). Rigid transmission: ``τ_h = τ_eff − f_v θ̇``; compliant:
``τ_h = k(θ_m − θ) + c(θ̇_m − θ̇)`` and ``I_mot θ̈_m = τ_eff − τ_h − f_v θ̇_m``, ``τ_eff`` the drives'
torque (:mod:`pkmctl.plant.actuation`).

**Configuration.** ``EI`` is set by the **first bending frequency with the hubs held** at the workspace
centre, ``f_b`` (the hubs held as a stiff position loop holds them at a stop point: what the residual
vibration rings at), from ``K v = ω² M_held v``, ``M_held = Tᵀ M T``, ``q = Cη``, whose
frequencies scale exactly as ``√EI``. The damping is stiffness-proportional, ``D = (2ζ/ω_b) K``:
the first held mode has ratio ``ζ``, higher ones ``ζ ω/ω_b``. Gravity's stiffness (~1 % of ``K``'s
at 40 Hz) is left out of the configuration. The plant starts in static equilibrium: the beams sag
under gravity (``K η_0 = −Cᵀ τ_hold``).

**Auxiliary channels** (:mod:`pkmctl.plant.auxiliary`): with piezo patches the plant's inputs are
``[τ (n), v_in (n)]``, the amplifiers' input voltages (one per arm), and each amplifier is a state
(:mod:`pkmctl.plant.piezo`); with an accelerometer its sensed vector ends with the platform
accelerometer's filtered specific force (:mod:`pkmctl.plant.accelerometer`), also states. A plant
given only the ``n`` torques (the runtime's robots) leaves the patches at their bias, and one asked
for only ``2n`` sensed entries leaves the accelerometer out.

State: ``[q, q̇ (n each) | η, η̇ (nr each) | θ_m, θ̇_m (n each, compliant transmission) | τ_a (n,
current loop) | V_a (n, amplifiers) | y (m, accelerometer)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit
from scipy.linalg import block_diag, eigh

from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.kernels import PLANT_CHECK, PLANT_DERIV, PLANT_SENSE
from pkmctl.plant.accelerometer import Accelerometer, plane_gravity
from pkmctl.plant.actuation import FIELDS as ACTUATION_FIELDS
from pkmctl.plant.actuation import ActuationPacked, actuation_block, effective_torque, lag_rates, lag_states
from pkmctl.plant.beam_modes import (
    BeamModes,
    ModalIntegrals,
    arm_inertia,
    clamped_mass_modes,
    held_bending_frequencies,
    mass_matrix,
    modal_integrals,
    tip_mass,
)
from pkmctl.plant.component import Plant
from pkmctl.plant.flexible import Transmission
from pkmctl.plant.piezo import Amplifier, AmplifierPacked, PiezoPatches, amplifier_output, amplifier_rate
from pkmctl.plant.rigid import holding_torque
from pkmctl.robots import model

__all__ = [
    "ACTUATION_FIXED", "BeamModes", "Bending", "BendingPacked", "ModalIntegrals", "arm_inertia",
    "bending_check", "bending_deriv", "bending_of", "bending_plant", "bending_sense", "clamped_mass_modes",
    "free_frequencies", "held_bending_frequencies", "mass_matrix", "modal_integrals", "piezo_of", "tip_mass"
]


ACTUATION_FIXED = int(ActuationPacked.PER_MOTOR)


_STIFF_STEP = 2.5
"""Largest ``ω h`` of a first-order state (amplifier, accelerometer) the RK4 step is allowed (its real-axis
stability limit is 2.785)."""


@dataclass(frozen=True)
class Bending:
    """The bending of every arm, by its first frequency with the hubs held at the workspace centre.

    Parameters
    ----------
    f_b : float
        First bending natural frequency with the hubs held, at the workspace centre, Hz.
    zeta : float
        Damping ratio of that mode (stiffness-proportional damping).
    modes : int
        Assumed modes per arm, 1 or 2.
    """

    f_b: float = 40.0
    zeta: float = 0.01
    modes: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.f_b) and self.f_b > 0):
            raise ValueError(f"the bending frequency must be positive, got {self.f_b!r}")
        if self.modes not in (1, 2):
            raise ValueError(f"one or two bending modes per arm, got {self.modes!r}")

    def beam(self, robot) -> tuple[BeamModes, ModalIntegrals]:
        """The mode shapes and the modal coefficients (``K`` per unit ``EI``) of ``robot``'s arms.

        Parameters
        ----------
        robot
            The robot whose arms bend (arm length, inertia, the mass the elbow carries).
        """
        l = robot.geometry.l
        rho = 3.0 * arm_inertia(robot) / l**3
        modes = clamped_mass_modes(round(tip_mass(robot) / (rho * l), 12), self.modes)
        return modes, modal_integrals(modes, l, rho)

    def rigidity(self, robot) -> float:
        """``EI`` (N·m²) giving ``f_b`` with the hubs held at the workspace centre.

        Parameters
        ----------
        robot
            The robot whose arms bend.
        """
        _, mi = self.beam(robot)
        f1 = held_bending_frequencies(robot, robot.igm(robot.centre), mi, 1.0)[0]
        return (self.f_b / f1) ** 2

    def matrices(self, robot) -> tuple[ModalIntegrals, np.ndarray, np.ndarray]:
        """``(coefficients, K, D)`` of one arm: stiffness (N/m) and damping (N·s/m), ``r × r``.

        Parameters
        ----------
        robot
            The robot whose arms bend.
        """
        _, mi = self.beam(robot)
        K = self.rigidity(robot) * mi.kappa
        return mi, K, 2 * self.zeta / (2 * math.pi * self.f_b) * K


def free_frequencies(robot, q, bending: Bending, transmission_k: float | None = None) -> np.ndarray:
    """Elastic frequencies (Hz, ascending) of the free structure (no control) at tip angles ``q``.

    Parameters
    ----------
    robot : Robot
        The robot (its ``I_mot`` on the hubs, or on the rotors behind the transmission).
    q : ndarray, shape (n,)
        Tip angles, rad.
    bending : Bending
        The arms' bending.
    transmission_k : float, optional
        Stiffness of a compliant transmission, N·m/rad (None: rigid).
    """
    n = robot.n_joints
    mi, Kb, _ = bending.matrices(robot)
    I_h = 0.0 if transmission_k else robot.dynamics.I_mot
    M, C = mass_matrix(robot, q, mi, I_h)
    K = np.zeros_like(M)
    K[n:, n:] = np.kron(np.eye(n), Kb)
    if transmission_k:  # rotors θ_m in front: V += ½k(θ_m − θ)², θ = q − Cη
        M = block_diag(robot.dynamics.I_mot * np.eye(n), M)
        L = np.hstack([np.eye(n), -np.eye(n), C])
        K = block_diag(np.zeros((n, n)), K) + transmission_k * L.T @ L
    rigid = n
    w2 = np.sort(eigh(K, M, eigvals_only=True))[rigid:]
    return np.sqrt(np.clip(w2, 0, None)) / (2 * math.pi)


def bending_of(config) -> Bending | None:
    """The ``[plant]`` section's arm bending, or None when ``bending_hz = 0``.

    Parameters
    ----------
    config
        The ``[plant]`` section: ``bending_hz`` (Hz), ``bending_zeta`` and ``bending_modes``.
    """
    f_b = getattr(config, "bending_hz", 0.0)
    if not f_b:
        return None
    return Bending(f_b, config.bending_zeta, config.bending_modes)


def piezo_of(config) -> PiezoPatches | None:
    """The ``[plant]`` section's piezo patches and amplifiers, or None.

    Parameters
    ----------
    config
        The ``[plant]`` section: ``piezo`` (on or off), ``piezo_k_p`` (N·m/V), ``piezo_x`` (m),
        ``amplifier_gain`` (V/V), ``amplifier_input`` (±V), ``amplifier_output`` (V) and
        ``amplifier_hz`` (Hz).
    """
    if not getattr(config, "piezo", False):
        return None
    lo, hi = config.amplifier_output
    amp = Amplifier(config.amplifier_gain, config.amplifier_input, lo, hi, config.amplifier_hz)
    return PiezoPatches(config.piezo_k_p, tuple(config.piezo_x), amp)


class BendingPacked(IntEnum):
    """Layout of the bending plant's block, after the robot's packed vector and the actuation block.

    Parameters: ``[robot (R) | actuation block | this block | current-loop flag | R]``. After the
    header below, at ``ARRAYS``: ``c (r)``, ``b = s − I_h c (r)``, ``𝒟 (r×r)``, ``K (r×r)``,
    ``D (r×r)``, ``B_p (r)``, the amplifier block (:class:`~pkmctl.plant.piezo.AmplifierPacked`),
    the vertical unit vector (m), then the derivative's working memory (:func:`_scratch_offsets`).
    """

    N = 0
    R = 1
    M = 2
    TRANSMISSION = 3
    I_MOT = 4
    K_T = 5
    C_T = 6
    F_V = 7
    G = 8
    ACC_OMEGA = 9
    O_ETA = 10
    O_MOTOR = 11
    O_LAG = 12
    O_AMP = 13
    O_ACC = 14
    N_PIEZO = 15
    N_ACC = 16
    ARRAYS = 17


_B = BendingPacked


_AMP = len(AmplifierPacked)


def _array_offsets(n: int, r: int, m: int) -> dict[str, int]:
    """Offsets (from the block's start) of the arrays after the header and of the working memory,
    in the order :func:`_offsets` computes them in compiled code."""
    o, out = int(_B.ARRAYS), {}
    for name, size in (("c", r), ("b", r), ("Dm", r * r), ("K", r * r), ("D", r * r), ("Bp", r),
                       ("amp", _AMP), ("vert", m), ("zero", n), ("unit", n), ("F0", n), ("col", n),
                       ("Ainv", n * n), ("tauh", n), ("hub", n), ("rates", n), ("lag", n),
                       ("S", (n * r) ** 2), ("rhs", n * r), ("J", m * n), ("X", m), ("jd", m), ("end", 0)):
        out[name] = o
        o += size
    return out


@njit(inline="always")
def _offsets(f0, n, r, m):
    """The absolute offsets of :func:`_array_offsets` (same order), as a tuple."""
    oc = f0 + _B.ARRAYS
    ob = oc + r
    oDm = ob + r
    oK = oDm + r * r
    oD = oK + r * r
    oBp = oD + r * r
    oamp = oBp + r
    overt = oamp + _AMP
    ozero = overt + m
    ounit = ozero + n
    oF0 = ounit + n
    ocol = oF0 + n
    oAi = ocol + n
    otauh = oAi + n * n
    ohub = otauh + n
    orates = ohub + n
    olag = orates + n
    oS = olag + n
    orhs = oS + (n * r) * (n * r)
    oJ = orhs + n * r
    oX = oJ + m * n
    ojd = oX + m
    return (oc, ob, oDm, oK, oD, oBp, oamp, overt, ozero, ounit, oF0, ocol, oAi, otauh, ohub, orates, olag,
            oS, orhs, oJ, oX, ojd)


@njit(inline="always")
def _solve_in_place(pp, o, rhs, nr):
    """Solve ``S x = rhs`` (``S`` row-major ``nr × nr`` at ``pp[o:]``, symmetric positive definite) by
    Gaussian elimination without pivoting; ``x`` overwrites ``pp[rhs:rhs+nr]``, ``S`` is destroyed."""
    for k in range(nr):
        piv = pp[o + k * nr + k]
        for i in range(k + 1, nr):
            f = pp[o + i * nr + k] / piv
            if f != 0.0:
                for j in range(k, nr):
                    pp[o + i * nr + j] -= f * pp[o + k * nr + j]
                pp[rhs + i] -= f * pp[rhs + k]
    for k in range(nr - 1, -1, -1):
        acc = pp[rhs + k]
        for j in range(k + 1, nr):
            acc -= pp[o + k * nr + j] * pp[rhs + j]
        pp[rhs + k] = acc / pp[o + k * nr + k]


@njit(inline="always")
def _hub_torques(pp, f0, a0, x, u, n, r, offs):
    """The hub torques τ_h into their scratch, and the rotors' and the current loops' rates into ``dx``
    later (returns nothing; ``offs`` from :func:`_offsets`). Also leaves the hub angles and rates."""
    oc, otauh, ohub, orates, olag = offs[0], offs[13], offs[14], offs[15], offs[16]
    eta = int(pp[f0 + _B.O_ETA])
    etad = eta + n * r
    om, ol = int(pp[f0 + _B.O_MOTOR]), int(pp[f0 + _B.O_LAG])
    trans = om >= 0
    for i in range(n):  # hub angles and rates θ = q − Cη
        th, thd = x[i], x[n + i]
        for j in range(r):
            th -= pp[oc + j] * x[eta + i * r + j]
            thd -= pp[oc + j] * x[etad + i * r + j]
        pp[otauh + i] = th
        pp[ohub + i] = thd
        pp[orates + i] = x[om + n + i] if trans else thd  # the motor rate the drives' friction sees
        if ol >= 0:
            pp[olag + i] = x[ol + i]
    o = effective_torque(pp, a0, pp, u, orates, olag if ol >= 0 else -1, n)
    fv = pp[f0 + _B.F_V]
    for i in range(n):
        t = u[i] if o < 0 else pp[o + i]
        if trans:
            pp[otauh + i] = (pp[f0 + _B.K_T] * (x[om + i] - pp[otauh + i])
                             + pp[f0 + _B.C_T] * (x[om + n + i] - pp[ohub + i]))
            pp[orates + i] = (t - pp[otauh + i] - fv * x[om + n + i]) / pp[f0 + _B.I_MOT]  # θ̈_m
        else:
            pp[otauh + i] = t - fv * pp[ohub + i]


@njit(inline="always")
def _inverse_inertia(pp, x, n, offs):
    """``F0 = −𝒜⁻¹h`` and the columns of ``𝒜⁻¹`` from ``n + 1`` calls of the robot's forward dynamics."""
    ozero, ounit, oF0, ocol, oAi = offs[8], offs[9], offs[10], offs[11], offs[12]
    model.forward_dynamics(pp, x, 0, pp, ozero, pp, oF0)
    for i in range(n):
        for k in range(n):
            pp[ounit + k] = 1.0 if k == i else 0.0
        model.forward_dynamics(pp, x, 0, pp, ounit, pp, ocol)
        for k in range(n):
            pp[oAi + k * n + i] = pp[ocol + k] - pp[oF0 + k]


@njit(inline="always")
def _modal_system(pp, f0, x, u, dx, n, r, offs):
    """Assemble ``(𝒟 − ℬᵀ𝒜⁻¹ℬ) η̈ = −Cᵀτ_h − Kη − Dη̇ + B_p ΔV − ℬᵀ(F0 + 𝒜⁻¹τ_h)`` (and the amplifiers'
    rates into ``dx``)."""
    oc, ob, oDm, oK, oD, oBp, oamp = offs[0], offs[1], offs[2], offs[3], offs[4], offs[5], offs[6]
    oF0, oAi, otauh, oS, orhs = offs[10], offs[12], offs[13], offs[17], offs[18]
    nr = n * r
    eta = int(pp[f0 + _B.O_ETA])
    etad = eta + nr
    ov = int(pp[f0 + _B.O_AMP])
    driven = u.shape[0] >= 2 * n  # the amplifiers' inputs follow the torques
    for i in range(n):
        base = pp[oF0 + i]
        for k in range(n):
            base += pp[oAi + i * n + k] * pp[otauh + k]
        dV = 0.0
        if ov >= 0:
            dV = amplifier_output(pp, oamp, x[ov + i]) - pp[oamp + AmplifierPacked.BIAS]
            dx[ov + i] = amplifier_rate(pp, oamp, x[ov + i], u[n + i] if driven else 0.0)
        for j in range(r):
            row = i * r + j
            acc = -pp[oc + j] * pp[otauh + i] + pp[oBp + j] * dV - pp[ob + j] * base
            for l2 in range(r):
                acc -= pp[oK + j * r + l2] * x[eta + i * r + l2] + pp[oD + j * r + l2] * x[etad + i * r + l2]
            pp[orhs + row] = acc
            for k in range(n):
                for l2 in range(r):
                    s = -pp[ob + j] * pp[oAi + i * n + k] * pp[ob + l2]
                    if k == i:
                        s += pp[oDm + j * r + l2]
                    pp[oS + row * nr + k * r + l2] = s


@kernel(PLANT_DERIV)
def bending_deriv(pp, x, u, dx):
    """``ẋ`` of the bending plant (module docstring); ``u = [τ (n), v_in (n)]``, or just ``τ``.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters (their working memory is written).
    x : ndarray of float64
        The state (module docstring): ``[q, q̇]`` (rad, rad/s), the modal coordinates ``η, η̇`` (m,
        m/s), then the motor side, the current loop, the amplifiers and the accelerometer when present.
    u : ndarray of float64
        The input: joint torques (N·m), then the amplifiers' input voltages (V) when there are patches.
    dx : ndarray of float64
        Written with ``ẋ``.
    """
    end = pp.shape[0]
    a0, f0 = int(pp[end - 1]), int(pp[end - 3])
    n, r, m = int(pp[f0 + _B.N]), int(pp[f0 + _B.R]), int(pp[f0 + _B.M])
    offs = _offsets(f0, n, r, m)
    ob, oAi, otauh, orates, oS, orhs = offs[1], offs[12], offs[13], offs[15], offs[17], offs[18]
    oF0, overt, oJ, oX, ojd = offs[10], offs[7], offs[19], offs[20], offs[21]
    eta = int(pp[f0 + _B.O_ETA])
    etad = eta + n * r
    om, ol, oy = int(pp[f0 + _B.O_MOTOR]), int(pp[f0 + _B.O_LAG]), int(pp[f0 + _B.O_ACC])
    _hub_torques(pp, f0, a0, x, u, n, r, offs)
    for i in range(n):
        dx[i] = x[n + i]
        if om >= 0:
            dx[om + i] = x[om + n + i]
            dx[om + n + i] = pp[orates + i]
    for j in range(n * r):
        dx[eta + j] = x[etad + j]
    if ol >= 0:
        lag_rates(pp, a0, x, u, ol, dx, n)
    _inverse_inertia(pp, x, n, offs)
    _modal_system(pp, f0, x, u, dx, n, r, offs)
    _solve_in_place(pp, oS, orhs, n * r)
    for i in range(n):  # q̈ = F0 + 𝒜⁻¹(τ_h − ℬη̈)
        acc = pp[oF0 + i]
        for k in range(n):
            w = pp[otauh + k]
            for l2 in range(r):
                w -= pp[ob + l2] * pp[orhs + k * r + l2]
            acc += pp[oAi + i * n + k] * w
        dx[n + i] = acc
    for j in range(n * r):
        dx[etad + j] = pp[orhs + j]
    if oy >= 0:  # the accelerometer's low-pass of the specific force J q̈ + J̇q̇ − g_vec
        J = pp[oJ:oJ + m * n].reshape((m, n))
        model.kinematics(pp, x[:n], x[n:2 * n], pp[oX:oX + m], J, pp[ojd:ojd + m])
        w = pp[f0 + _B.ACC_OMEGA]
        for a in range(m):
            f = pp[ojd + a] - pp[f0 + _B.G] * pp[overt + a]
            for k in range(n):
                f += J[a, k] * dx[n + k]
            dx[oy + a] = w * (f - x[oy + a])


@kernel(PLANT_SENSE)
def bending_sense(pp, x, y):
    """The encoders on the motors (the hubs, or the rotors behind a compliant transmission), their
    true rates, then — when ``y`` has room — the accelerometer's filtered specific force.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters.
    x : ndarray of float64
        The state (module docstring).
    y : ndarray of float64
        Written: encoder positions (rad), rates (rad/s), then the accelerometer's filtered specific
        force (m/s²) if it has room for it.
    """
    end = pp.shape[0]
    f0 = int(pp[end - 3])
    n, r = int(pp[f0 + _B.N]), int(pp[f0 + _B.R])
    oc = f0 + _B.ARRAYS
    eta = int(pp[f0 + _B.O_ETA])
    om, oy, na = int(pp[f0 + _B.O_MOTOR]), int(pp[f0 + _B.O_ACC]), int(pp[f0 + _B.N_ACC])
    for i in range(n):
        if om >= 0:
            y[i], y[n + i] = x[om + i], x[om + n + i]
        else:
            th, thd = x[i], x[n + i]
            for j in range(r):
                th -= pp[oc + j] * x[eta + i * r + j]
                thd -= pp[oc + j] * x[eta + n * r + i * r + j]
            y[i], y[n + i] = th, thd
    if oy >= 0 and y.shape[0] >= 2 * n + na:
        for a in range(na):
            y[2 * n + a] = x[oy + a]


@kernel(PLANT_CHECK)
def bending_check(pp, x):
    """Robot status of the tip-side configuration (the first n entries).

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters.
    x : ndarray of float64
        The state; its first n entries are the joint angles, rad.
    """
    return model.configuration_status(pp, x)


def _layout(n: int, r: int, m: int, transmission: bool, lag: bool, piezo: bool, accel: bool
            ) -> dict[str, int]:
    """Offsets of the state blocks (−1 for an absent one) and the state's size."""
    o = {"eta": 2 * n}
    nxt = 2 * n + 2 * n * r
    for name, present, size in (("motor", transmission, 2 * n), ("lag", lag, n), ("amp", piezo, n),
                                ("acc", accel, m)):
        o[name] = nxt if present else -1
        nxt += size if present else 0
    o["size"] = nxt
    return o


def _state_names(n: int, r: int, m: int, layout: dict, axes) -> tuple[str, ...]:
    names = [f"{s}{i + 1}" for s in ("q", "qdot") for i in range(n)]
    names += [f"{s}{i + 1}_{j + 1}" for s in ("eta", "eta_dot") for i in range(n) for j in range(r)]
    if layout["motor"] >= 0:
        names += [f"{s}{i + 1}" for s in ("theta_m", "theta_m_dot") for i in range(n)]
    names += [f"tau_a{i + 1}" for i in range(n)] if layout["lag"] >= 0 else []
    names += [f"V_amp{i + 1}" for i in range(n)] if layout["amp"] >= 0 else []
    names += [f"accel_{ax}" for ax in axes[:m]] if layout["acc"] >= 0 else []
    return tuple(names)


def bending_plant(robot, q0, config, transmission: Transmission | None = None, sensor=None) -> Plant:
    """The plant of ``robot`` with bending arms, at rest at tip angles ``q0`` rad, in static equilibrium.

    Parameters
    ----------
    robot : Robot
        The true robot (payload included).
    q0 : ndarray, shape (n,)
        Initial tip angles, rad.
    config : PlantConfig
        The ``[plant]`` section: ``bending_hz``, ``bending_zeta``, ``bending_modes``, the drives'
        imperfections and the piezo patches (``piezo`` and the ``piezo_*``, ``amplifier_*`` keys).
    transmission : Transmission, optional
        A compliant motor–arm transmission in front of each hub (None: rigid).
    sensor : SensorConfig, optional
        The ``[sensor]`` section: its accelerometer (``accelerometer`` and the ``accelerometer_*``
        keys); None: no accelerometer.

    Raises
    ------
    ScenarioError
        If the patches do not fit on the arm.
    """
    from pkmctl.plant.accelerometer import accelerometer_of

    bending = bending_of(config)
    patches = piezo_of(config)
    acc: Accelerometer | None = accelerometer_of(sensor) if sensor is not None else None
    n, m, l = robot.n_joints, len(robot.axes), robot.geometry.l
    modes, mi = bending.beam(robot)
    r = modes.count
    _, K, D = bending.matrices(robot)
    k_t, c_t = transmission.stiffness(robot) if transmission else (0.0, 0.0)
    I_h = 0.0 if transmission else robot.dynamics.I_mot
    lag = lag_states(config)
    layout = _layout(n, r, m, transmission is not None, bool(lag), patches is not None, acc is not None)
    if patches is not None and patches.x[1] > l:
        raise ScenarioError(f"plant.piezo_x: the patches end at {patches.x[1]:g} m, beyond the arm's {l:g} m")
    tip_side = robot.with_dynamics(I_mot=I_h, f_v=0.0).packed()
    offsets = _array_offsets(n, r, m)
    block = np.zeros(offsets["end"])
    head = {_B.N: n, _B.R: r, _B.M: m, _B.TRANSMISSION: float(transmission is not None),
            _B.I_MOT: robot.dynamics.I_mot, _B.K_T: k_t, _B.C_T: c_t, _B.F_V: robot.dynamics.f_v,
            _B.G: plane_gravity(robot), _B.ACC_OMEGA: acc.omega if acc else 0.0, _B.O_ETA: layout["eta"],
            _B.O_MOTOR: layout["motor"], _B.O_LAG: layout["lag"], _B.O_AMP: layout["amp"],
            _B.O_ACC: layout["acc"], _B.N_PIEZO: n if patches else 0, _B.N_ACC: m if acc else 0}
    for key, value in head.items():
        block[key] = value
    bp = patches.generalised_force(modes.slope, l)[:, 0] if patches else np.zeros(r)
    amp = patches.amplifier.packed() if patches else np.zeros(_AMP)
    vert = np.zeros(m)
    vert[robot.vertical_axis] = 1.0
    for name, values in (("c", mi.c), ("b", mi.s - I_h * mi.c), ("Dm", mi.m + I_h * np.outer(mi.c, mi.c)),
                         ("K", K), ("D", D), ("Bp", bp), ("amp", amp), ("vert", vert)):
        values = np.ravel(values)
        block[offsets[name]:offsets[name] + values.size] = values
    f0 = tip_side.size + ACTUATION_FIXED + ACTUATION_FIELDS * n
    params = np.concatenate([tip_side, actuation_block(config, n), block, [float(f0), float(lag),
                                                                          float(tip_side.size)]])
    x0 = _equilibrium(robot, np.asarray(q0, dtype=float), mi, K, layout, k_t, bool(lag), m)
    name = (f"bending arms (f_b = {bending.f_b:g} Hz held, ζ = {bending.zeta:g}, {r} mode{'s' * (r > 1)})"
            + (f", flexible transmission (f_n = {transmission.f_n:g} Hz)" if transmission else "")
            + (", piezo patches" if patches else "") + (", accelerometer" if acc else ""))
    return Plant(name, bending_deriv, bending_sense, bending_check, params, x0,
                 _state_names(n, r, m, layout, robot.axes))


def _equilibrium(robot, q0, mi: ModalIntegrals, K, layout: dict, k_t: float, lag: bool, m: int) -> np.ndarray:
    """The state at rest at tip angles ``q0``: beams sagging under the holding torque, springs pre-loaded."""
    n, r = robot.n_joints, mi.c.size
    hold = holding_torque(robot, q0)
    eta0 = -np.linalg.solve(K, np.outer(mi.c, hold)).T  # (n, r): K η_i = −c τ_h,i
    theta = q0 - eta0 @ mi.c
    x0 = np.zeros(layout["size"])
    x0[:n] = q0
    x0[layout["eta"]:layout["eta"] + n * r] = eta0.ravel()
    if layout["motor"] >= 0:
        x0[layout["motor"]:layout["motor"] + n] = theta + hold / k_t
    if lag:
        x0[layout["lag"]:layout["lag"] + n] = hold
    if layout["acc"] >= 0:
        x0[layout["acc"] + robot.vertical_axis] = -plane_gravity(robot)
    return x0
