"""Clavel's Delta robot: three rotary actuators, parallelogram forearms, a translating platform.

Geometry and conventions
------------------------
Base frame at the centre of the base triangle, **z down** (gravity ``g_vec = (0, 0, +g)``), x and y
horizontal, right-handed. Actuator ``i`` (``i = 1, 2, 3``) sits at the azimuth ``φ_i = 0°, 120°,
240°`` measured from +x towards +y; ``e_i = (cos φ_i, sin φ_i, 0)`` is its outward radial unit
vector. Its pivot is ``P_i = R e_i`` and its axis is horizontal, tangent to the base circle.
The joint angle ``q_i`` is the angle of arm ``i`` **from the base plane, positive downward**
(``q_i = 0``: arm horizontal and pointing outward; ``q_i = π/2``: pointing straight down). Elbow
``A_i = P_i + l (cos q_i e_i + sin q_i ẑ)``. The parallelograms keep the platform parallel to the
base with a fixed orientation, so its attachment points are ``B_i = X + r e_i`` and each chain is
the sphere constraint ``‖X − S_i(q_i)‖ = L`` around ``S_i = A_i − r e_i``.

Kinematics
----------
* IGM, per arm (circle–sphere intersection). With ``a = X·e_i − (R − r)``, ``b = X·t_i``
  (``t_i = ẑ × e_i``) and ``z`` the depth: ``a cos q + z sin q = k``,
  ``k = (a² + b² + z² + l² − L²)/(2l)``, so ``q_i = atan2(z, a) − arccos(k/√(a² + z²))``:
  the **knees-out** working mode (the elbow on the outer side of the line from the equivalent pivot
  ``C_i = (R − r) e_i`` to the platform). Unreachable when ``|k| > √(a² + z²)``.
* DGM (three-sphere intersection of radius ``L`` around ``S_1, S_2, S_3``), closed form; the
  **assembly mode** is the solution below the plane of the three centres (larger depth); the IGM
  reports the mirror points above that plane as outside the workspace, so that DGM∘IGM = id.
* Jacobian: differentiating ``u_iᵀu_i = L²`` with the forearm vector ``u_i = X − S_i`` gives
  ``A Ẋ = B q̇`` with the rows of ``A`` the ``u_iᵀ`` and ``B = diag(b_i)``,
  ``b_i = u_iᵀ v_i``, ``v_i = ∂A_i/∂q_i = l(−sin q_i e_i + cos q_i ẑ)``; so ``J = A⁻¹B`` and
  ``J⁻¹ = B⁻¹A``. Differentiating once more, ``J̇q̇ = −A⁻¹c`` with
  ``c_i = ‖Ẋ − v_i q̇_i‖² + (u_iᵀ w_i) q̇_i²``, ``w_i = A_i − P_i``.
* Serial singularity: ``b_i → 0`` (arm and forearm aligned in the arm's plane); parallel
  singularity: ``det A → 0`` (the three forearms coplanar). In the knees-out mode every ``b_i > 0``;
  a sign change means a chain went through a serial singularity into the knees-in mode.

Dynamics (the standard simplified model of the Delta)
-----------------------------------------------------
Codourey's model (A. Codourey, "Dynamic modeling of parallel robots for computed-torque control
implementation", Int. J. Robotics Research 17(12), 1325–1336, 1998), as used by A. Olsson,
"Modeling and control of a Delta-3 robot", MSc thesis, Lund University, ISRN
LUTFD2/TFRT--5834--SE, 2009: the mass ``M_forearm`` of each parallelogram is split between its two
ends, a fraction ``ρ`` at the elbow and ``1 − ρ`` at the platform (the papers call the forearms'
rotational inertia neglected; the two point masses in fact give each forearm the central moment
``ρ(1 − ρ) M_forearm L²``, 2/9 · M_forearm L² for ρ = 2/3, where a uniform bar has 1/12);
``ρ = 2/3`` is Olsson's value in his implementation of Codourey's model (a parameter: ``ρ = 1/2``
puts the forearm's centre of mass right for gravity). Then, per joint,

* ``I_arm = I_arm_body + ρ M_forearm l²`` (arm about its pivot, elbow share included),
  ``I_a = I_mot + I_arm`` with ``I_mot`` the motor and gearbox inertia seen at the joint;
* ``M_tot = M_platform + 3 (1 − ρ) M_forearm`` (platform, payload included, plus the platform
  shares);
* ``M_g = g (M_arm r_G + ρ M_forearm l) / l`` (N), so that the gravity torque of arm ``i`` is
  ``M_g l cos q_i`` (``r_G``: distance of the arm's centre of mass from its pivot).

Kinetic energy ``T = ½ I_a ‖q̇‖² + ½ M_tot ‖Ẋ‖²``, potential energy
``V = −M_g l Σ sin q_i − M_tot g z``; Lagrange's equations give the **full model**

    (I_a·1 + Jᵀ M_tot J) q̈ = τ + M_g l cos q − Jᵀ M_tot (J̇q̇ − g_vec) − f_v q̇,

and the **simplified model** of the Dual Mode controller and the high-gain observer keeps the
diagonal ``I_a``, the arm gravity and the viscous friction:
``I_a q̈_i = τ_i + M_g l cos q_i − f_v q̇_i``. Its regressor column of gravity is
``arm_gravity(q, i) = −l cos q_i`` (``τ_i = I_a q̈_i + f_v q̇_i + M_g·arm_gravity``), as for Par2.

Default parameters
------------------
Commercial Deltas publish no dynamic data: the ABB IRB 360 FlexPicker data sheet (ROB0082EN) gives
payloads of 1 to 8 kg and working diameters of 800, 1130 and 1600 mm, not link lengths, masses or
inertias. The defaults are therefore a plausible Delta of **1130 mm working diameter**, sized here
(see :class:`DeltaGeometry` and :class:`DeltaDynamics` for each value and its reasoning).

The numerical kernels follow the contract of :mod:`pkmctl.robots.base`: scalar, allocation-free
Numba functions on the packed vector (:class:`DeltaPacked`, entry 0 the dispatch code 3), the 3×3
linear algebra written out by hand (adjugate inverse), and array-form wrappers compiled with
``inline="always"``. The :class:`Delta` methods wrap them for NumPy users, validate their input and
raise :class:`~pkmctl.errors.KinematicsError` naming the point instead of returning NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pkmctl import ranges
from pkmctl.compiler import kernel
from pkmctl.errors import ScenarioError
from pkmctl.robots.base import G_EARTH, check_non_negative, check_positive
from pkmctl.robots.delta_kinematics import (
    _P,
    CODE,
    OK,
    OTHER_MODE,
    PARALLEL_SINGULAR,
    SERIAL_SINGULAR,
    UNREACHABLE,
    DeltaPacked,
    _cos_sin3,
    _dgm_cs,
    _forearm,
    dgm_point,
    igm_point,
    kinematics_point,
)
from pkmctl.robots.facade import ParallelRobot
from pkmctl.robots.linalg3 import condition_number_point
from pkmctl.robots.linalg3 import inverse3 as _inverse3
from pkmctl.robots.mechanism import ChainSpec, Mechanism, PlatformSpec, equivalent_arm, platform_split
from pkmctl.schema import param, validate

__all__ = [
    "ACTUATOR_ANGLES", "CODE", "Delta", "DeltaConfig", "DeltaDynamics", "DeltaGeometry", "DeltaPacked",
    "N_PACKED", "OK", "OTHER_MODE", "PARALLEL_SINGULAR", "SERIAL_SINGULAR", "UNREACHABLE", "arm_gravity",
    "condition_number", "configuration", "configuration_status_point", "dgm_point",
    "forward_dynamics_point", "igm_point", "inverse_dynamics_point", "jacobian_inverse_point",
    "joint_reference", "kinematics_point", "simplified_dynamics_point"
]


N_PACKED = len(DeltaPacked)


_STATUS_TEXT = {
    UNREACHABLE: "is outside the reachable workspace",
    PARALLEL_SINGULAR: "is at (or beyond) a parallel singularity",
    SERIAL_SINGULAR: "is at a serial singularity",
    OTHER_MODE: "has left the knees-out working mode (through a serial singularity)",
}


ACTUATOR_ANGLES = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
"""Azimuths ``φ_i`` of the actuators, rad, from +x towards +y."""


@dataclass(frozen=True)
class DeltaGeometry:
    """Geometric parameters of the Delta, in metres.

    The defaults are a Delta of 1130 mm working diameter (the ABB IRB 360-x/1130 class, whose data
    sheet gives the working range but not the link lengths): arms of about a third of the working
    diameter, ``L/l = 2.3`` and ``R/l = 0.57`` (near the ``L/l ≈ 2``, ``R/l ≈ 0.6`` quoted from Rey
    and Clavel's "The Delta parallel robot"), a small platform.
    Measured with them: the Ø 1130 mm disc is reachable with ``cond(J) < 5`` at every depth from
    0.50 to 0.75 m, a working cylinder Ø 1130 × 250 mm; its middle ``z0 = 0.625`` m is the default
    centre, where the arms are horizontal, ``cond(J) = 1.77`` (close to the minimum over depths),
    and the standard 25/305/25 mm pick-and-place cycle around it keeps ``cond(J) ≤ 1.89`` in every
    horizontal direction (tested).

    Parameters
    ----------
    R : float
        Base radius: distance of each actuated pivot ``P_i`` from the base centre, m.
    r : float
        Platform radius: distance of each forearm attachment ``B_i`` from the platform centre, m.
    l : float
        Arm length ``P_i A_i``, m.
    L : float
        Forearm (parallelogram) length ``A_i B_i``, m.
    z0 : float
        Depth of the nominal workspace centre ``(0, 0, z0)`` below the base plane, m.
    """

    R: float = 0.20
    r: float = 0.05
    l: float = 0.35
    L: float = 0.80
    z0: float = 0.625

    def __post_init__(self) -> None:
        for name in ("R", "l", "L", "z0"):
            check_positive(name, getattr(self, name))
        check_non_negative("r", self.r)
        if self.r >= self.R:
            raise ValueError(f"platform radius r={self.r} m must be smaller than base radius R={self.R} m")
        if self.L <= self.l:
            raise ValueError(f"forearm L={self.L} m must be longer than arm l={self.l} m")

    @property
    def centre(self) -> np.ndarray:
        """Nominal workspace centre ``(0, 0, z0)``, m."""
        return np.array([0.0, 0.0, self.z0])

    def radial(self, i: int) -> np.ndarray:
        """Outward unit vector ``e_i`` of actuator ``i`` (0, 1, 2).

        Parameters
        ----------
        i : int
            Actuator index, 0, 1 or 2 (azimuth :data:`ACTUATOR_ANGLES` ``[i]``).
        """
        phi = ACTUATOR_ANGLES[i]
        return np.array([math.cos(phi), math.sin(phi), 0.0])


@dataclass(frozen=True)
class DeltaDynamics:
    """Dynamic parameters of the Delta's simplified model (Codourey 1998).

    Defaults: a carbon-fibre Delta of 1130 mm working diameter, masses from densities (no
    commercial Delta publishes them). Arm: a carbon-fibre tube (Ø 40 × 2 mm, 1600 kg/m³, 0.35 m:
    0.13 kg) on an aluminium hub (0.30 kg near the pivot) with the elbow ball studs (0.15 kg at
    ``l``): 0.6 kg, centre of mass 0.15 m from the pivot, 0.025 kg·m² about it. Forearm: two
    carbon-fibre rods (Ø 14 × 1.5 mm, 0.8 m: 0.075 kg each), four ball cups (20 g each) and the
    springs: 0.25 kg per parallelogram. Platform with a vacuum gripper: 0.4 kg. Motor: a servo of about
    1.5 kW (rotor and brake 1.4·10⁻⁴ kg·m²) with a planetary gearbox (0.2·10⁻⁴ kg·m² at its input,
    ratio 22.4): ``1.6·10⁻⁴ × 22.4² ≈ 0.08`` kg·m² at the joint, of the order of the load inertia
    (inertia matching). Viscous friction: a no-load running torque of about 0.3 N·m at
    3000 rpm at the motor, ``1·10⁻³ N·m·s/rad × 22.4²`` ≈ 0.5 N·m·s/rad at the joint.

    Parameters
    ----------
    I_mot : float
        Motor (rotor, brake) and gearbox inertia seen at the joint, kg·m².
    I_arm_body : float
        Inertia of the arm alone (with its elbow hardware) about its pivot, kg·m².
    M_arm : float
        Arm mass (with its elbow hardware), kg.
    arm_com : float
        Distance ``r_G`` of the arm's centre of mass from its pivot, m.
    M_forearm : float
        Mass of one forearm parallelogram (both rods and their joints), kg.
    elbow_fraction : float
        Fraction ``ρ`` of each forearm's mass lumped at the elbow, the rest at the platform.
        Default 2/3 (Olsson 2009, implementing Codourey 1998).
    M_platform : float
        Platform mass including the payload, kg.
    f_v : float
        Viscous friction coefficient at each joint, N·m·s/rad.
    g : float
        Gravitational acceleration, m/s².
    """

    I_mot: float = 0.08
    I_arm_body: float = 0.025
    M_arm: float = 0.6
    arm_com: float = 0.15
    M_forearm: float = 0.25
    elbow_fraction: float = 2.0 / 3.0
    M_platform: float = 0.4
    f_v: float = 0.5
    g: float = G_EARTH

    def __post_init__(self) -> None:
        for name in ("I_mot", "I_arm_body", "M_arm", "arm_com", "M_forearm", "M_platform", "f_v", "g"):
            check_non_negative(name, getattr(self, name))
        check_non_negative("elbow_fraction", self.elbow_fraction)
        if self.elbow_fraction > 1.0:
            raise ValueError(f"elbow_fraction must be in [0, 1], got {self.elbow_fraction!r}")

    def I_arm(self, l: float) -> float:
        """Arm inertia about its pivot with the elbow share of the forearm, kg·m².

        Parameters
        ----------
        l : float
            Arm length ``P_i A_i``, m (where the elbow share of the forearm sits).
        """
        return self.I_arm_body + self.elbow_fraction * self.M_forearm * l * l

    def I_a(self, l: float) -> float:
        """Per-joint actuated inertia ``I_mot + I_arm``, kg·m².

        Parameters
        ----------
        l : float
            Arm length ``P_i A_i``, m.
        """
        return self.I_mot + self.I_arm(l)

    @property
    def M_tot(self) -> float:
        """Mass moving with the platform ``M_platform + 3(1 − ρ)M_forearm``, kg."""
        return self.M_platform + 3.0 * (1.0 - self.elbow_fraction) * self.M_forearm

    def M_g(self, l: float) -> float:
        """Gravity coefficient ``g (M_arm r_G + ρ M_forearm l)/l``, N.

        Parameters
        ----------
        l : float
            Arm length ``P_i A_i``, m.
        """
        return self.g * (self.M_arm * self.arm_com + self.elbow_fraction * self.M_forearm * l) / l


@dataclass(frozen=True)
class Delta(ParallelRobot):
    """Clavel's Delta robot: geometry, dynamics and the models built on them.

    Implements the :class:`~pkmctl.robots.base.Robot` protocol (3 joints, axes x, y, z, z down).

    Parameters
    ----------
    geometry : DeltaGeometry
        Link lengths and the workspace centre.
    dynamics : DeltaDynamics
        Masses, inertias and friction of the simplified model.
    """

    geometry: DeltaGeometry = field(default_factory=DeltaGeometry)
    dynamics: DeltaDynamics = field(default_factory=DeltaDynamics)

    kind = "delta"
    code = CODE
    plate_mass = "M_platform"
    """The dynamics field of the mass the platform carries (payloads are added to it)."""
    n_joints = 3
    axes = ("x", "y", "z")
    vertical_axis = 2
    statuses = _STATUS_TEXT

    def __post_init__(self) -> None:
        if self.I_a <= 0:
            raise ValueError("I_mot + I_arm must be positive")

    # -- derived parameters -----------------------------------------------------------------
    @property
    def I_a(self) -> float:
        """Per-joint actuated inertia ``I_mot + I_arm_body + ρ M_forearm l²``, kg·m²."""
        return self.dynamics.I_a(self.geometry.l)

    @property
    def M_tot(self) -> float:
        """Mass moving with the platform, kg."""
        return self.dynamics.M_tot

    @property
    def M_g(self) -> float:
        """Gravity coefficient of the simplified model, N (``τ_grav,i = M_g l cos q_i``)."""
        return self.dynamics.M_g(self.geometry.l)

    @property
    def centre(self) -> np.ndarray:
        """Nominal workspace centre ``(0, 0, z0)``, m."""
        return self.geometry.centre

    def packed(self) -> np.ndarray:
        """Parameters as the float64 vector the compiled kernels read."""
        geo = self.geometry
        p = np.zeros(N_PACKED)
        p[_P.CODE] = CODE
        p[_P.BASE_RADIUS], p[_P.PLATFORM_RADIUS] = geo.R, geo.r
        p[_P.L_ARM], p[_P.L_FOREARM] = geo.l, geo.L
        p[_P.I_A], p[_P.M_TOT], p[_P.M_G] = self.I_a, self.M_tot, self.M_g
        p[_P.F_V], p[_P.G] = self.dynamics.f_v, self.dynamics.g
        return p

    def inverse_dynamics(self, q, qdot, qddot) -> np.ndarray:
        """Torques (N·m) of the full model that produce ``qddot`` at ``(q, qdot)``; rows (N, 3).

        Parameters
        ----------
        q, qdot, qddot : array_like, shape (3,) or (N, 3)
            Joint angles (rad), rates (rad/s) and accelerations (rad/s²).
        """
        return self.regressor(q, qdot, qddot) @ self.base_parameters()  # the regressor's own sums

    def sketch(self, q) -> list[np.ndarray]:
        """Polylines (m) at ``q``: the base triangle, each chain pivot → elbow → platform joint,
        and the platform triangle.

        Parameters
        ----------
        q : array_like, shape (3,)
            Joint angles, rad.
        """
        q = np.asarray(q, dtype=float)
        geo = self.geometry
        X = self.dgm(q)
        pivots = [geo.R * geo.radial(i) for i in range(3)]
        joints = [X + geo.r * geo.radial(i) for i in range(3)]
        lines = [np.array(pivots + pivots[:1])]
        for i in range(3):
            arm = math.cos(q[i]) * geo.radial(i) + np.array([0.0, 0.0, math.sin(q[i])])
            elbow = pivots[i] + geo.l * arm
            lines.append(np.array([pivots[i], elbow, joints[i]]))
        lines.append(np.array(joints + joints[:1]))
        return lines

    def mechanism(self) -> Mechanism:
        """The mechanism of this Delta, equivalent to its full model (see :mod:`pkmctl.plant.mujoco`).

        The MuJoCo frame is the robot's (z down); gravity is ``(0, 0, +g)``. Each arm is a body on
        hinge ``q_i`` at ``P_i = R e_i`` about ``e_i × ẑ`` (so that ``q_i`` turns ``e_i`` towards +z), with
        ``armature = I_mot``, ``damping = f_v`` and a gear-1 motor; its inertia about the pivot is
        ``I_arm = I_arm_body + ρ M_forearm l²`` and its static moment ``M_arm r_G + ρ M_forearm l = M_g l/g``,
        with the mass ``M_arm + ρ M_forearm`` where those three values fit one body
        (:func:`~pkmctl.robots.mechanism.equivalent_arm`). Each parallelogram is one forearm on a universal
        joint at the elbow (a hinge parallel to the actuator's axis, then one normal to it and to the
        forearm at the model's pose), with its platform share ``(1 − ρ) M_forearm`` as a particle at its
        end; the platform slides along x, y and z (it cannot rotate, as the parallelograms keep it)
        with ``M_platform``, so the four carry ``M_tot``. ``connect`` equalities close the loops at
        ``B_i = X + r e_i``. The model's pose is the workspace centre.

        Returns
        -------
        Mechanism
            Its chains, platform and gravity at the workspace centre (MJCF: :func:`pkmctl.plant.mujoco.mjcf`).
        """
        geo, dyn = self.geometry, self.dynamics
        X0 = self.centre
        q0 = self.igm(X0)
        rho = dyn.elbow_fraction
        moment = dyn.M_arm * dyn.arm_com + rho * dyn.M_forearm * geo.l
        mass, c, inertia = equivalent_arm(dyn.I_arm(geo.l), moment, dyn.M_arm + rho * dyn.M_forearm)
        end_mass, platform_mass = platform_split(dyn.M_tot, (1.0 - rho) * dyn.M_forearm, 3)
        z = np.array([0.0, 0.0, 1.0])
        chains = []
        for i in range(3):
            e = geo.radial(i)
            axis = np.cross(e, z)
            pivot = geo.R * e
            arm = math.cos(q0[i]) * e + math.sin(q0[i]) * z
            elbow = pivot + geo.l * arm
            attachment = X0 + geo.r * e
            swing = np.cross(axis, attachment - elbow)
            chains.append(ChainSpec(
                pivot=tuple(pivot), axis=tuple(axis), q0=float(q0[i]), elbow=tuple(elbow), arm_mass=mass,
                arm_com=tuple(pivot + c * arm), arm_inertia=inertia,
                forearm_axes=(tuple(axis), tuple(swing / np.linalg.norm(swing))),
                attachment=tuple(attachment), end_mass=end_mass, I_mot=dyn.I_mot, f_v=dyn.f_v))
        platform = PlatformSpec(position=tuple(X0), axes=(("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0)),
                                                         ("z", (0.0, 0.0, 1.0))), mass=platform_mass)
        return Mechanism("delta", tuple(chains), platform, (0.0, 0.0, dyn.g))


@dataclass(frozen=True)
class DeltaConfig:
    """The ``[robot]`` section for the Delta (``kind = "delta"``); defaults and their reasoning are
    those of :class:`DeltaGeometry` and :class:`DeltaDynamics`.

    Parameters
    ----------
    R : float
        Base radius (pivot circle), m.
    r : float
        Platform radius (elbow-joint circle on the platform), m.
    l : float
        Arm length, m.
    L : float
        Forearm (parallelogram) length, m.
    z0 : float
        Depth of the nominal workspace centre below the base plane, m.
    I_mot : float
        Motor and gearbox inertia seen at the joint, kg·m².
    I_arm_body : float
        Inertia of the arm alone about its pivot, kg·m².
    M_arm : float
        Arm mass, kg.
    arm_com : float
        Distance of the arm's centre of mass from its pivot, m.
    M_forearm : float
        Mass of one forearm (parallelogram), kg.
    elbow_fraction : float
        Share of a forearm's mass lumped at the elbow (the rest at the platform).
    M_platform : float
        Platform mass with its nominal payload, kg.
    f_v : float
        Viscous friction at each joint, N·m·s/rad.
    g : float
        Gravity, m/s².
    gear_ratio : float
        Motor turns per joint turn.
    """

    R: float = param(0.20, unit="m", gt=0.0, max=ranges.LENGTH)
    r: float = param(0.05, unit="m", min=0.0, max=ranges.LENGTH)
    l: float = param(0.35, unit="m", gt=0.0, max=ranges.LENGTH)
    L: float = param(0.80, unit="m", gt=0.0, max=ranges.LENGTH)
    z0: float = param(0.625, unit="m", gt=0.0, max=ranges.LENGTH)
    I_mot: float = param(0.08, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    I_arm_body: float = param(0.025, unit="kg·m²", min=0.0, max=ranges.INERTIA)
    M_arm: float = param(0.6, unit="kg", min=0.0, max=ranges.MASS)
    arm_com: float = param(0.15, unit="m", min=0.0, max=ranges.LENGTH)
    M_forearm: float = param(0.25, unit="kg", min=0.0, max=ranges.MASS)
    elbow_fraction: float = param(2.0 / 3.0, min=0.0, max=1.0)
    M_platform: float = param(0.4, unit="kg", min=0.0, max=ranges.MASS)
    f_v: float = param(0.5, unit="N·m·s/rad", min=0.0, max=ranges.VISCOUS)
    g: float = param(G_EARTH, unit="m/s²", min=0.0, max=ranges.GRAVITY)
    gear_ratio: float = param(22.4, gt=0.0, max=1e4)

    kind = "delta"
    section = "robot"

    def __post_init__(self) -> None:
        validate(self)
        try:
            self.robot()
        except ValueError as err:
            raise ScenarioError(f"[robot] {err}") from None

    def robot(self) -> Delta:
        """The nominal robot."""
        geo = DeltaGeometry(R=self.R, r=self.r, l=self.l, L=self.L, z0=self.z0)
        dyn = DeltaDynamics(I_mot=self.I_mot, I_arm_body=self.I_arm_body, M_arm=self.M_arm,
                            arm_com=self.arm_com, M_forearm=self.M_forearm,
                            elbow_fraction=self.elbow_fraction, M_platform=self.M_platform, f_v=self.f_v,
                            g=self.g)
        return Delta(geo, dyn)


@kernel
def forward_dynamics_point(p, q1, q2, q3, d1, d2, d3, t1, t2, t3):
    """Full-model joint accelerations at one state: ``(q̈1, q̈2, q̈3, status)``, rad/s².

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    d1, d2, d3 : float
        Joint rates ``q̇``, rad/s.
    t1, t2, t3 : float
        Joint torques ``τ``, N·m.
    """
    r = kinematics_point(p, q1, q2, q3, d1, d2, d3)
    if r[15] != OK:
        return 0.0, 0.0, 0.0, r[15]
    J00, J01, J02, J10, J11, J12, J20, J21, J22 = r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11]
    Ia, Mt, Mg, fv, g, l = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.G], p[_P.L_ARM]
    m00 = Ia + Mt * (J00 * J00 + J10 * J10 + J20 * J20)
    m01 = Mt * (J00 * J01 + J10 * J11 + J20 * J21)
    m02 = Mt * (J00 * J02 + J10 * J12 + J20 * J22)
    m11 = Ia + Mt * (J01 * J01 + J11 * J11 + J21 * J21)
    m12 = Mt * (J01 * J02 + J11 * J12 + J21 * J22)
    m22 = Ia + Mt * (J02 * J02 + J12 * J12 + J22 * J22)
    fx, fy, fz = Mt * r[12], Mt * r[13], Mt * (r[14] - g)
    r1 = t1 + Mg * l * math.cos(q1) - (J00 * fx + J10 * fy + J20 * fz) - fv * d1
    r2 = t2 + Mg * l * math.cos(q2) - (J01 * fx + J11 * fy + J21 * fz) - fv * d2
    r3 = t3 + Mg * l * math.cos(q3) - (J02 * fx + J12 * fy + J22 * fz) - fv * d3
    _, n00, n01, n02, n10, n11, n12, n20, n21, n22 = _inverse3(m00, m01, m02, m01, m11, m12, m02, m12, m22)
    return (n00 * r1 + n01 * r2 + n02 * r3, n10 * r1 + n11 * r2 + n12 * r3,
            n20 * r1 + n21 * r2 + n22 * r3, OK)


@njit(inline="always")
def simplified_dynamics_point(p, q1, q2, q3, d1, d2, d3, t1, t2, t3):
    """Accelerations of the simplified model: diagonal ``I_a``, arm gravity, viscous friction.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    d1, d2, d3 : float
        Joint rates ``q̇``, rad/s.
    t1, t2, t3 : float
        Joint torques ``τ``, N·m.
    """
    Ia, Mg, fv, l = p[_P.I_A], p[_P.M_G], p[_P.F_V], p[_P.L_ARM]
    return ((t1 + Mg * l * math.cos(q1) - fv * d1) / Ia, (t2 + Mg * l * math.cos(q2) - fv * d2) / Ia,
            (t3 + Mg * l * math.cos(q3) - fv * d3) / Ia, OK)


@kernel
def configuration_status_point(p, q1, q2, q3):
    """0 if ``q`` is a regular configuration of the knees-out working mode, else a status code.

    In the knees-out mode every ``b_i = u_iᵀv_i > 0``; a negative one means chain ``i`` went through
    a serial singularity into the knees-in mode, where the IGM no longer inverts the DGM.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2, c3, s3 = _cos_sin3(q1, q2, q3)
    x, y, z, st = _dgm_cs(p, c1, s1, c2, s2, c3, s3)
    if st != OK:
        return st
    st = kinematics_point(p, q1, q2, q3, 0.0, 0.0, 0.0)[15]
    if st != OK:
        return st
    if (_forearm(p, 0, c1, s1, x, y, z)[3] < 0.0 or _forearm(p, 1, c2, s2, x, y, z)[3] < 0.0
            or _forearm(p, 2, c3, s3, x, y, z)[3] < 0.0):
        return OTHER_MODE
    return OK


@kernel
def jacobian_inverse_point(p, q1, q2, q3):
    """``J⁻¹`` at one configuration, row-major, then the status (zeros unless OK), rad/m.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    """
    r = kinematics_point(p, q1, q2, q3, 0.0, 0.0, 0.0)
    if r[15] != OK:
        return (r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[15])
    n = _inverse3(r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])
    return (n[1], n[2], n[3], n[4], n[5], n[6], n[7], n[8], n[9], OK)


@njit(inline="always")
def joint_reference(p, X, Xd, Xdd, q, qd, qdd):
    """Joint reference of one sample: ``q = IGM(X)``, ``q̇ = J⁻¹Ẋ``, ``q̈ = J⁻¹(Ẍ − J̇q̇)``; returns
    ``(status, cond(J))``.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    X, Xd, Xdd : ndarray, shape (3,)
        Platform position (m), velocity (m/s) and acceleration (m/s²).
    q, qd, qdd : ndarray, shape (3,)
        Written: the joint angles (rad), rates (rad/s) and accelerations (rad/s²).
    """
    q1, q2, q3, st = igm_point(p, X[0], X[1], X[2])
    if st == OK:
        r = kinematics_point(p, q1, q2, q3, 0.0, 0.0, 0.0)
        st = r[15]
    if st != OK:
        return st, 0.0
    _, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inverse3(
        r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])
    d1 = i00 * Xd[0] + i01 * Xd[1] + i02 * Xd[2]
    d2 = i10 * Xd[0] + i11 * Xd[1] + i12 * Xd[2]
    d3 = i20 * Xd[0] + i21 * Xd[1] + i22 * Xd[2]
    a = kinematics_point(p, q1, q2, q3, d1, d2, d3)
    rx, ry, rz = Xdd[0] - a[12], Xdd[1] - a[13], Xdd[2] - a[14]
    q[0], q[1], q[2], qd[0], qd[1], qd[2] = q1, q2, q3, d1, d2, d3
    qdd[0] = i00 * rx + i01 * ry + i02 * rz
    qdd[1] = i10 * rx + i11 * ry + i12 * rz
    qdd[2] = i20 * rx + i21 * ry + i22 * rz
    return OK, condition_number_point(r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])


