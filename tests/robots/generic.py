"""The checks every robot passes, whatever its geometry: the facts the kernel contract promises.

Used by ``test_generic.py`` on the shipped robots and by ``docs/extending.md``'s robot (its test runs
them on the robot the doc defines).
"""

import numpy as np


def points(robot, k: int = 8, spread: float = 0.02, seed: int = 0) -> np.ndarray:
    """``k`` platform positions near the workspace centre, m."""
    rng = np.random.default_rng(seed)
    return robot.centre + spread * rng.standard_normal((k, len(robot.axes)))


def check_round_trip(robot) -> None:
    """DGM(IGM(X)) = X and IGM(DGM(q)) = q near the centre."""
    X = points(robot)
    q = robot.igm(X)
    np.testing.assert_allclose(robot.dgm(q), X, atol=1e-10)
    np.testing.assert_allclose(robot.igm(robot.dgm(q)), q, atol=1e-9)


def check_jacobian(robot) -> None:
    """J is the derivative of the DGM, J⁻¹ its inverse, and J̇q̇ the derivative of J along q̇ (central
    differences)."""
    h = 1e-6
    rng = np.random.default_rng(1)
    for q in robot.igm(points(robot, 4)):
        J = robot.jacobian(q)
        fd = np.column_stack([(robot.dgm(q + h * e) - robot.dgm(q - h * e)) / (2 * h)
                              for e in np.eye(robot.n_joints)])
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(robot.jacobian_inverse(q) @ J, np.eye(robot.n_joints), atol=1e-9)
        qd = rng.standard_normal(robot.n_joints)
        dJ = (robot.jacobian(q + h * qd) - robot.jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(robot.jdot_qdot(q, qd), dJ @ qd, rtol=1e-5, atol=1e-7)


def check_energy(robot) -> None:
    """The full model's power balance, dE/dt = q̇ᵀ(τ − f_v q̇), by a central difference along its motion,
    and the inverse dynamics inverting the forward dynamics."""
    h = 1e-6
    rng = np.random.default_rng(2)
    for q in robot.igm(points(robot, 4)):
        qd, tau = rng.standard_normal(robot.n_joints), rng.standard_normal(robot.n_joints)
        qdd = robot.forward_dynamics(q, qd, tau)
        dE = (robot.energy(q + h * qd + 0.5 * h * h * qdd, qd + h * qdd)
              - robot.energy(q - h * qd + 0.5 * h * h * qdd, qd - h * qdd)) / (2 * h)
        power = qd @ tau - robot.f_v * qd @ qd
        assert abs(dE - power) <= 1e-5 * (1.0 + abs(power)), (dE, power)
        np.testing.assert_allclose(robot.inverse_dynamics(q, qd, qdd)[0], tau, rtol=1e-9, atol=1e-9)
        W = robot.regressor(q, qd, qdd)[0]
        np.testing.assert_allclose(W @ robot.base_parameters(), tau, rtol=1e-9, atol=1e-9)


def check_all(robot) -> None:
    """Every generic check on ``robot``."""
    check_round_trip(robot)
    check_jacobian(robot)
    check_energy(robot)
