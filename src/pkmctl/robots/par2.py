"""The Par2 parallel manipulator: geometry, kinematics and rigid dynamics.

Implements the paper's geometry (Figure 2), its Tables 1–2 and equations (2), (12)–(13), (23)–(24):

* inverse geometric model (IGM), direct geometric model (DGM);
* the Jacobian ``J_m`` (``Ẋ = J_m q̇``), its inverse, and ``J̇_m q̇``;
* the joint-space inertia ``I_a·1 + J_mᵀ M_tot J_m`` and the full forward dynamics (2);
* the paper's simplified model (12)–(13) used by the Dual Mode controller and the HGO.

Conventions: plane x–z, z points down, gravity ``[0, +g]``; joint angle ``q_i`` from +x towards +z;
elbows outward. Forearm ``i`` ends at ``B_i = X ∓ (d_tp/2, 0)``, so with the equivalent pivots
``C_i = P_i ± (d_tp/2, 0)`` the closure is ``‖X − C_i − l(cos q_i, sin q_i)‖ = L``.

The numerical kernels are Numba point kernels on a packed parameter vector (:meth:`Par2.packed`) and on
scalars, so that the compiled closed loop calls them without allocating; the NumPy facade of
:class:`~pkmctl.robots.facade.ParallelRobot` wraps them, validates its input and raises
:class:`~pkmctl.errors.KinematicsError` naming the point instead of returning NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl import ranges
from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.robots.base import G_EARTH, check_non_negative, check_positive
from pkmctl.robots.facade import ParallelRobot
from pkmctl.robots.mechanism import ChainSpec, Mechanism, PlatformSpec, equivalent_arm, platform_split
from pkmctl.schema import param, validate

__all__ = [
    "CODE", "N_PACKED", "OK", "OTHER_MODE", "PARALLEL_SINGULAR", "Par2", "Par2Config", "Par2Dynamics",
    "Par2Geometry", "Par2Packed", "SERIAL_SINGULAR", "UNREACHABLE", "arm_gravity", "condition_number",
    "configuration", "configuration_status_point", "dgm_point", "forearm_terms", "forward_dynamics_point",
    "igm_point", "inverse_dynamics_point", "jacobian_inverse_point", "joint_reference", "kinematics_point",
    "simplified_dynamics_point"
]

CODE = 1
"""Par2's dispatch code, entry 0 of its packed vector."""


class Par2Packed(IntEnum):
    """Layout of Par2's packed parameter vector (:meth:`Par2.packed`)."""

    CODE = 0
    L_ARM = 1
    L_FOREARM = 2
    C1X = 3
    C2X = 4
    I_A = 5
    M_TOT = 6
    M_G = 7
    F_V = 8
    G = 9


N_PACKED = len(Par2Packed)
_P = Par2Packed

# Status codes of the batch kernels.
OK, UNREACHABLE, PARALLEL_SINGULAR, SERIAL_SINGULAR, OTHER_MODE = 0, 1, 2, 3, 4
_STATUS_TEXT = {
    UNREACHABLE: "is outside the reachable workspace",
    PARALLEL_SINGULAR: "is at (or beyond) a parallel singularity",
    SERIAL_SINGULAR: "is at a serial singularity",
    OTHER_MODE: "has left the elbows-out working mode (through a serial singularity)",
}
_SINGULAR_TOL = 1e-9


@dataclass(frozen=True)
class Par2Geometry:
    """Geometric parameters of Par2 (Table 1), in metres.

    Parameters
    ----------
    l : float
        Arm length ``P_i A_i``, m.
    L : float
        Forearm length ``A_i B_i``, m.
    d_tp : float
        Travelling-plate length ``B_1 B_2``, m.
    D : float
        Half spacing of the equivalent five-bar pivots ``C_i``, m.
    z0 : float
        Depth of the nominal workspace centre below the pivot axis, m.
    x_p : float, optional
        Abscissa of the actuated pivots ``P_i = (∓x_p, 0)``, m. Default ``D + d_tp/2``
        (the paper says "defined by (D + d)" without defining d; this is the project's assumption).
    """

    l: float = 0.375
    L: float = 0.825
    d_tp: float = 0.1
    D: float = 0.25
    z0: float = 0.9
    x_p: float | None = None

    def __post_init__(self) -> None:
        for name in ("l", "L", "d_tp", "z0"):
            check_positive(name, getattr(self, name))
        check_non_negative("D", self.D)
        if self.x_p is None:
            object.__setattr__(self, "x_p", self.D + self.d_tp / 2)
        check_positive("x_p", self.x_p)
        if self.L <= self.l:
            raise ValueError(f"forearm L={self.L} m must be longer than arm l={self.l} m")

    @property
    def equivalent_pivots(self) -> tuple[float, float]:
        """Abscissas of the equivalent pivots ``C_1, C_2``, m."""
        half = self.x_p - self.d_tp / 2
        return -half, half

    @property
    def centre(self) -> np.ndarray:
        """Nominal workspace centre ``(0, z0)``, m."""
        return np.array([0.0, self.z0])