@njit(inline="always")
def arm_gravity(p, q, i):
    """Gravity column of the simplified regressor for joint ``i``: ``−l cos q_i`` (m).

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q : ndarray, shape (3,)
        Joint angles, rad.
    i : int
        Joint index, 0, 1 or 2.
    """
    return -p[_P.L_ARM] * math.cos(q[i])


@njit(inline="always")
def condition_number(p, q):
    """``(status, cond(J))`` at ``q``.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q : ndarray, shape (3,)
        Joint angles, rad.
    """
    r = kinematics_point(p, q[0], q[1], q[2], 0.0, 0.0, 0.0)
    if r[15] != OK:
        return r[15], math.inf
    return OK, condition_number_point(r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])


@njit(inline="always")
def configuration(p, q, X):
    """``(status, cond(J))`` at ``q`` and ``X = DGM(q)`` into ``X`` (what the supervisor checks).

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q : ndarray, shape (3,)
        Joint angles, rad.
    X : ndarray, shape (3,)
        Written: the platform position ``DGM(q)``, m.
    """
    st = configuration_status_point(p, q[0], q[1], q[2])
    X[0], X[1], X[2], _ = dgm_point(p, q[0], q[1], q[2])
    if st != OK:
        return st, math.inf
    return condition_number(p, q)


