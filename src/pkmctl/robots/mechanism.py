"""A robot's mechanism: the bodies, joints and loop closures of its full rigid model, as data.

Each robot describes its own (:meth:`~pkmctl.robots.base.Robot.mechanism`): one :class:`ChainSpec`
per arm–forearm chain and a :class:`PlatformSpec`, at its workspace centre, in its own frame. What
uses it (the MuJoCo model, :func:`pkmctl.plant.mujoco.mjcf`) needs nothing else from the robot.

Masses follow the robots' model: each forearm of mass ``m_f`` is two point masses, ``ρ m_f`` lumped
with the arm at the elbow and ``(1 − ρ) m_f`` moving with the platform, which gives it the central
moment ``ρ(1 − ρ) m_f L²``; the arm is a body with the model's inertia about its pivot and its static
moment (:func:`equivalent_arm`); the platform carries the rest of ``M_tot`` (:func:`platform_split`).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ChainSpec", "Mechanism", "PlatformSpec", "equivalent_arm", "platform_split"]


@dataclass(frozen=True)
class ChainSpec:
    """One arm–forearm chain of an MJCF model, in the world frame at the model's pose.

    Parameters
    ----------
    pivot : tuple of float
        Actuated pivot ``P_i``, m.
    axis : tuple of float
        Unit vector of the actuated hinge: the positive joint rotation is about it.
    q0 : float
        Joint angle at the model's pose, rad (the hinge's ``ref``).
    elbow : tuple of float
        Elbow ``A_i`` at the model's pose, m.
    arm_mass : float
        Mass of the arm body, kg.
    arm_com : tuple of float
        Its centre of mass at the model's pose, m.
    arm_inertia : float
        Its central inertia (isotropic), kg·m².
    forearm_axes : tuple of tuple of float
        Unit axes of the elbow joints in order (one hinge, or two for a universal joint; each later
        axis turns with the earlier ones).
    attachment : tuple of float
        The forearm's end ``B_i`` at the model's pose, on the platform, m.
    end_mass : float
        The particle at the forearm's end, kg.
    I_mot : float
        Rotor inertia seen at the joint (the hinge's armature), kg·m².
    f_v : float
        Viscous friction of the joint (the hinge's damping), N·m·s/rad.
    """

    pivot: tuple
    axis: tuple
    q0: float
    elbow: tuple
    arm_mass: float
    arm_com: tuple
    arm_inertia: float
    forearm_axes: tuple
    attachment: tuple
    end_mass: float
    I_mot: float
    f_v: float


@dataclass(frozen=True)
class PlatformSpec:
    """The translating platform of an MJCF model.

    Parameters
    ----------
    position : tuple of float
        Its reference point at the model's pose (the robot's ``X``, in the world frame), m.
    axes : tuple of (str, tuple of float)
        The slide joints: the robot's task-axis names and their unit vectors, in the robot's order, so
        that slide ``j`` reads ``X_j``.
    mass : float
        Its mass, kg.
    """

    position: tuple
    axes: tuple
    mass: float


def equivalent_arm(I_arm: float, moment: float, mass: float) -> tuple[float, float, float]:
    """Mass, centre-of-mass distance and central inertia of an arm body on a fixed hinge.

    The body must have the inertia ``I_arm`` about the hinge and the static moment ``m c = moment``
    (its gravity torque is ``g·moment·cos q``). With the robot's mass the centre is at
    ``c = moment/mass``; if that makes ``m c² > I_arm`` (no body has those three values) the pair
    ``(m, c)`` is replaced by the one with the same moment and ``m c² = I_arm/2``.

    Parameters
    ----------
    I_arm : float
        Inertia about the hinge, kg·m².
    moment : float
        Static moment ``m c``, kg·m.
    mass : float
        The robot's arm mass (with the share of the forearm lumped at the elbow), kg.

    Returns
    -------
    tuple of float
        ``(m, c, I_c)``: kg, m, kg·m² (``I_c = I_arm − m c²``).

    Raises
    ------
    ValueError
        If a static moment comes with ``I_arm = 0`` (no body can have it).
    """
    if moment == 0.0:
        return (mass if mass > 0.0 else 1.0), 0.0, I_arm
    if I_arm <= 0.0:
        raise ValueError(f"an arm with static moment {moment:g} kg·m needs I_arm > 0 for MuJoCo")
    if mass > 0.0 and mass * (moment / mass) ** 2 <= I_arm:
        c = moment / mass
        return mass, c, I_arm - mass * c * c
    c = 0.5 * I_arm / moment
    m = moment / c
    return m, c, I_arm - m * c * c


def platform_split(M_tot: float, share: float, n: int) -> tuple[float, float]:
    """``(end_mass, platform_mass)``: each forearm end's particle and the platform body's mass, kg.

    The physical split (``share`` at each forearm end, the rest on the platform) unless either part is
    below 1 % of an even split; then ``M_tot`` is divided evenly between the platform and the ``n``
    forearm ends. Both are the same model while the closures hold.

    Parameters
    ----------
    M_tot : float
        Mass moving with the platform, kg.
    share : float
        The physical mass at each forearm end, kg.
    n : int
        The number of forearm ends (chains).

    Raises
    ------
    ValueError
        If ``M_tot`` is not positive (MuJoCo's platform needs a mass).
    """
    if not M_tot > 0.0:
        raise ValueError(f"the MuJoCo plant needs a positive platform mass M_tot, got {M_tot!r}")
    even = M_tot / (n + 1)
    platform = M_tot - n * share
    if share < 0.01 * even or platform < 0.01 * even:
        return even, even
    return share, platform


@dataclass(frozen=True)
class Mechanism:
    """A robot's full rigid model as bodies, joints and closures.

    Parameters
    ----------
    name : str
        The robot's kind (the model's name).
    chains : tuple of ChainSpec
        Its arm–forearm chains, in joint order.
    platform : PlatformSpec
        Its translating platform.
    gravity : tuple of float
        Gravity in the robot's frame, m/s².
    """

    name: str
    chains: tuple
    platform: PlatformSpec
    gravity: tuple