@dataclass(frozen=True)
class Par2Dynamics:
    """Dynamic parameters of Par2 (Table 2).

    Parameters
    ----------
    I_mot : float
        Motor (rotor and gearbox) inertia seen at the joint, kg·m².
    I_arm : float
        Arm inertia about its pivot, kg·m². As in the paper's (2), it is taken to include the rotation
        of the half forearm lumped at the elbow.
    M_arm : float
        Arm mass, kg.
    M_forearm : float
        Forearm mass, kg (Table 2 prints "kg.m²": a typo).
    M_tp : float
        Travelling-plate mass including the payload, kg.
    f_v : float
        Viscous friction coefficient, N·m·s/rad.
    g : float
        Gravitational acceleration, m/s².
    n_chains : int
        Number of kinematic chains (2 for Par2).
    """

    I_mot: float = 0.19
    I_arm: float = 0.019
    M_arm: float = 0.82
    M_forearm: float = 0.14
    M_tp: float = 0.5
    f_v: float = 0.8
    g: float = G_EARTH
    n_chains: int = 2

    def __post_init__(self) -> None:
        for name in ("I_mot", "I_arm"):
            check_non_negative(name, getattr(self, name))
        if self.I_mot + self.I_arm <= 0:
            raise ValueError("I_mot + I_arm must be positive")
        for name in ("M_arm", "M_forearm", "M_tp", "f_v", "g"):
            check_non_negative(name, getattr(self, name))

    @property
    def I_a(self) -> float:
        """Per-joint actuated inertia ``I_mot + I_arm``, kg·m²."""
        return self.I_mot + self.I_arm

    @property
    def M_tot(self) -> float:
        """Mass moving with the plate ``M_tp + n·M_forearm/2``, kg."""
        return self.M_tp + self.n_chains * self.M_forearm / 2

    @property
    def M_g(self) -> float:
        """Gravity coefficient ``g (M_arm + M_forearm)/2``, N/m·m (N)."""
        return self.g * (self.M_arm + self.M_forearm) / 2

    def nominal_parameters(self) -> np.ndarray:
        """The Dual Mode parameter vector ``a = [I_a, I_a, f_v, M_g]`` of (16)."""
        return np.array([self.I_a, self.I_a, self.f_v, self.M_g])