@njit(inline="always")
def inverse_dynamics_point(p, q1, q2, q3, d1, d2, d3, a1, a2, a3):
    """Full-model torques that give ``q̈ = (a1, a2, a3)`` at ``(q, q̇)``: ``(τ1, τ2, τ3, status)``, N·m.

    ``τ = I_a q̈ + f_v q̇ − M_g l cos q + M_tot Jᵀ(J q̈ + J̇ q̇ − g_vec)``, the model of
    :func:`forward_dynamics_point` solved for the torque (zeros unless the configuration is regular).

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    d1, d2, d3 : float
        Joint rates ``q̇``, rad/s.
    a1, a2, a3 : float
        Joint accelerations ``q̈``, rad/s².
    """
    r = kinematics_point(p, q1, q2, q3, d1, d2, d3)
    if r[15] != OK:
        return 0.0, 0.0, 0.0, r[15]
    J00, J01, J02, J10, J11, J12, J20, J21, J22 = r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11]
    Ia, Mt, Mg, fv, g, l = p[_P.I_A], p[_P.M_TOT], p[_P.M_G], p[_P.F_V], p[_P.G], p[_P.L_ARM]
    ax = J00 * a1 + J01 * a2 + J02 * a3 + r[12]
    ay = J10 * a1 + J11 * a2 + J12 * a3 + r[13]
    az = J20 * a1 + J21 * a2 + J22 * a3 + r[14] - g
    t1 = Ia * a1 + fv * d1 - Mg * l * math.cos(q1) + Mt * (J00 * ax + J10 * ay + J20 * az)
    t2 = Ia * a2 + fv * d2 - Mg * l * math.cos(q2) + Mt * (J01 * ax + J11 * ay + J21 * az)
    t3 = Ia * a3 + fv * d3 - Mg * l * math.cos(q3) + Mt * (J02 * ax + J12 * ay + J22 * az)
    return t1, t2, t3, OK
