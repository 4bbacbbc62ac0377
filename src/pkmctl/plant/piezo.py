"""Piezoelectric patches on the arms and their amplifier (the paper's section 7.2, Figures 27–30).

**Patches.** Each arm carries a pair of patches glued on opposite faces of the beam between the
abscissas ``x_1 < x_2`` (from the hub), wired so that one extends while the other contracts. Under
the perfect-bonding (pin-force) model of a laminar actuator (Preumont 2011, *Vibration Control of
Active Structures*, 3rd ed., §4.2–4.3; Crawley & de Luis 1987, AIAA J. 25(10)) the pair acts on the
beam as two opposite bending moments ``M_p = k_p V`` at its ends, so on an assumed mode ``φ`` of the
arm (:mod:`pkmctl.plant.bending`) the generalised force is::

    Q = k_p V (φ'(x_2) − φ'(x_1))                                        (Preumont, eq. 4.53)

and no net torque on the hub (the moments are internal to the arm). With free strain
``Λ = d_31 V / t_p``, each patch pushes with the blocked force ``E_p b_p t_p Λ = E_p b_p d_31 V`` at
``(h_b + t_p)/2`` from the neutral axis, so the pair's moment per volt is::

    k_p = E_p b_p |d_31| (h_b + t_p)

**The value of k_p.** For PZT (PIC255: ``E_p = 62 GPa``, ``d_31 = −180 pm/V``) patches of the size of
a PI DuraAct P-876.A12 (active ceramic 50 × 30 × 0.2 mm, operating voltage up to 400 V, which fits
the paper's 0–400 V amplifier) glued on an arm section ``h_b = 30 mm`` high (an assumption: Table 1
gives the arm's length, not its section), ``k_p = 62e9 · 0.030 · 180e-12 · 0.0302 = 0.0101 N·m/V``.
The default, :data:`K_P_DEFAULT` = 0.010 N·m/V, is this ideal-bonding value; the glue's shear lag
and the laminate's passive layers lower it in practice (Crawley & de Luis: by 10–30 % for thin
bonds), so it is an upper estimate. At ±200 V about the bias the pair gives ±2 N·m, about a tenth of
the arm's root bending moment at 20 G: enough to damp the residual vibration, not to fight the
motion — the control effort saturates away from the nominal point, as the paper found.

**Amplifier** (Figure 30, item 3): input ±10 V, output 0–400 V. The input range maps onto the
output range, ``V = V_mid + g·sat(v_in)``, ``g = 20 V/V``, ``V_mid = 200 V``, through a first-order
lag of bandwidth ``f_a`` (a piezo amplifier's small-signal bandwidth on its capacitive load), and
the output is clipped to its range. The patches act with ``M_p = k_p (V − V_mid)``: the bias's
constant moment only shifts the static deflection, which the robot's calibration absorbs. The
patches are the plant's auxiliary inputs, one amplifier input voltage per arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl.compiler import kernel

__all__ = [
    "ARM_SECTION_HEIGHT", "Amplifier", "AmplifierPacked", "K_P_DEFAULT", "MFC_M8528_P2", "MFC_THICKNESS",
    "PATCH_X_DEFAULT", "PatchDatasheet", "PiezoPatches", "amplifier_output", "amplifier_rate",
    "amplifier_step"
]

K_P_DEFAULT = 0.010
"""Bending moment per volt of one patch pair, N·m/V (module docstring)."""

ARM_SECTION_HEIGHT = 0.030
"""Height of the arm's section between a pair's two patches, m (an assumption: Table 1 gives the arm's
length, not its section)."""

PATCH_X_DEFAULT = (0.02, 0.07)
"""Abscissas of a patch pair's ends from the hub, m (a 50 mm ceramic 20 mm from the hub)."""