@dataclass(frozen=True)
class Par2(ParallelRobot):
    """The Par2 robot: geometry, dynamics and the kinematic/dynamic models built on them.

    Implements the :class:`~pkmctl.robots.base.Robot` protocol.

    Parameters
    ----------
    geometry : Par2Geometry
        Table 1.
    dynamics : Par2Dynamics
        Table 2.
    """

    geometry: Par2Geometry = field(default_factory=Par2Geometry)
    dynamics: Par2Dynamics = field(default_factory=Par2Dynamics)

    kind = "par2"
    code = CODE
    plate_mass = "M_tp"
    """The dynamics field of the mass the platform carries (payloads are added to it)."""
    n_joints = 2
    axes = ("x", "z")
    vertical_axis = 1
    statuses = _STATUS_TEXT

    @property
    def centre(self) -> np.ndarray:
        """Nominal workspace centre ``(0, z0)``, m."""
        return self.geometry.centre

    def sketch(self, q) -> list[np.ndarray]:
        """Polylines at ``q``: each chain pivot → elbow → plate end, and the plate, m.

        Parameters
        ----------
        q : array_like, shape (2,)
            Joint angles, rad.
        """
        q = np.asarray(q, dtype=float)
        geo = self.geometry
        X = self.dgm(q)
        ends = X + np.array([[-geo.d_tp / 2, 0.0], [geo.d_tp / 2, 0.0]])
        lines = []
        for i, sign in enumerate((-1.0, 1.0)):
            pivot = np.array([sign * geo.x_p, 0.0])
            elbow = pivot + geo.l * np.array([math.cos(q[i]), math.sin(q[i])])
            lines.append(np.array([pivot, elbow, ends[i]]))
        lines.append(ends)
        return lines

    def packed(self) -> np.ndarray:
        """Parameters as the float64 vector the compiled kernels read."""
        geo, dyn = self.geometry, self.dynamics
        c1, c2 = geo.equivalent_pivots
        p = np.zeros(N_PACKED)
        p[_P.CODE] = CODE
        p[_P.L_ARM], p[_P.L_FOREARM], p[_P.C1X], p[_P.C2X] = geo.l, geo.L, c1, c2
        p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.G] = (
            dyn.I_a, dyn.M_tot, dyn.M_g, dyn.f_v, dyn.g)
        return p

    def mechanism(self) -> Mechanism:
        """The mechanism of this Par2, equivalent to its full model (2) (see :mod:`pkmctl.plant.mujoco`).

        The MuJoCo frame is the robot's (x, z down; the model's y is the pivots' axis); gravity is
        ``(0, 0, +g)``. Each arm is a body on hinge ``q_i`` at ``P_i = (∓x_p, 0, 0)`` about ``−y`` (so that
        ``q_i`` turns +x towards +z), with ``armature = I_mot``, ``damping = f_v`` and a gear-1 motor. Its
        inertia about the pivot is ``I_arm`` (half forearm included) and its static moment
        ``(M_arm + M_forearm) l/2 = M_g l/g``; with Table 2's values ``I_arm`` is below ``m c²`` for the
        arm's own mass ``M_arm + M_forearm/2``, so :func:`~pkmctl.robots.mechanism.equivalent_arm` gives an
        equivalent mass and centre with the same two numbers. Each forearm is hinged at the elbow, with
        the half forearm ``M_forearm/2`` as a particle at its end ``B_i``; the travelling plate slides
        along x and z with ``M_tp``, so the plate and the two particles carry ``M_tot``. ``connect``
        equalities close the loops at ``B_i = X ∓ (d_tp/2, 0)``. The model's pose is the workspace centre.

        Returns
        -------
        Mechanism
            Its chains, platform and gravity at the workspace centre (MJCF: :func:`pkmctl.plant.mujoco.mjcf`).
        """
        geo, dyn = self.geometry, self.dynamics
        X0 = self.centre
        q0 = self.igm(X0)
        mass, c, inertia = equivalent_arm(dyn.I_arm, (dyn.M_arm + dyn.M_forearm) * geo.l / 2,
                                          dyn.M_arm + dyn.M_forearm / 2)
        end_mass, plate_mass = platform_split(dyn.M_tot, dyn.M_forearm / 2, 2)
        chains = []
        for i, sign in enumerate((-1.0, 1.0)):
            pivot = np.array([sign * geo.x_p, 0.0, 0.0])
            arm = np.array([math.cos(q0[i]), 0.0, math.sin(q0[i])])
            chains.append(ChainSpec(
                pivot=tuple(pivot), axis=(0.0, -1.0, 0.0), q0=float(q0[i]), elbow=tuple(pivot + geo.l * arm),
                arm_mass=mass, arm_com=tuple(pivot + c * arm), arm_inertia=inertia,
                forearm_axes=((0.0, -1.0, 0.0),),
                attachment=(X0[0] + sign * geo.d_tp / 2, 0.0, X0[1]), end_mass=end_mass,
                I_mot=dyn.I_mot, f_v=dyn.f_v))
        platform = PlatformSpec(position=(X0[0], 0.0, X0[1]),
                                axes=(("x", (1.0, 0.0, 0.0)), ("z", (0.0, 0.0, 1.0))), mass=plate_mass)
        return Mechanism("par2", tuple(chains), platform, (0.0, 0.0, dyn.g))




