r"""The arm alone, clamped on the bench's base: the paper's section 7.2 test bench (Figures 29–30).

The bench holds one arm of the robot by its hub on a fixed base (Figure 30, items 1 and 7), with its
pair of piezo patches (:mod:`pkmctl.plant.piezo`) driven through the ±10 V → 0–400 V amplifier and
an accelerometer at its tip (item 2). It is the arm of :mod:`pkmctl.plant.bending` — the same
uniform Euler–Bernoulli beam (length ``l``, density ``ρ = 3 I_arm/l³``, rigidity ``EI`` of the
robot's configured bending frequency, stiffness-proportional damping ``D = β K`` with the robot's
``β = 2ζ/ω_b``) — with the hub angle held at zero and no robot around it: nothing at its tip but an
optional point mass ``m_t`` (the accelerometer's; 0 by default).

**Modes.** The assumed modes are the exact modes of a clamped beam carrying ``m_t``
(:func:`pkmctl.plant.bending.clamped_mass_modes` with ``μ = m_t/(ρl)``), so the model's
frequencies are the beam's, ``ω_j = (β_j l)² sqrt(EI/(ρ l⁴))`` (Meirovitch 2001, §8.13). With the
hub held, ``q = Cη`` in the bending plant's coordinates, and the mass matrix is the hub-held block
of the arm's own (:func:`pkmctl.plant.bending.held_bending_frequencies` does the same with the
robot around it)::

    M = m + c sᵀ + s cᵀ + (ρl³/3 + m_t l²) c cᵀ   (= ρl ∫φ_jφ_k + m_t φ_j(1)φ_k(1))
    K = EI (1/l³) ∫φ_j''φ_k'',        D = β K

(``c, s, m`` of :class:`pkmctl.plant.bending.ModalIntegrals`).

**Inputs and outputs.** ``M η̈ + D η̇ + K η = B_p V_a + φ(1) w``: ``B_p`` the patches' modal force
per volt (:meth:`~pkmctl.plant.piezo.PiezoPatches.generalised_force`), ``V_a`` the amplifier's
output about its bias (its first-order lag, ``V̇_a = ω_a (g v − V_a)``, ``v`` the amplifier's input
after its ±10 V clip), ``w`` a force at the tip (N). The tip deflection is ``φ(1)ᵀη`` (m); the
accelerometer reads the tip acceleration ``a = φ(1)ᵀ η̈`` through its conditioner's low-pass
(``ẏ = ω_s (a − y)``; :mod:`pkmctl.plant.accelerometer`). The bench beam bends in a horizontal
plane: gravity does not load it and the accelerometer reads no constant.

The system is linear between samples under held inputs, so :meth:`ClampedArm.discrete` is its
exact zero-order-hold model. The amplifier's output clip (0–400 V) never binds: its lag, driven by
an input clipped to ±10 V from rest, stays within ``±g·10 V = ±200 V`` about the 200 V bias; its
input clip is the only saturation (applied by the bench loop, :mod:`pkmctl.vibration.bench`).

State ``[η (r), η̇ (r), V_a, y]``; inputs ``[v (V), w (N)]``; outputs ``[y (m/s²), φ(1)ᵀη (m)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from pkmctl.lti import StateSpace, c2d
from pkmctl.plant.accelerometer import Accelerometer
from pkmctl.plant.bending import BeamModes, Bending, arm_inertia, clamped_mass_modes, modal_integrals
from pkmctl.plant.piezo import PiezoPatches

__all__ = ["ClampedArm", "clamped_arm"]


@dataclass(frozen=True)
class ClampedArm:
    """One arm clamped at its hub, with its patch pair, amplifier and tip accelerometer (module docstring).

    Parameters
    ----------
    modes : BeamModes
        The clamped beam's mode shapes (with the tip mass ``tip_mass``).
    length : float
        Beam length ``l``, m.
    rho : float
        Mass per unit length, kg/m.
    EI : float
        Bending rigidity, N·m².
    beta : float
        Stiffness-proportional damping coefficient ``D = β K``, s.
    patches : PiezoPatches
        The patch pair and its amplifier.
    accelerometer : Accelerometer
        The tip accelerometer (its bandwidth here; its noise and range are read by the bench loop).
    tip_mass : float
        Point mass at the tip, kg.
    """

    modes: BeamModes
    length: float
    rho: float
    EI: float
    beta: float
    patches: PiezoPatches
    accelerometer: Accelerometer
    tip_mass: float = 0.0

    @property
    def r(self) -> int:
        """Number of assumed modes."""
        return self.modes.count

    @property
    def tip(self) -> np.ndarray:
        """``φ_j(1)``: the tip deflection per modal coordinate (dimensionless, ±1 for a bare beam)."""
        return self.modes.shape([1.0])[:, 0]

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, K, D)``, kg, N/m, N·s/m (``r × r``, module docstring)."""
        l, rho = self.length, self.rho
        mi = modal_integrals(self.modes, l, rho)
        inertia = rho * l**3 / 3.0 + self.tip_mass * l**2
        M = mi.m + np.outer(mi.c, mi.s) + np.outer(mi.s, mi.c) + inertia * np.outer(mi.c, mi.c)
        K = self.EI * mi.kappa
        return M, K, self.beta * K

    def patch_force(self) -> np.ndarray:
        """``B_p``: the patches' modal force per volt about the bias, N/V (r,)."""
        return self.patches.generalised_force(self.modes.slope, self.length)[:, 0]

    def analytic_frequencies_hz(self) -> np.ndarray:
        """The beam's natural frequencies, Hz: ``(β_j l)² sqrt(EI/(ρ l⁴))/2π`` (the modes' own roots)."""
        return self.modes.beta_l**2 * math.sqrt(self.EI / (self.rho * self.length**4)) / (2 * math.pi)

    def frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the model, Hz (ascending, from ``K v = ω² M v``)."""
        M, K, _ = self.matrices()
        return np.sqrt(eigh(K, M, eigvals_only=True)) / (2 * math.pi)

    def damping_ratios(self) -> np.ndarray:
        """Modal damping ratios ``ζ_j = β ω_j/2`` (stiffness-proportional damping), one per mode."""
        return 0.5 * self.beta * 2 * math.pi * self.frequencies_hz()

    def static_field(self, deflection: float) -> np.ndarray:
        """The modal coordinates of the static deflection under a tip force, scaled to a tip deflection
        of ``deflection`` m: the bench's initial displacement field ``F(t)``.

        Parameters
        ----------
        deflection : float
            The tip deflection, m.
        """
        _, K, _ = self.matrices()
        eta = np.linalg.solve(K, self.tip)
        return eta * deflection / float(self.tip @ eta)

    def tip_stiffness(self) -> float:
        """Static tip force per tip deflection of the model, N/m (``1/(φ(1)ᵀ K⁻¹ φ(1))``)."""
        _, K, _ = self.matrices()
        return 1.0 / float(self.tip @ np.linalg.solve(K, self.tip))

    def continuous(self) -> StateSpace:
        """The continuous model: inputs ``[v, w]``, outputs ``[y, tip deflection]`` (module docstring)."""
        r = self.r
        M, K, D = self.matrices()
        Mi = np.linalg.inv(M)
        amp = self.patches.amplifier
        wa, ws = 2 * math.pi * amp.bandwidth_hz, self.accelerometer.omega
        n = 2 * r + 2
        A, B = np.zeros((n, n)), np.zeros((n, 2))
        A[:r, r:2 * r] = np.eye(r)
        A[r:2 * r, :r], A[r:2 * r, r:2 * r] = -Mi @ K, -Mi @ D
        A[r:2 * r, 2 * r] = Mi @ self.patch_force()
        B[r:2 * r, 1] = Mi @ self.tip
        A[2 * r, 2 * r], B[2 * r, 0] = -wa, wa * amp.gain
        acc_row, acc_in = self.tip @ A[r:2 * r], self.tip @ B[r:2 * r]  # a = φ(1)ᵀ η̈
        A[2 * r + 1] = ws * acc_row
        A[2 * r + 1, 2 * r + 1] -= ws
        B[2 * r + 1] = ws * acc_in
        C = np.zeros((2, n))
        C[0, 2 * r + 1] = 1.0
        C[1, :r] = self.tip
        return StateSpace(A, B, C, np.zeros((2, 2)))

    def discrete(self, Ts: float) -> StateSpace:
        """The exact zero-order-hold model at period ``Ts`` s (inputs held over each period).

        Parameters
        ----------
        Ts : float
            The sampling period, s.
        """
        return c2d(self.continuous(), Ts, "zoh")

    def initial_state(self, deflection: float) -> np.ndarray:
        """At rest in the static field of tip deflection ``deflection`` m (amplifier at its bias).

        Parameters
        ----------
        deflection : float
            The initial tip deflection, m.
        """
        x = np.zeros(2 * self.r + 2)
        x[:self.r] = self.static_field(deflection)
        return x


def clamped_arm(robot, bending: Bending, patches: PiezoPatches, accelerometer: Accelerometer,
                tip_mass: float = 0.0) -> ClampedArm:
    """The arm of ``robot``'s bending model clamped alone on the bench (module docstring).

    Parameters
    ----------
    robot : Robot
        The robot whose arm it is (its arm length and inertia, and the bending's rigidity).
    bending : Bending
        The arms' bending as configured on the robot (its ``f_b``, ``ζ`` and number of modes).
    patches : PiezoPatches
        The patch pair and amplifier.
    accelerometer : Accelerometer
        The tip accelerometer.
    tip_mass : float
        Point mass at the tip (the accelerometer's), kg.
    """
    if not (math.isfinite(tip_mass) and tip_mass >= 0):
        raise ValueError(f"the tip mass must be a non-negative number, got {tip_mass!r}")
    l = robot.geometry.l
    rho = 3.0 * arm_inertia(robot) / l**3
    modes = clamped_mass_modes(round(tip_mass / (rho * l), 12), bending.modes)
    beta = 2 * bending.zeta / (2 * math.pi * bending.f_b)
    if patches.x[1] > l:
        raise ValueError(f"the patch ends at {patches.x[1]} m, beyond the arm's {l} m")
    return ClampedArm(modes, l, rho, bending.rigidity(robot), beta, patches, accelerometer, tip_mass)