@dataclass(frozen=True)
class PatchDatasheet:
    """A commercial patch's published figures, and the moment per volt a bonded pair of them gives.

    Pin-force model of a pair bonded on opposite faces of a beam (Crawley & de Luis 1987, AIAA J.
    25(10); Preumont 2011, §4.2): each patch, of axial stiffness ``k_s = E b t`` over its section, pushes
    with ``F = k_s (Λ − κ c)`` at ``c = (h_b + t)/2`` from the neutral axis, ``Λ`` its free strain and
    ``κ = M/EI`` the curvature it gives the beam. The pair's moment ``M = 2cF`` is then::

        k_p = M/V = 2c · F_b/V / (1 + 2 k_s c²/EI),     F_b/V = E b t Λ/V   (blocked force per volt)

    the ideal-bonding value ``2c F_b/V`` (:data:`K_P_DEFAULT`'s formula) reduced by the beam's finite
    bending stiffness ``EI``.

    Parameters
    ----------
    name : str
        The product.
    source : str
        Where its figures are published.
    modulus : float
        Tensile modulus of the patch in its actuation direction, Pa.
    free_strain_per_volt : float
        Free strain per volt in that direction, 1/V.
    width : float
        Active width ``b``, m.
    thickness : float
        Section thickness ``t`` that carries its blocked force at that modulus, m.
    length : float
        Active length, m.
    """

    name: str
    source: str
    modulus: float
    free_strain_per_volt: float
    width: float
    thickness: float
    length: float

    def blocked_force_per_volt(self) -> float:
        """``F_b/V = E b t Λ/V``, N/V."""
        return self.modulus * self.width * self.thickness * self.free_strain_per_volt

    def pair_moment_per_volt(self, h_b: float, EI: float = math.inf) -> float:
        """``k_p`` (N·m/V) of a pair on a section ``h_b`` m high of rigidity ``EI`` N·m² (class docstring).

        Parameters
        ----------
        h_b : float
            Height of the beam section between the two patches, m.
        EI : float
            The beam's bending rigidity, N·m² (``inf``: the ideal-bonding, rigid-beam value).
        """
        c = 0.5 * (h_b + self.thickness)
        k_s = self.modulus * self.width * self.thickness
        return 2 * c * self.blocked_force_per_volt() / (1 + 2 * k_s * c**2 / EI)


_MFC_MODULUS = 30.336e9
"""Smart Material's MFC, tensile modulus E₁ in the rod direction, Pa (engineering properties)."""
_MFC_M8557_P1 = (900.0, 1800e-6, 0.057)
"""Smart Material's MFC FAQ: the M-8557-P1 gives about 900 N of blocked force at its 1800 ppm free strain,
over its 57 mm active width."""
MFC_THICKNESS = _MFC_M8557_P1[0] / (_MFC_MODULUS * _MFC_M8557_P1[1] * _MFC_M8557_P1[2])
"""The MFC section that carries the FAQ's blocked force at E₁, m (0.29 mm: about the patch's thickness)."""

MFC_M8528_P2 = PatchDatasheet(
    "Smart Material MFC M-8528-P2 (d31, 85 × 28 mm active, −60…+360 V)",
    "smart-material.com, MFC engineering properties (MFC-product-propertiesV2) and FAQ (FAQ-MFC)",
    _MFC_MODULUS, 1.2e-6, 0.028, MFC_THICKNESS, 0.085)
"""The bench's patch: the d31 (P2) MFC, whose −60…+360 V range fits the 0–400 V amplifier; its free
strain per volt is published as 1.1–1.3 ppm/V (the middle here)."""