@dataclass(frozen=True)
class Par2Config:
    """The ``[robot]`` section for Par2 (``kind = "par2"``): Table 1 geometry, Table 2 dynamics, gearbox.

    Parameters
    ----------
    l : float
        Arm length (Table 1), m.
    L : float
        Forearm length (Table 1), m.
    d_tp : float
        Travelling-plate length (Table 1), m.
    D : float
        Half spacing of the equivalent five-bar pivots (Table 1), m.
    z0 : float
        Depth of the nominal workspace centre below the pivot axis, m.
    x_p : float
        Abscissa of the actuated pivots, m; by default ``D + d_tp/2`` (the paper's "(D + d)").
    I_mot : float
        Motor and gearbox inertia seen at the joint (Table 2), kg·m².
    I_arm : float
        Arm inertia about its pivot, with the half forearm lumped at the elbow (Table 2), kg·m².
    M_arm : float
        Arm mass (Table 2), kg.
    M_forearm : float
        Forearm mass (Table 2), kg.
    M_tp : float
        Travelling-plate mass with its nominal payload (Table 2), kg.
    f_v : float
        Viscous friction at each joint (Table 2), N·m·s/rad.
    g : float
        Gravity, m/s².
    gear_ratio : float
        Motor turns per joint turn (21 for the Wittenstein TPM 050).
    """

    l: float = param(0.375, unit="m", gt=0.0, max=ranges.LENGTH)
    L: float = param(0.825, unit="m", gt=0.0, max=ranges.LENGTH)
    d_tp: float = param(0.1, unit="m", gt=0.0, max=ranges.LENGTH)
    D: float = param(0.25, unit="m", min=0.0, max=ranges.LENGTH)
    z0: float = param(0.9, unit="m", gt=0.0, max=ranges.LENGTH)
    x_p: float | None = param(None, unit="m", gt=0.0, max=ranges.LENGTH)
    I_mot: float = param(0.19, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    I_arm: float = param(0.019, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    M_arm: float = param(0.82, unit="kg", min=0.0, max=ranges.MASS)
    M_forearm: float = param(0.14, unit="kg", min=0.0, max=ranges.MASS)
    M_tp: float = param(0.5, unit="kg", min=0.0, max=ranges.MASS)
    f_v: float = param(0.8, unit="N·m·s/rad", min=0.0, max=ranges.VISCOUS)
    g: float = param(G_EARTH, unit="m/s²", min=0.0, max=ranges.GRAVITY)
    gear_ratio: float = param(21.0, gt=0.0, max=1e4)

    kind = "par2"
    section = "robot"

    def __post_init__(self) -> None:
        validate(self)
        try:
            self.robot()  # validates the geometry and dynamics together
        except ValueError as err:
            raise ScenarioError(f"[robot] {err}") from None

    def robot(self) -> Par2:
        """The nominal robot (what the controller and observer believe)."""
        geo = Par2Geometry(l=self.l, L=self.L, d_tp=self.d_tp, D=self.D, z0=self.z0, x_p=self.x_p)
        dyn = Par2Dynamics(I_mot=self.I_mot, I_arm=self.I_arm, M_arm=self.M_arm,
                           M_forearm=self.M_forearm, M_tp=self.M_tp, f_v=self.f_v, g=self.g)
        return Par2(geo, dyn)


# -- compiled kernels (scalar, allocation-free) -------------------------------------------------


@kernel
def igm_point(p, x, z):
    """IGM of one point: ``(q1, q2, status)`` with elbows outward (σ = +1, −1).

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    x, z : float
        Platform position in the x–z plane, m (z down).
    """
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    q = [0.0, 0.0]
    for i in range(2):
        a = x - (p[_P.C1X] if i == 0 else p[_P.C2X])
        r = math.sqrt(a * a + z * z)
        if r < L - l or r > L + l or r == 0.0:
            return 0.0, 0.0, UNREACHABLE
        k = (a * a + z * z + l * l - L * L) / (2.0 * l)
        c = k / r
        if c >= 1.0 - _SINGULAR_TOL or c <= -1.0 + _SINGULAR_TOL:
            return 0.0, 0.0, SERIAL_SINGULAR
        sigma = 1.0 if i == 0 else -1.0
        q[i] = math.atan2(z, a) + sigma * math.acos(c)
    return q[0], q[1], OK


@kernel
def dgm_point(p, q1, q2):
    """DGM of one configuration: ``(x, z, status)``.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    """
    return _dgm_cs(p, math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2))


@njit(inline="always")
def _dgm_cs(p, c1, s1, c2, s2):
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    a1x = p[_P.C1X] + l * c1
    a1z = l * s1
    a2x = p[_P.C2X] + l * c2
    a2z = l * s2
    ex, ez = a2x - a1x, a2z - a1z
    dist = math.sqrt(ex * ex + ez * ez)
    h = 0.5 * dist
    if h >= L * (1.0 - _SINGULAR_TOL) or dist < _SINGULAR_TOL * L:
        return 0.0, 0.0, PARALLEL_SINGULAR
    nx, nz = -ez / dist, ex / dist
    if nz < 0.0:
        nx, nz = -nx, -nz
    r = math.sqrt(L * L - h * h)
    return 0.5 * (a1x + a2x) + r * nx, 0.5 * (a1z + a2z) + r * nz, OK


@kernel
def forearm_terms(p, q1, q2, x, z):
    """Forearm vectors ``u_i`` and ``b_i = u_iᵀ v_i``: ``(u1x, u1z, u2x, u2z, b1, b2, detA)``.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    x, z : float
        Platform position in the x–z plane, m.
    """
    return _forearm_cs(p, math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2), x, z)


