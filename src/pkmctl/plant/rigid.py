"""The rigid plant: state ``x = [q, q̇]`` obeying the robot's full model (Par2: the paper's (2)).

The plant's parameter vector starts with the robot's packed vector
(:meth:`pkmctl.robots.base.Robot.packed`), so the plant is the robot's truth: payload and parameter
changes enter here, never in the controller. The dynamics come from :mod:`pkmctl.robots.model`,
inlined: one compiled plant (:func:`rigid_deriv`) serves every robot. The drives' imperfections
(:mod:`pkmctl.plant.actuation`) follow; with a current loop the state carries ``τ_a`` after ``q̇``.

With ideal drives (the paper's runs) the derivative is :func:`ideal_rigid_deriv`, specialised to the
robot: its forward dynamics called directly, without the branch on the robot's code and without the
actuation block. It computes the same numbers (the runs are bit-identical) in about a quarter less
time, and the derivative is evaluated four times per RK4 step.

Parameters: ``[robot (R) | actuation block | current-loop flag | R]``.
"""

from __future__ import annotations

import functools

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.kernels import PLANT_CHECK, PLANT_DERIV, PLANT_SENSE
from pkmctl.plant.actuation import ActuationPacked, actuation_block, effective_torque, lag_rates, lag_states
from pkmctl.plant.component import Plant
from pkmctl.robots import model

__all__ = ["holding_torque", "ideal_rigid_deriv", "rigid_check", "rigid_deriv", "rigid_plant", "rigid_sense"]


@kernel(PLANT_DERIV)
def rigid_deriv(pp, x, tau, dx):
    """``ẋ = [q̇, q̈ (, τ̇_a)]`` with ``q̈`` from the robot's full forward dynamics.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters (the robot's, then the actuation block).
    x : ndarray of float64
        The state ``[q, q̇]`` (rad, rad/s), then the current-loop torques ``τ_a`` (N·m) if any.
    tau : ndarray of float64, shape (n,)
        The commanded joint torques, N·m.
    dx : ndarray of float64
        Written with ``ẋ``.
    """
    n = tau.shape[0]
    end = pp.shape[0]
    a0 = int(pp[end - 1])
    lag = 2 * n if pp[end - 2] > 0.0 else -1
    o = effective_torque(pp, a0, x, tau, n, lag, n)
    if o < 0:
        model.forward_dynamics(pp, x, 0, tau, 0, dx, n)
    else:
        model.forward_dynamics(pp, x, 0, pp, o, dx, n)
    for i in range(n):
        dx[i] = x[n + i]
    lag_rates(pp, a0, x, tau, lag, dx, n)


@functools.cache
def ideal_rigid_deriv(code: int):
    """:func:`rigid_deriv` with ideal drives for the robot of ``code``, compiled once per robot.

    Parameters
    ----------
    code : int
        The robot's code (entry 0 of its packed vector), a key of :data:`pkmctl.robots.model.KERNELS`.

    Returns
    -------
    numba dispatcher
        ``ẋ = [q̇, q̈]`` (``PLANT_DERIV``), ``q̈`` from that robot's full forward dynamics.
    """
    robot = model.KERNELS[code]  # a closure variable: a constant of the compiled code, and of its cache key

    @kernel(PLANT_DERIV)
    def ideal_deriv(pp, x, tau, dx):
        n = tau.shape[0]
        robot.forward_dynamics(pp, x, 0, tau, 0, dx, n)
        for i in range(n):
            dx[i] = x[n + i]

    return ideal_deriv


@kernel(PLANT_SENSE)
def rigid_sense(pp, x, y):
    """The encoders see the joint angles directly (rigid transmission).

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters (unused: the reading needs none).
    x : ndarray of float64
        The state ``[q, q̇, ...]``.
    y : ndarray of float64, shape (2n,)
        Written with ``[q (rad), q̇ (rad/s)]``.
    """
    for j in range(y.shape[0]):
        y[j] = x[j]


@kernel(PLANT_CHECK)
def rigid_check(pp, x):
    """Robot status of the configuration (0 when regular and in the working mode).

    Parameters
    ----------
    pp : ndarray of float64
        The plant's packed parameters.
    x : ndarray of float64
        The state; its first n entries are the joint angles, rad.
    """
    return model.configuration_status(pp, x)  # reads the arm-side q, the first n entries


def holding_torque(robot, q0: np.ndarray) -> np.ndarray:
    """The joint torques that hold ``robot`` at rest at ``q0`` (against gravity), N·m.

    Parameters
    ----------
    robot
        The robot (its inverse dynamics).
    q0 : ndarray, shape (n,)
        The joint angles, rad.
    """
    n = robot.n_joints
    return robot.inverse_dynamics(np.asarray(q0, dtype=float)[None], np.zeros((1, n)), np.zeros((1, n)))[0]


def rigid_plant(robot, q0, config=None) -> Plant:
    """The rigid plant of ``robot`` starting at rest at joint angles ``q0`` rad.

    Parameters
    ----------
    robot : Robot
        The true robot (payload included).
    q0 : ndarray, shape (n,)
        Initial joint angles, rad.
    config : PlantConfig, optional
        The scenario's ``[plant]`` section (its drive imperfections; ideal drives without it).
    """
    n = robot.n_joints
    lag = lag_states(config)
    packed = robot.packed()
    params = np.concatenate([packed, actuation_block(config, n), [float(lag), float(packed.size)]])
    x0 = np.concatenate([np.asarray(q0, dtype=float), np.zeros(n)]
                        + ([holding_torque(robot, q0)] if lag else []))
    names = (tuple(f"q{i + 1}" for i in range(n)) + tuple(f"qdot{i + 1}" for i in range(n))
             + tuple(f"tau_a{i + 1}" for i in range(n) if lag))
    code = int(packed[0])
    ideal = params[packed.size + ActuationPacked.IDEAL] > 0.0 and code in model.KERNELS
    deriv = ideal_rigid_deriv(code) if ideal else rigid_deriv
    return Plant("rigid", deriv, rigid_sense, rigid_check, params, x0, names)
