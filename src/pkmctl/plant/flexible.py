"""The flexible plant: a compliant transmission between each motor rotor and its arm (section 7).

State ``x = [q, q̇, θ_m, θ̇_m]``: arm-side joint angles and rates first (as on the rigid plant), then
the motor-side ones. Per chain, a torsional spring ``k`` and damper ``c`` between rotor and arm::

    I_mot θ̈_m = τ − τ_s − f_v θ̇_m,                 τ_s = k(θ_m − q) + c(θ̇_m − q̇)
    M_arm(q) q̈ = τ_s − h_arm(q, q̇)       (the robot's full model with I_mot = 0 and f_v = 0)

As ``k → ∞`` this is the rigid model (``θ_m = q``, inertias adding to ``I_a``). The encoder is on the
motor, as on the real robot, so the controller and observer see ``θ_m`` and keep believing the
robot rigid.

The spring is configured by the **first natural frequency** ``f_n`` (Hz) and **damping ratio**
``zeta`` of the free structure (no control) linearised at the workspace centre: with
``M = diag(I_mot·1, M_arm(q))`` and ``K = k [[1, −1], [−1, 1]] ⊗ 1`` the elastic frequencies solve
``K v = ω² M v`` and scale exactly as ``√k``, so ``k`` follows from one eigen solution; the damping
is stiffness-proportional, ``C = (c/k) K``, with ``c = 2ζk/ω_1`` so that the first mode has ratio
``ζ`` (gravity stiffness, ~1 N·m/rad against k ~ 10⁴, is neglected). The plant starts in static
equilibrium: the springs pre-loaded by gravity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from scipy.linalg import eigh

from pkmctl.compiler import kernel
from pkmctl.kernels import PLANT_CHECK, PLANT_DERIV, PLANT_SENSE
from pkmctl.plant.actuation import FIELDS as ACTUATION_FIELDS
from pkmctl.plant.actuation import ActuationPacked, actuation_block, effective_torque, lag_rates, lag_states
from pkmctl.plant.component import Plant
from pkmctl.plant.rigid import holding_torque
from pkmctl.robots import model

__all__ = [
    "ACTUATION_FIXED", "FlexiblePacked", "Transmission", "arm_side", "flexible_check", "flexible_deriv",
    "flexible_plant", "flexible_sense", "natural_frequencies"
]

ACTUATION_FIXED = int(ActuationPacked.PER_MOTOR)


class FlexiblePacked(IntEnum):
    """Layout of the flexible plant's own block, after the robot's and the actuation block.

    Parameters: ``[arm-side robot (R) | actuation block | I_mot, k, c, f_v | current-loop flag | R]``.
    """

    I_MOT = 0
    K = 1
    C = 2
    F_V = 3


_F = FlexiblePacked


@kernel(PLANT_DERIV)
def flexible_deriv(pp, x, tau, dx):
    """``ẋ`` of the two-inertia chains; arm side through the full dynamics under the spring torque.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters (the robot's, the actuation block, the transmission's).
    x : ndarray of float64
        The state ``[q, q̇, θ_m, θ̇_m]`` (rad, rad/s), then the current-loop torques (N·m) if any.
    tau : ndarray of float64, shape (n,)
        The commanded motor torques, N·m.
    dx : ndarray of float64
        Written with ``ẋ``.
    """
    n = tau.shape[0]
    end = pp.shape[0]
    a0 = int(pp[end - 1])
    f0 = a0 + ACTUATION_FIXED + ACTUATION_FIELDS * n
    lag = 4 * n if pp[end - 2] > 0.0 else -1
    k, c, fv, imot = pp[f0 + _F.K], pp[f0 + _F.C], pp[f0 + _F.F_V], pp[f0 + _F.I_MOT]
    for i in range(n):  # the spring torques, held in the rotor-acceleration slots meanwhile
        dx[3 * n + i] = k * (x[2 * n + i] - x[i]) + c * (x[3 * n + i] - x[n + i])
    model.forward_dynamics(pp, x, 0, dx, 3 * n, dx, n)
    o = effective_torque(pp, a0, x, tau, 3 * n, lag, n)  # on the rotor, at the rotor's rate
    for i in range(n):
        t = tau[i] if o < 0 else pp[o + i]
        dx[i] = x[n + i]
        dx[2 * n + i] = x[3 * n + i]
        dx[3 * n + i] = (t - dx[3 * n + i] - fv * x[3 * n + i]) / imot
    lag_rates(pp, a0, x, tau, lag, dx, n)


@kernel(PLANT_SENSE)
def flexible_sense(pp, x, y):
    """The encoders are on the motors: they see ``θ_m`` (and the oracle ``θ̇_m``).

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters (unused: the reading needs none).
    x : ndarray of float64
        The state ``[q, q̇, θ_m, θ̇_m, ...]``.
    y : ndarray of float64, shape (2n,)
        Written with ``[θ_m (rad), θ̇_m (rad/s)]``.
    """
    m = y.shape[0]
    for j in range(m):
        y[j] = x[m + j]


@kernel(PLANT_CHECK)
def flexible_check(pp, x):
    """Robot status of the arm-side configuration.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters.
    x : ndarray of float64
        The state; its first n entries are the arm-side joint angles, rad.
    """
    return model.configuration_status(pp, x)  # the arm-side q, the first n entries


@dataclass(frozen=True)
class Transmission:
    """A compliant motor–arm transmission, by its first natural frequency at the workspace centre.

    Parameters
    ----------
    f_n : float
        First elastic natural frequency of the free structure at the workspace centre, Hz.
    zeta : float
        Damping ratio of that mode.
    """

    f_n: float = 30.0
    zeta: float = 0.03

    def stiffness(self, robot) -> tuple[float, float]:
        """``(k, c)``: spring (N·m/rad) and damper (N·m·s/rad) giving ``f_n`` and ``zeta``.

        Parameters
        ----------
        robot
            The robot the springs drive (its natural frequency at the workspace centre, per unit ``k``).
        """
        q = robot.igm(robot.centre)
        w1 = natural_frequencies(robot, q, 1.0)[0] * 2 * math.pi  # ω at k = 1
        k = (2 * math.pi * self.f_n / w1) ** 2
        return k, 2 * self.zeta * k / (2 * math.pi * self.f_n)


def arm_side(robot):
    """The robot seen from its springs: no rotor inertia, no (rotor-side) friction.

    Parameters
    ----------
    robot
        The robot; a copy with ``I_mot = 0`` and ``f_v = 0`` is returned.
    """
    return robot.with_dynamics(I_mot=0.0, f_v=0.0)


def natural_frequencies(robot, q: np.ndarray, k: float) -> np.ndarray:
    """Elastic natural frequencies (Hz, ascending) of the free structure linearised at ``q``.

    Parameters
    ----------
    robot : Robot
        Geometry and masses (``I_mot`` on the rotor side, the arm-side inertia ``M_arm(q)`` beyond).
    q : ndarray, shape (n,)
        Arm-side configuration, rad.
    k : float
        Transmission stiffness, N·m/rad.
    """
    n = robot.n_joints
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = robot.dynamics.I_mot * np.eye(n)
    M[n:, n:] = arm_side(robot).inertia(np.asarray(q, dtype=float))
    K = k * np.block([[np.eye(n), -np.eye(n)], [-np.eye(n), np.eye(n)]])
    w2 = eigh(K, M, eigvals_only=True)
    return np.sqrt(np.clip(np.sort(w2)[n:], 0.0, None)) / (2 * math.pi)


def flexible_plant(robot, q0, config) -> Plant:
    """The flexible plant of ``robot`` at rest at arm angles ``q0`` rad, springs pre-loaded (rigid arms;
    :func:`pkmctl.plant.select.flexible_or_bending_plant` puts bending arms behind the transmission).

    Parameters
    ----------
    robot : Robot
        The true robot (payload included).
    q0 : ndarray, shape (n,)
        Initial arm-side joint angles, rad.
    config : PlantConfig
        The scenario's ``[plant]`` section: ``f_n`` (Hz) and ``zeta`` of the transmissions.
    """
    transmission = Transmission(config.f_n, config.zeta)
    k, c = transmission.stiffness(robot)
    dyn = robot.dynamics
    n = robot.n_joints
    block = np.zeros(len(FlexiblePacked))
    block[_F.I_MOT], block[_F.K], block[_F.C], block[_F.F_V] = dyn.I_mot, k, c, dyn.f_v
    arm = arm_side(robot).packed()
    lag = lag_states(config)
    params = np.concatenate([arm, actuation_block(config, n), block, [float(lag), float(arm.size)]])
    q0 = np.asarray(q0, dtype=float)
    hold = holding_torque(robot, q0)
    theta0 = q0 + hold / k  # arm static: k(θ_m − q) = −(gravity torque on the arm) = hold
    x0 = np.concatenate([q0, np.zeros(n), theta0, np.zeros(n)] + ([hold] if lag else []))
    names = (tuple(f"{s}{i + 1}" for s in ("q", "qdot", "theta_m", "theta_m_dot") for i in range(n))
             + tuple(f"tau_a{i + 1}" for i in range(n) if lag))
    return Plant(f"flexible (f_n = {transmission.f_n:g} Hz, ζ = {transmission.zeta:g})", flexible_deriv,
                 flexible_sense, flexible_check, params, x0, names)