@njit(inline="always")
def _forearm_cs(p, c1, s1, c2, s2, x, z):
    l = p[_P.L_ARM]
    u1x, u1z = x - p[_P.C1X] - l * c1, z - l * s1
    u2x, u2z = x - p[_P.C2X] - l * c2, z - l * s2
    b1 = l * (-u1x * s1 + u1z * c1)
    b2 = l * (-u2x * s2 + u2z * c2)
    return u1x, u1z, u2x, u2z, b1, b2, u1x * u2z - u1z * u2x


@njit(inline="always")
def kinematics_point(p, q1, q2, d1, d2):
    """Position, Jacobian and ``J̇q̇`` at one state.

    Returns ``(x, z, J00, J01, J10, J11, jx, jz, status)`` with ``(jx, jz) = J̇_m q̇``.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, z, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, st
    u1x, u1z, u2x, u2z, b1, b2, det = _forearm_cs(p, c1, s1, c2, s2, x, z)
    scale = p[_P.L_FOREARM] * p[_P.L_FOREARM]
    if abs(det) < _SINGULAR_TOL * scale:
        return x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, PARALLEL_SINGULAR
    if abs(b1) < _SINGULAR_TOL * scale or abs(b2) < _SINGULAR_TOL * scale:
        return x, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, SERIAL_SINGULAR
    inv = 1.0 / det
    J00, J01 = u2z * b1 * inv, -u1z * b2 * inv
    J10, J11 = -u2x * b1 * inv, u1x * b2 * inv
    xd = J00 * d1 + J01 * d2
    zd = J10 * d1 + J11 * d2
    l = p[_P.L_ARM]
    # c_i = (u_iᵀ w_i) q̇_i² + ‖Ẋ − v_i q̇_i‖²,  J̇q̇ = −A⁻¹ c
    r1x, r1z = xd + l * s1 * d1, zd - l * c1 * d1
    r2x, r2z = xd + l * s2 * d2, zd - l * c2 * d2
    k1 = l * (u1x * c1 + u1z * s1) * d1 * d1 + r1x * r1x + r1z * r1z
    k2 = l * (u2x * c2 + u2z * s2) * d2 * d2 + r2x * r2x + r2z * r2z
    jx = -(u2z * k1 - u1z * k2) * inv
    jz = -(-u2x * k1 + u1x * k2) * inv
    return x, z, J00, J01, J10, J11, jx, jz, OK


@njit(inline="always")
def forward_dynamics_point(p, q1, q2, d1, d2, t1, t2):
    """Full-model joint accelerations (2) at one state: ``(q̈1, q̈2, status)``, rad/s².

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    t1, t2 : float
        Joint torques ``τ``, N·m.
    """
    x, z, J00, J01, J10, J11, jx, jz, st = kinematics_point(p, q1, q2, d1, d2)
    if st != OK:
        return math.nan, math.nan, st
    Ia, Mt, Mg, fv, g = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.G]
    l = p[_P.L_ARM]
    m00 = Ia + Mt * (J00 * J00 + J10 * J10)
    m01 = Mt * (J00 * J01 + J10 * J11)
    m11 = Ia + Mt * (J01 * J01 + J11 * J11)
    fx, fz = Mt * jx, Mt * (jz - g)
    r1 = t1 + Mg * l * math.cos(q1) - (J00 * fx + J10 * fz) - fv * d1
    r2 = t2 + Mg * l * math.cos(q2) - (J01 * fx + J11 * fz) - fv * d2
    det = m00 * m11 - m01 * m01
    a1 = (m11 * r1 - m01 * r2) / det
    a2 = (m00 * r2 - m01 * r1) / det
    return a1, a2, OK


@njit(inline="always")
def simplified_dynamics_point(p, q1, q2, d1, d2, t1, t2):
    """Accelerations of the simplified model (12)–(13): diagonal ``I_a``, no plate, no Coriolis.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    t1, t2 : float
        Joint torques ``τ``, N·m.
    """
    Ia, Mg, fv, l = p[_P.I_A], p[_P.M_G], p[_P.F_V], p[_P.L_ARM]
    a1 = (t1 + Mg * l * math.cos(q1) - fv * d1) / Ia
    a2 = (t2 + Mg * l * math.cos(q2) - fv * d2) / Ia
    return a1, a2, OK


@kernel
def configuration_status_point(p, q1, q2):
    """0 if ``q`` is a regular configuration of the elbows-out working mode, else a status code.

    In the working mode ``b_1 = u_1ᵀv_1 < 0`` and ``b_2 > 0``; a sign change means the chain went
    through a serial singularity into another working mode, where the IGM no longer inverts the DGM.
    The same tests as :func:`kinematics_point` on the same values, with the trigonometry and the
    DGM computed once (the plant checks this every period).

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, z, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return st
    _, _, _, _, b1, b2, det = _forearm_cs(p, c1, s1, c2, s2, x, z)
    scale = p[_P.L_FOREARM] * p[_P.L_FOREARM]
    if abs(det) < _SINGULAR_TOL * scale:
        return PARALLEL_SINGULAR
    if abs(b1) < _SINGULAR_TOL * scale or abs(b2) < _SINGULAR_TOL * scale:
        return SERIAL_SINGULAR
    if b1 > 0.0 or b2 < 0.0:
        return OTHER_MODE
    return OK


