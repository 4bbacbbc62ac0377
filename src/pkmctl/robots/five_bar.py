"""The planar five-bar robot (DexTAR-like): every working and assembly mode, rigid dynamics.

**Geometry** (plane x–y). Actuated pivots ``P_1 = (−d/2, 0)`` and ``P_2 = (+d/2, 0)`` on the base axis,
proximal links (arms) of length ``l``, distal links (forearms) of length ``L``, end effector ``X`` at the
common distal joint. Joint angle ``q_i`` from +x towards +y; elbow ``A_i = P_i + l(cos q_i, sin q_i)``;
closure ``‖X − A_i‖ = L``. With ``a_i = A_i − P_i``, ``u_i = X − A_i`` and ``×`` the scalar cross product:

* **working mode** (IGM branch) ``σ_i = sign((X − P_i) × a_i) = −sign(a_i × u_i)``:
  ``q_i = atan2(X − P_i) + σ_i acos((ρ_i² + l² − L²)/(2 l ρ_i))``, ``ρ_i = ‖X − P_i‖``, returned in
  ``(−π/2, 3π/2]`` (the cut, an arm along −y, is away from the workspace at ``y > 0``). ``"+-"`` is
  elbows out, the mode of Par2 (:mod:`pkmctl.robots.par2`);
* **assembly mode** (DGM branch) ``σ_A = sign((A_2 − A_1) × (X − A_1)) = sign(det A)``:
  ``X = (A_1 + A_2)/2 + σ_A h n`` with ``n`` the unit normal of ``A_1A_2`` turned by +90° and
  ``h = √(L² − ‖A_1A_2‖²/4)``. ``"+"`` puts the end effector beyond the elbows, away from the base.

**Velocity and acceleration.** Differentiating the closures, ``A Ẋ = B q̇`` with ``A = [u_1ᵀ; u_2ᵀ]``,
``B = diag(b_i)``, ``b_i = a_i × u_i``: ``J = A⁻¹B``, ``J⁻¹ = B⁻¹A``, and ``A Ẍ = B q̈ − k`` with
``k_i = (u_iᵀa_i) q̇_i² + ‖Ẋ − v_i q̇_i‖²``, ``v_i = l(−sin q_i, cos q_i)``, so ``J̇q̇ = −A⁻¹k``. Type-1
(serial) singularities are ``b_i = 0`` (arm and forearm aligned: the circles ``ρ_i = l + L`` and
``ρ_i = |L − l|``, the boundaries of a working mode); type-2 (parallel) singularities are
``det A = u_1 × u_2 = 0`` (forearms aligned; or elbows coincident, possible if ``d ≤ 2l``: the circles of
radius ``L`` about ``(0, ±√(l² − d²/4))``), the boundaries of an assembly mode. The kernels report them
as status codes and :func:`singularity_map` maps them.

**Dynamics** — the standard simplified rigid model used for Par2 (the Par2 paper's (2)): each arm
turns with ``I_a = I_mot + I_arm`` (rotor plus arm about its pivot, ``I_arm`` including half of the
forearm mass lumped at the elbow); the other half of each forearm moves with the end effector,
``M_tot = M_ee + n·M_forearm/2``. The forearm's own rotational inertia is not neglected but
approximated by these two point masses: ``m_f L²/4`` about its centre (a uniform bar has
``m_f L²/12``)::

    (I_a·1 + Jᵀ M_tot J) q̈ = τ + M_g l cos q − Jᵀ M_tot (J̇q̇ − g_vec) − f_v q̇

from ``T = ½ I_a ‖q̇‖² + ½ M_tot ‖Ẋ‖²`` and ``V = −M_g l Σ sin q_i − M_tot g_vecᵀX``. In a **vertical**
plane y points down, ``g_vec = (0, g)`` and ``M_g = g (M_arm + M_forearm)/2`` (arm centre of mass at
``l/2``, half forearm at the elbow); in a **horizontal** plane (DexTAR's) ``g_vec = 0`` and ``M_g = 0``.
The simplified model of the Dual Mode controller and the high-gain observer keeps
``I_a q̈_i = τ_i + M_g l cos q_i − f_v q̇_i`` (no end-effector mass, no coupling).

**Sources.** DexTAR is the five-bar of I. Bonev's laboratory at ÉTS Montréal, commercialised by
Mecademic: Campos, Bourbonnais, Bonev, Bigras, *Development of a five-bar parallel robot with large
workspace*, ASME IDETC 2010, whose argument for equal proximal and distal links (``l = L``, else the
workspace has holes) is quoted in public five-bar code; a public DexTAR study
(github.com/ameyaamd96/Trajectory-Generation-using-Inverse-Kinematics) lays out its four working
modes, two assembly modes, type-1/type-2 singularities and the switching of working modes to cover
the workspace. The numerical dimensions,
masses and motors of DexTAR were not found in public sources: the defaults of
:class:`FiveBarGeometry` and :class:`FiveBarDynamics` are plausible values whose reasoning each
docstring gives.

As in :mod:`pkmctl.robots.par2`, the kernels are Numba point kernels on a packed parameter vector
(:meth:`FiveBar.packed`, layout :class:`FiveBarPacked`, code 2) and scalars; the NumPy facade of
:class:`~pkmctl.robots.facade.ParallelRobot` validates input and raises
:class:`~pkmctl.errors.KinematicsError` naming the point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from pkmctl import ranges
from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.robots.base import G_EARTH, OK, as_points, check_non_negative, check_positive
from pkmctl.robots.facade import ParallelRobot
from pkmctl.robots.five_bar_kinematics import (  # noqa: F401  (the robot's point kernels, here for its adapters)
    _P,
    _STATUS_TEXT,
    ASSEMBLY_MODES,
    CODE,
    N_PACKED,
    OTHER_ASSEMBLY_MODE,
    OTHER_WORKING_MODE,
    PARALLEL_SINGULAR,
    SERIAL_SINGULAR,
    UNREACHABLE,
    WORKING_MODES,
    FiveBarPacked,
    _sign,
    condition_number,
    configuration,
    configuration_status_point,
    dgm_point,
    igm_point,
    jacobian_inverse_point,
    joint_reference,
    kinematics_point,
    map_batch,
    map_point,
    mode_signs_point,
    pose_status_point,
)
from pkmctl.robots.mechanism import ChainSpec, Mechanism, PlatformSpec, equivalent_arm, platform_split
from pkmctl.schema import param, validate

__all__ = [
    "FiveBar", "FiveBarConfig", "FiveBarDynamics", "FiveBarGeometry", "PLANES", "SEARCH_POINTS",
    "arm_gravity", "forward_dynamics_point", "inverse_dynamics_point", "pack", "simplified_dynamics_point"
]

PLANES = ("horizontal", "vertical")
"""Orientations of the plane of motion: no gravity in it, or gravity along +y (y down)."""



# -- parameters ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class FiveBarGeometry:
    """Geometric parameters of the five-bar, in metres (defaults: a DexTAR-like robot).

    Parameters
    ----------
    l : float
        Proximal link (arm) length ``P_i A_i``, m. Default 0.23 m: DexTAR's lengths are not public;
        0.23 m is the proximal length of a public five-bar study built on the DexTAR paper and gives
        a table-top workspace about 0.9 m across.
    L : float
        Distal link (forearm) length ``A_i X``, m. Default ``l``: DexTAR has equal proximal and distal
        links (Campos et al. 2010), which removes the workspace's holes.
    d : float
        Distance between the actuated pivots ``P_1 P_2``, m. Default 0.12 m (not public): about half
        a link, room for two direct-drive motor housings of about 0.1 m side by side; a smaller ``d``
        gives a larger workspace.
    """

    l: float = 0.23
    L: float | None = None
    d: float = 0.12

    def __post_init__(self) -> None:
        check_positive("l", self.l)
        if self.L is None:
            object.__setattr__(self, "L", self.l)
        check_positive("L", self.L)
        check_non_negative("d", self.d)

    @property
    def pivots(self) -> tuple[float, float]:
        """Abscissas of the actuated pivots ``P_1, P_2``, m."""
        return -self.d / 2, self.d / 2


@dataclass(frozen=True)
class FiveBarDynamics:
    """Dynamic parameters of the five-bar (not public for DexTAR: plausible values, reasoning below).

    Masses are those of aluminium links (2700 kg/m³): an arm bar 0.23 × 0.030 × 0.010 m (0.19 kg)
    plus its elbow bearing, a forearm bar 0.23 × 0.020 × 0.008 m (0.10 kg).

    Parameters
    ----------
    I_mot : float
        Rotor inertia of the (direct-drive) motor, kg·m². Default 2.0e-3: a torque motor of about
        20 N·m peak; 20 G along x at the workspace centre takes 11.3 N·m per joint with these
        defaults (``q̈ = 637 rad/s²``).
    I_arm : float
        Arm inertia about its pivot including the half forearm at the elbow, kg·m². Default
        ``M_arm l²/3 + (M_forearm/2) l² = 0.0062`` (uniform bar, point mass at the elbow).
    M_arm : float
        Arm mass, kg. Default 0.20 (bar and elbow bearing).
    M_forearm : float
        Forearm mass, kg. Default 0.10.
    M_ee : float
        End-effector mass including the payload, kg. Default 0.10: the common distal joint (a shaft,
        two bearings and a tool flange), no payload.
    f_v : float
        Viscous friction coefficient per joint, N·m·s/rad. Default 0.02: bearings of a direct drive.
    g : float
        Gravitational acceleration, m/s².
    plane : {"horizontal", "vertical"}
        Orientation of the plane of motion. ``"horizontal"`` (DexTAR's): no gravity in the plane;
        ``"vertical"``: gravity ``+g`` along y, which points down.
    n_chains : int
        Number of kinematic chains (2).
    """

    I_mot: float = 2.0e-3
    I_arm: float = 0.0062
    M_arm: float = 0.20
    M_forearm: float = 0.10
    M_ee: float = 0.10
    f_v: float = 0.02
    g: float = G_EARTH
    plane: str = "horizontal"
    n_chains: int = 2

    def __post_init__(self) -> None:
        for name in ("I_mot", "I_arm", "M_arm", "M_forearm", "M_ee", "f_v", "g"):
            check_non_negative(name, getattr(self, name))
        if self.I_mot + self.I_arm <= 0:
            raise ValueError("I_mot + I_arm must be positive")
        if self.plane not in PLANES:
            raise ValueError(f"plane must be 'horizontal' or 'vertical', got {self.plane!r}")
        if self.n_chains != 2:
            raise ValueError(f"a five-bar has n_chains = 2, got {self.n_chains!r}")

    @property
    def vertical(self) -> bool:
        """Whether gravity acts in the plane of motion."""
        return self.plane == "vertical"

    @property
    def g_plane(self) -> float:
        """Gravity in the plane of motion (along +y), m/s²: ``g`` if vertical, else 0."""
        return self.g if self.vertical else 0.0

    @property
    def I_a(self) -> float:
        """Per-joint actuated inertia ``I_mot + I_arm``, kg·m²."""
        return self.I_mot + self.I_arm

    @property
    def M_tot(self) -> float:
        """Mass moving with the end effector ``M_ee + n·M_forearm/2``, kg."""
        return self.M_ee + self.n_chains * self.M_forearm / 2

    @property
    def M_g(self) -> float:
        """Arm gravity coefficient ``g_plane (M_arm + M_forearm)/2``, N (0 in a horizontal plane)."""
        return self.g_plane * (self.M_arm + self.M_forearm) / 2

    def nominal_parameters(self) -> np.ndarray:
        """The simplified model's ``a = [I_a, I_a, f_v, M_g]``."""
        return np.array([self.I_a, self.I_a, self.f_v, self.M_g])


# -- the robot ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class FiveBar(ParallelRobot):
    """A planar five-bar robot in one working and assembly mode.

    Implements the :class:`~pkmctl.robots.base.Robot` protocol.

    Parameters
    ----------
    geometry : FiveBarGeometry
        Link lengths and pivot spacing.
    dynamics : FiveBarDynamics
        Inertias, masses, friction and the plane's orientation.
    working_mode : {"+-", "++", "-+", "--"}
        IGM branches ``σ_1σ_2``. Default ``"+-"`` (elbows out), the usual mode of five-bar
        pick-and-place robots and of three of the four paths of the public DexTAR study (written
        ``(−)(+)`` there, where the sign tells whether the elbow is right of the pivot-to-tool line).
    assembly_mode : {"+", "-"}
        DGM branch ``σ_A``. Default ``"+"`` (end effector beyond the elbows).
    workspace_centre : tuple of float, optional
        Nominal workspace centre ``(x, y)``, m. Default: the point of the half plane ``y > 0`` where
        ``cond(J)`` is smallest in these modes, on the axis ``x = 0`` if it has regular points, to the
        millimetre: ``(0, 0.368)`` m for the defaults, where ``cond(J) = 1.004``.
    """

    geometry: FiveBarGeometry = field(default_factory=FiveBarGeometry)
    dynamics: FiveBarDynamics = field(default_factory=FiveBarDynamics)
    working_mode: str = "+-"
    assembly_mode: str = "+"
    workspace_centre: tuple[float, float] | None = None

    kind = "five_bar"
    code = CODE
    plate_mass = "M_ee"
    """The dynamics field of the mass the platform carries (payloads are added to it)."""
    n_joints = 2
    axes = ("x", "y")
    vertical_axis = 1
    """Index of y, vertical and pointing down when ``plane = "vertical"`` (no gravity in a horizontal
    plane)."""
    statuses = _STATUS_TEXT

    @property
    def gravity(self) -> float:
        """Gravity along y in the plane of motion, m/s² (0 in a horizontal plane)."""
        return self.dynamics.g_plane

    @property
    def gravity_identifiable(self) -> bool:
        """Whether the regressor has the ``M_g`` column: only in a vertical plane (else unidentifiable)."""
        return self.dynamics.vertical

    def __post_init__(self) -> None:
        _sign(self.working_mode, WORKING_MODES, "working_mode")
        _sign(self.assembly_mode, ASSEMBLY_MODES, "assembly_mode")
        if self.workspace_centre is None:
            geo = self.geometry
            centre = _best_conditioned_point(geo.l, geo.L, geo.d, self.working_mode, self.assembly_mode)
            object.__setattr__(self, "workspace_centre", centre)
        c, _ = as_points(self.workspace_centre, "workspace_centre", 2)
        st = igm_point(self.packed(), c[0, 0], c[0, 1])[2]
        if st != OK:
            raise ValueError(f"workspace_centre ({c[0, 0]:.6g}, {c[0, 1]:.6g}) m {self.status_text(st)} "
                             f"in working mode {self.working_mode!r}, assembly mode {self.assembly_mode!r}")
        object.__setattr__(self, "workspace_centre", (float(c[0, 0]), float(c[0, 1])))

    @property
    def centre(self) -> np.ndarray:
        """Nominal workspace centre, m, shape (2,)."""
        return np.array(self.workspace_centre)

    def with_modes(self, working_mode: str | None = None, assembly_mode: str | None = None) -> FiveBar:
        """A copy in other modes (validated), with the workspace centre recomputed for them.

        Parameters
        ----------
        working_mode : {"++", "+-", "-+", "--"}, optional
            Working mode ``σ_1σ_2`` (IGM branches); default the current one.
        assembly_mode : {"+", "-"}, optional
            Assembly mode ``σ_A`` (DGM branch); default the current one.
        """
        return replace(self, working_mode=working_mode or self.working_mode,
                       assembly_mode=assembly_mode or self.assembly_mode, workspace_centre=None)

    def packed(self) -> np.ndarray:
        """Parameters as the float64 vector the compiled kernels read (layout :class:`FiveBarPacked`)."""
        return pack(self.geometry, self.dynamics, self.working_mode, self.assembly_mode)

    def working_mode_of(self, q) -> str:
        """The working mode (``"+-"``, …) of configuration ``q`` with the DGM's end effector.

        Parameters
        ----------
        q : array_like, shape (2,)
            Joint angles, rad.
        """
        q, _ = as_points(q, "q", 2)
        s1, s2, st = mode_signs_point(self.packed(), q[0, 0], q[0, 1])
        self._check(np.array([st]), q)
        return ("+" if s1 > 0 else "-") + ("+" if s2 > 0 else "-")

    def sketch(self, q) -> list[np.ndarray]:
        """Polylines at ``q``: each chain pivot → elbow → end effector, and the base ``P_1P_2``, m.

        Parameters
        ----------
        q : array_like, shape (2,)
            Joint angles, rad.
        """
        q = np.asarray(q, dtype=float)
        X = self.dgm(q)
        lines = []
        for qi, px in zip(q, self.geometry.pivots, strict=True):
            pivot = np.array([px, 0.0])
            elbow = pivot + self.geometry.l * np.array([math.cos(qi), math.sin(qi)])
            lines.append(np.array([pivot, elbow, X]))
        lines.append(np.array([[self.geometry.pivots[0], 0.0], [self.geometry.pivots[1], 0.0]]))
        return lines

    def mechanism(self) -> Mechanism:
        """The mechanism of this five-bar, equivalent to its full rigid model (:mod:`pkmctl.plant.mujoco`).

        The MuJoCo frame is the robot's (plane x–y, y down in a vertical plane); gravity is
        ``(0, +g, 0)`` in a vertical plane, ``(0, 0, −g)`` (normal to the plane, carried by the joints)
        in a horizontal one. Each arm is a body on hinge ``q_i`` at ``P_i = (∓d/2, 0, 0)`` about +z, with
        ``armature = I_mot``, ``damping = f_v`` and a gear-1 motor; its inertia about the pivot is
        ``I_arm`` (half forearm included) and its static moment ``(M_arm + M_forearm) l/2`` (``M_g l/g``
        in a vertical plane), with the arm's mass ``M_arm + M_forearm/2`` where those three values fit
        one body (:func:`~pkmctl.robots.mechanism.equivalent_arm`). Each forearm is hinged at its elbow with
        the half forearm ``M_forearm/2`` as a particle at its end; the end effector slides along x and y
        with ``M_ee``, so the three carry ``M_tot``. Two ``connect`` equalities join both forearms' ends
        to the end effector. The model's pose is the workspace centre, in the robot's working and
        assembly modes.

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
        end_mass, ee_mass = platform_split(dyn.M_tot, dyn.M_forearm / 2, 2)
        chains = []
        for i, px in enumerate(geo.pivots):
            pivot = np.array([px, 0.0, 0.0])
            arm = np.array([math.cos(q0[i]), math.sin(q0[i]), 0.0])
            chains.append(ChainSpec(
                pivot=tuple(pivot), axis=(0.0, 0.0, 1.0), q0=float(q0[i]), elbow=tuple(pivot + geo.l * arm),
                arm_mass=mass, arm_com=tuple(pivot + c * arm), arm_inertia=inertia,
                forearm_axes=((0.0, 0.0, 1.0),), attachment=(X0[0], X0[1], 0.0), end_mass=end_mass,
                I_mot=dyn.I_mot, f_v=dyn.f_v))
        platform = PlatformSpec(position=(X0[0], X0[1], 0.0),
                                axes=(("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0))), mass=ee_mass)
        gravity = (0.0, dyn.g, 0.0) if dyn.vertical else (0.0, 0.0, -dyn.g)
        return Mechanism("five_bar", tuple(chains), platform, gravity)


@dataclass(frozen=True)
class FiveBarConfig:
    """The ``[robot]`` section for the planar five-bar (``kind = "five_bar"``), DexTAR-like defaults.

    Parameters
    ----------
    l : float
        Proximal link (arm) length, m (DexTAR's is not public: see :class:`FiveBarGeometry`).
    L : float
        Distal link (forearm) length, m; by default equal to ``l``, as on DexTAR.
    d : float
        Distance between the actuated pivots, m.
    I_mot : float
        Motor inertia seen at the joint, kg·m².
    I_arm : float
        Arm inertia about its pivot, with the half forearm lumped at the elbow, kg·m².
    M_arm : float
        Arm mass, kg.
    M_forearm : float
        Forearm mass, kg.
    M_ee : float
        End-effector mass with its nominal payload, kg.
    f_v : float
        Viscous friction at each joint, N·m·s/rad.
    g : float
        Gravity, m/s².
    plane : str
        ``"horizontal"`` (DexTAR: no gravity in the plane) or ``"vertical"`` (gravity along +y, down).
    working_mode : str
        Signs of the two IGM branches, one of ``++``, ``+-``, ``-+``, ``--``.
    assembly_mode : str
        Branch of the DGM, ``+`` or ``-``.
    gear_ratio : float
        Motor turns per joint turn (DexTAR's motors are direct drive: 1).
    """

    l: float = param(0.23, unit="m", gt=0.0, max=ranges.LENGTH)
    L: float | None = param(None, unit="m", gt=0.0, max=ranges.LENGTH)
    d: float = param(0.12, unit="m", min=0.0, max=ranges.LENGTH)
    I_mot: float = param(2.0e-3, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    I_arm: float = param(0.0062, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    M_arm: float = param(0.20, unit="kg", min=0.0, max=ranges.MASS)
    M_forearm: float = param(0.10, unit="kg", min=0.0, max=ranges.MASS)
    M_ee: float = param(0.10, unit="kg", min=0.0, max=ranges.MASS)
    f_v: float = param(0.02, unit="N·m·s/rad", min=0.0, max=ranges.VISCOUS)
    g: float = param(G_EARTH, unit="m/s²", min=0.0, max=ranges.GRAVITY)
    plane: str = param("horizontal", choices=PLANES)
    working_mode: str = param("+-", choices=WORKING_MODES)
    assembly_mode: str = param("+", choices=ASSEMBLY_MODES)
    gear_ratio: float = param(1.0, gt=0.0, max=1e4)

    kind = "five_bar"
    section = "robot"

    def __post_init__(self) -> None:
        validate(self)
        try:
            self.robot()
        except ValueError as err:
            raise ScenarioError(f"[robot] {err}") from None

    def robot(self) -> FiveBar:
        """The nominal robot."""
        geo = FiveBarGeometry(l=self.l, L=self.L, d=self.d)
        dyn = FiveBarDynamics(I_mot=self.I_mot, I_arm=self.I_arm, M_arm=self.M_arm, M_forearm=self.M_forearm,
                              M_ee=self.M_ee, f_v=self.f_v, g=self.g, plane=self.plane)
        return FiveBar(geo, dyn, working_mode=self.working_mode, assembly_mode=self.assembly_mode)


def pack(geometry: FiveBarGeometry, dynamics: FiveBarDynamics, working_mode: str,
         assembly_mode: str) -> np.ndarray:
    """The packed parameter vector (layout :class:`FiveBarPacked`) of a five-bar in the given modes.

    Parameters
    ----------
    geometry : FiveBarGeometry
        Link lengths and pivot spacing.
    dynamics : FiveBarDynamics
        Dynamic parameters and plane.
    working_mode : str
        One of :data:`WORKING_MODES`.
    assembly_mode : str
        One of :data:`ASSEMBLY_MODES`.
    """
    s1, s2 = _sign(working_mode, WORKING_MODES, "working_mode")
    (sa,) = _sign(assembly_mode, ASSEMBLY_MODES, "assembly_mode")
    p = np.zeros(N_PACKED)
    p[_P.CODE] = CODE
    p[_P.L_ARM], p[_P.L_FOREARM] = geometry.l, geometry.L
    p[_P.P1X], p[_P.P2X] = geometry.pivots
    p[_P.SIGMA_1], p[_P.SIGMA_2], p[_P.SIGMA_A] = s1, s2, sa
    p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V] = dynamics.I_a, dynamics.M_tot, dynamics.M_g, dynamics.f_v
    p[_P.G_PLANE], p[_P.VERTICAL] = dynamics.g_plane, float(dynamics.vertical)
    return p


SEARCH_POINTS = 2000
"""Most grid points along the reach in the search for the best-conditioned point."""


@functools.lru_cache(maxsize=64)
def _best_conditioned_point(l: float, L: float, d: float, working: str, assembly: str):
    """Smallest ``cond(J)`` in the modes on the axis ``x = 0, y > 0`` (else the half plane), to the mm
    (to :data:`SEARCH_POINTS` points along the reach for a robot larger than 2 m, so that the search's
    memory and time do not grow with the geometry)."""
    p = pack(FiveBarGeometry(l=l, L=L, d=d), FiveBarDynamics(), working, assembly)
    reach = l + L + d / 2
    per_m = min(1000.0, SEARCH_POINTS / reach)  # grid points per metre
    ys = np.arange(1, int(reach * per_m)) / per_m
    for xs in (np.zeros(1), np.arange(-int(reach * per_m), int(reach * per_m) + 1, 5) / per_m):
        XX, YY = np.meshgrid(xs, ys)
        pts = np.column_stack([XX.ravel(), YY.ravel()])
        _, cond, _, status = map_batch(p, pts)
        cond[status != OK] = np.inf
        k = int(np.argmin(cond))
        if np.isfinite(cond[k]):
            return float(pts[k, 0]), float(pts[k, 1])
    raise ValueError(f"no regular point with y > 0 in working mode {working!r}, assembly {assembly!r}")


@kernel
def forward_dynamics_point(p, q1, q2, d1, d2, t1, t2):
    """Full-model joint accelerations at one state: ``(q̈1, q̈2, status)``, rad/s² (zeros unless OK).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    t1, t2 : float
        Joint torques ``τ``, N·m.
    """
    _, _, J00, J01, J10, J11, jx, jy, st = kinematics_point(p, q1, q2, d1, d2)
    if st != OK:
        return 0.0, 0.0, st
    Ia, Mt, Mg, fv, l = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.L_ARM]
    m00 = Ia + Mt * (J00 * J00 + J10 * J10)
    m01 = Mt * (J00 * J01 + J10 * J11)
    m11 = Ia + Mt * (J01 * J01 + J11 * J11)
    fx, fy = Mt * jx, Mt * (jy - p[_P.G_PLANE])
    r1 = t1 + Mg * l * math.cos(q1) - (J00 * fx + J10 * fy) - fv * d1
    r2 = t2 + Mg * l * math.cos(q2) - (J01 * fx + J11 * fy) - fv * d2
    det = m00 * m11 - m01 * m01
    return (m11 * r1 - m01 * r2) / det, (m00 * r2 - m01 * r1) / det, OK


@njit(inline="always")
def simplified_dynamics_point(p, q1, q2, d1, d2, t1, t2):
    """Simplified model: ``I_a q̈_i = τ_i + M_g l cos q_i − f_v q̇_i`` (``M_g = 0`` if horizontal).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    t1, t2 : float
        Joint torques ``τ``, N·m.
    """
    Ia, Mg, fv, l = p[_P.I_A], p[_P.M_G], p[_P.F_V], p[_P.L_ARM]
    return (t1 + Mg * l * math.cos(q1) - fv * d1) / Ia, (t2 + Mg * l * math.cos(q2) - fv * d2) / Ia, OK


@njit(inline="always")
def arm_gravity(p, q, i):
    """Gravity column of the simplified regressor for joint ``i``: ``−l cos q_i``, 0 if horizontal.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    i : int
        Joint index, 0 or 1.
    """
    return -p[_P.VERTICAL] * p[_P.L_ARM] * math.cos(q[i])


@njit(inline="always")
def inverse_dynamics_point(p, q1, q2, d1, d2, a1, a2):
    """Full-model torques that give ``q̈ = (a1, a2)`` at ``(q, q̇)``: ``(τ1, τ2, status)``, N·m.

    ``τ = I_a q̈ + f_v q̇ − M_g l cos q + M_tot Jᵀ(J q̈ + J̇ q̇ − g_vec)``, the model of
    :func:`forward_dynamics_point` solved for the torque (zeros unless the configuration is regular).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    a1, a2 : float
        Joint accelerations ``q̈``, rad/s².
    """
    _, _, J00, J01, J10, J11, jx, jy, st = kinematics_point(p, q1, q2, d1, d2)
    if st != OK:
        return 0.0, 0.0, st
    Ia, Mt, Mg, fv, l = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.L_ARM]
    ax = J00 * a1 + J01 * a2 + jx
    ay = J10 * a1 + J11 * a2 + jy - p[_P.G_PLANE]
    t1 = Ia * a1 + fv * d1 - Mg * l * math.cos(q1) + Mt * (J00 * ax + J10 * ay)
    t2 = Ia * a2 + fv * d2 - Mg * l * math.cos(q2) + Mt * (J01 * ax + J11 * ay)
    return t1, t2, OK