@dataclass(frozen=True)
class Amplifier:
    """The piezo amplifier of the paper's Figure 30: ±10 V in, 0–400 V out.

    The input is clipped to ``±v_in_max``, amplified by ``gain`` about the middle of the output
    range through a first-order lag of bandwidth ``bandwidth_hz``, and the output is clipped to
    ``[v_out_min, v_out_max]``. With the defaults the input range maps onto the output range, so
    the input saturation is the only one (:attr:`input_limit` = 10 V).

    Parameters
    ----------
    gain : float
        Small-signal gain, V/V.
    v_in_max : float
        Input range, ±V.
    v_out_min, v_out_max : float
        Output range, V.
    bandwidth_hz : float
        First-order bandwidth, Hz.
    """

    gain: float = 20.0
    v_in_max: float = 10.0
    v_out_min: float = 0.0
    v_out_max: float = 400.0
    bandwidth_hz: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("gain", "v_in_max", "bandwidth_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not self.v_out_min < self.v_out_max:
            raise ValueError("the output range must have v_out_min < v_out_max")

    @property
    def bias(self) -> float:
        """Output at zero input, the middle of the output range, V."""
        return 0.5 * (self.v_out_min + self.v_out_max)

    @property
    def input_limit(self) -> float:
        """Largest ``|v_in|`` (V) whose steady output is within range: ``min(v_in_max, swing/gain)``."""
        return min(self.v_in_max, 0.5 * (self.v_out_max - self.v_out_min) / self.gain)

    def linear(self):
        """Small-signal model, input V → output deviation about the bias V: ``g·ω_a/(s + ω_a)``."""
        from pkmctl.lti import StateSpace

        wa = 2 * np.pi * self.bandwidth_hz
        return StateSpace([[-wa]], [[wa]], [[self.gain]], [[0.0]])

    def packed(self, Ts: float = 0.5e-3) -> np.ndarray:
        """Parameters of :func:`amplifier_step` (layout :class:`AmplifierPacked`) at period ``Ts`` s.

        Parameters
        ----------
        Ts : float, optional
            The period over which :func:`amplifier_step` integrates the lag, s.
        """
        p = np.zeros(len(AmplifierPacked))
        p[AmplifierPacked.GAIN] = self.gain
        p[AmplifierPacked.BIAS] = self.bias
        p[AmplifierPacked.V_IN_MAX] = self.v_in_max
        p[AmplifierPacked.V_OUT_MIN] = self.v_out_min
        p[AmplifierPacked.V_OUT_MAX] = self.v_out_max
        p[AmplifierPacked.OMEGA] = 2 * np.pi * self.bandwidth_hz
        p[AmplifierPacked.DECAY] = math.exp(-2 * np.pi * self.bandwidth_hz * Ts)
        return p


class AmplifierPacked(IntEnum):
    """Layout of an amplifier's packed parameters; its state is ``[lag output about the bias, V]``."""

    GAIN = 0
    BIAS = 1
    V_IN_MAX = 2
    V_OUT_MIN = 3
    V_OUT_MAX = 4
    OMEGA = 5
    """``2π f_a``, rad/s: the lag's rate (the plant integrates it)."""
    DECAY = 6
    """``exp(−2π f_a T_s)``: the lag integrated exactly over one period under a held input."""


_A = AmplifierPacked


@njit(inline="always")
def amplifier_rate(ap, o, state, v_in):
    """``d/dt`` of the lag state (V/s) under the input ``v_in`` (V); ``ap[o:]`` is the packed block.

    Parameters
    ----------
    ap : ndarray of float64
        A vector holding the amplifier's packed parameters (:class:`AmplifierPacked`).
    o : int
        Where they start in ``ap``.
    state : float
        The lag state: the output about the bias, V.
    v_in : float
        The input voltage, V (clipped to the input range).
    """
    v = min(max(v_in, -ap[o + _A.V_IN_MAX]), ap[o + _A.V_IN_MAX])
    return ap[o + _A.OMEGA] * (ap[o + _A.GAIN] * v - state)


@njit(inline="always")
def amplifier_output(ap, o, state):
    """The amplifier's output voltage (V) for its lag state ``state`` (V about the bias).

    Parameters
    ----------
    ap : ndarray of float64
        A vector holding the amplifier's packed parameters (:class:`AmplifierPacked`).
    o : int
        Where they start in ``ap``.
    state : float
        The lag state: the output about the bias, V.
    """
    return min(max(ap[o + _A.BIAS] + state, ap[o + _A.V_OUT_MIN]), ap[o + _A.V_OUT_MAX])


@kernel
def amplifier_step(ap, state, v_in):
    """Advance the amplifier one period under the held input ``v_in`` (V); return the output (V).

    The lag is integrated exactly (``DECAY``), so this is the sampled model the plant's continuous
    one (:func:`amplifier_rate`) gives under a zero-order hold.

    Parameters
    ----------
    ap : ndarray
        :meth:`Amplifier.packed`.
    state : ndarray
        ``[lag output about the bias]``, V; updated in place.
    v_in : float
        Input voltage held over the period, V.
    """
    v = min(max(v_in, -ap[_A.V_IN_MAX]), ap[_A.V_IN_MAX])
    a = ap[_A.DECAY]
    state[0] = a * state[0] + (1.0 - a) * ap[_A.GAIN] * v
    return amplifier_output(ap, 0, state[0])


@dataclass(frozen=True)
class PiezoPatches:
    """A pair of patches on every arm, driven by one amplifier each.

    Parameters
    ----------
    k_p : float
        Bending moment per volt of a pair, N·m/V (:data:`K_P_DEFAULT`, module docstring).
    x : tuple of float
        Abscissas ``(x_1, x_2)`` of the pair's ends from the hub, m.
    amplifier : Amplifier
        The amplifier of each pair.
    """

    k_p: float = K_P_DEFAULT
    x: tuple[float, float] = PATCH_X_DEFAULT
    amplifier: Amplifier = Amplifier()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k_p) and self.k_p > 0):
            raise ValueError(f"k_p must be a positive finite number, got {self.k_p!r}")
        if not 0.0 <= self.x[0] < self.x[1]:
            raise ValueError(f"the patch must span 0 ≤ x_1 < x_2, got {self.x}")

    def generalised_force(self, slope, length: float) -> np.ndarray:
        """``k_p (φ'(x_2) − φ'(x_1))`` for each mode: the modal force per volt, N/V per unit ``η`` (m).

        Parameters
        ----------
        slope : callable
            ``slope(ξ)`` → ``dφ/dξ`` of each mode at ``ξ = x/l`` (dimensionless).
        length : float
            Arm length ``l``, m (the patch must lie on it).
        """
        if self.x[1] > length:
            raise ValueError(f"the patch ends at {self.x[1]} m, beyond the arm's {length} m")
        x1, x2 = self.x[0] / length, self.x[1] / length
        return self.k_p * (np.asarray(slope(x2)) - np.asarray(slope(x1))) / length