@njit(inline="always")
def jacobian_inverse_point(p, q1, q2):
    """``J_m⁻¹`` at one configuration: ``(K00, K01, K10, K11, status)``, rad/m (zeros unless OK).

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    """
    _, _, a, b, c, d, _, _, st = kinematics_point(p, q1, q2, 0.0, 0.0)
    if st != OK:
        return a, b, c, d, st
    det = a * d - b * c
    return d / det, -b / det, -c / det, a / det, OK


@njit(inline="always")
def joint_reference(p, X, Xd, Xdd, q, qd, qdd):
    """Joint reference of one Cartesian sample: ``q = IGM(X)``, ``q̇ = J⁻¹Ẋ``, ``q̈ = J⁻¹(Ẍ − J̇q̇)``;
    returns ``(status, cond(J_m))`` with the closed-form 2-norm condition number.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    X, Xd, Xdd : ndarray, shape (2,)
        Platform position (m), velocity (m/s) and acceleration (m/s²).
    q, qd, qdd : ndarray, shape (2,)
        Written: the joint angles (rad), rates (rad/s) and accelerations (rad/s²).
    """
    q1, q2, st = igm_point(p, X[0], X[1])
    if st == OK:
        _, _, a, b, c, d, _, _, st = kinematics_point(p, q1, q2, 0.0, 0.0)
    if st != OK:
        return st, 0.0
    det = a * d - b * c
    d1 = (d * Xd[0] - b * Xd[1]) / det
    d2 = (-c * Xd[0] + a * Xd[1]) / det
    jx, jz = kinematics_point(p, q1, q2, d1, d2)[6:8]
    rx, rz = Xdd[0] - jx, Xdd[1] - jz
    q[0], q[1], qd[0], qd[1] = q1, q2, d1, d2
    qdd[0] = (d * rx - b * rz) / det
    qdd[1] = (-c * rx + a * rz) / det
    s = a * a + b * b + c * c + d * d
    root = math.sqrt(max(s * s - 4.0 * det * det, 0.0))
    return OK, math.sqrt((s + root) / max(s - root, 1e-300))


# -- the robot's own entries of the kernel contract (pkmctl.robots.base) ------------------------


@njit(inline="always")
def arm_gravity(p, q, i):
    """Gravity column of the simplified regressor (15) for joint ``i``: ``−l cos q_i``.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    i : int
        Joint index, 0 or 1.
    """
    return -p[_P.L_ARM] * math.cos(q[i])


@njit(inline="always")
def condition_number(p, q):
    """``(status, cond(J_m))`` at ``q``, the 2-norm condition number in closed form.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    """
    _, _, a, b, c, d, _, _, st = kinematics_point(p, q[0], q[1], 0.0, 0.0)
    if st != OK:
        return st, math.inf
    s = a * a + b * b + c * c + d * d
    det = a * d - b * c
    root = math.sqrt(max(s * s - 4.0 * det * det, 0.0))
    return OK, math.sqrt((s + root) / max(s - root, 1e-300))


@njit(inline="always")
def configuration(p, q, X):
    """``(status, cond(J_m))`` at ``q`` and ``X = DGM(q)`` into ``X``, from one evaluation of the
    geometry (what the supervisor checks every period): the status of
    :func:`configuration_status_point`, the condition number of :func:`condition_number`.

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    X : ndarray, shape (2,)
        Written: the platform position ``DGM(q)``, m.
    """
    c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    x, z, st = _dgm_cs(p, c1, s1, c2, s2)
    X[0], X[1] = x, z
    if st != OK:
        return st, math.inf
    u1x, u1z, u2x, u2z, b1, b2, det = _forearm_cs(p, c1, s1, c2, s2, x, z)
    scale = p[_P.L_FOREARM] * p[_P.L_FOREARM]
    if abs(det) < _SINGULAR_TOL * scale:
        return PARALLEL_SINGULAR, math.inf
    if abs(b1) < _SINGULAR_TOL * scale or abs(b2) < _SINGULAR_TOL * scale:
        return SERIAL_SINGULAR, math.inf
    if b1 > 0.0 or b2 < 0.0:
        return OTHER_MODE, math.inf
    inv = 1.0 / det
    a, b, c, d = u2z * b1 * inv, -u1z * b2 * inv, -u2x * b1 * inv, u1x * b2 * inv
    s = a * a + b * b + c * c + d * d
    dj = a * d - b * c
    root = math.sqrt(max(s * s - 4.0 * dj * dj, 0.0))
    return OK, math.sqrt((s + root) / max(s - root, 1e-300))


@njit(inline="always")
def inverse_dynamics_point(p, q1, q2, d1, d2, a1, a2):
    """Full-model torques (2) that give ``q̈ = (a1, a2)`` at ``(q, q̇)``: ``(τ1, τ2, status)``, N·m.

    ``τ = I_a q̈ + f_v q̇ − M_g l cos q + M_tot J_mᵀ(J_m q̈ + J̇_m q̇ − g_vec)``, the same model as
    :func:`forward_dynamics_point` solved for the torque (zeros unless the configuration is regular).

    Parameters
    ----------
    p : ndarray
        Par2's packed parameter vector (:class:`Par2Packed`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    a1, a2 : float
        Joint accelerations ``q̈``, rad/s².
    """
    _, _, J00, J01, J10, J11, jx, jz, st = kinematics_point(p, q1, q2, d1, d2)
    if st != OK:
        return 0.0, 0.0, st
    Ia, Mt, Mg, fv, g, l = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.G], p[_P.L_ARM]
    ax = J00 * a1 + J01 * a2 + jx
    az = J10 * a1 + J11 * a2 + jz - g
    t1 = Ia * a1 + fv * d1 - Mg * l * math.cos(q1) + Mt * (J00 * ax + J10 * az)
    t2 = Ia * a2 + fv * d2 - Mg * l * math.cos(q2) + Mt * (J01 * ax + J11 * az)
    return t1, t2, OK
