"""The linear-quadratic design helpers: zero-order hold, LQ regulator, steady-state Kalman gain and
linearisation."""

import numpy as np
import pytest

from pkmctl.control.linear_quadratic import kalman_gain, linearise, lq_gain, zero_order_hold
from pkmctl.errors import ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.loop import prepare
from pkmctl.observers.kalman import steady_state_gain
from pkmctl.plant.bending import bending_of, free_frequencies

T = 5e-4


def test_the_zero_order_hold_of_a_double_integrator_is_exact():
    Phi, Gam = zero_order_hold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), T)
    np.testing.assert_allclose(Phi, [[1.0, T], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Gam, [[T * T / 2], [T]], rtol=1e-12)


def test_the_kalman_gain_is_the_constant_acceleration_filter_s():
    F = np.array([[1, T, T * T / 2], [0, 1, T], [0, 0, 1]])
    psd, delta = 1e7, 2 * np.pi / 2**17 / 21
    Q = psd * np.array([[T**5 / 20, T**4 / 8, T**3 / 6], [T**4 / 8, T**3 / 3, T**2 / 2],
                        [T**3 / 6, T**2 / 2, T]])
    L = kalman_gain(F, np.array([[1.0, 0.0, 0.0]]), Q, np.array([[delta**2 / 12]]))
    np.testing.assert_allclose(L[:, 0], steady_state_gain(T, psd, delta), rtol=1e-8)


def test_the_lq_gain_satisfies_the_riccati_equation_and_stabilises():
    Phi, Gam = zero_order_hold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), T)
    Q, R = np.diag([1e6, 1.0]), np.array([[1e-2]])
    K = lq_gain(Phi, Gam, Q, R)
    assert np.max(np.abs(np.linalg.eigvals(Phi - Gam @ K))) < 1.0
    # the cost of the closed loop, Σ (A − BK)ᵀ…, solves the Lyapunov equation of the optimum: P from K
    Acl = Phi - Gam @ K
    P = np.linalg.solve(np.eye(4) - np.kron(Acl.T, Acl.T), (Q + K.T @ R @ K).ravel()).reshape(2, 2)
    np.testing.assert_allclose(K, np.linalg.solve(R + Gam.T @ P @ Gam, Gam.T @ P @ Phi), rtol=1e-6)


def test_an_unstabilisable_plant_is_refused_with_the_design_named():
    Phi = np.diag([1.01, 0.5])  # the unstable mode is not reached by the input
    with pytest.raises(ScenarioError, match="my design"):
        lq_gain(Phi, np.array([[0.0], [1.0]]), np.eye(2), np.eye(1), "my design")


def test_the_linearised_bending_plant_rings_at_its_free_frequencies():
    sc = paper_scenario("table4_dm", ["plant.bending_hz=40", "plant.substeps=4"])
    p = prepare(sc)
    plant, robot = p.plant, p.robot
    q0 = p.reference.q[0]
    tau = robot.inverse_dynamics(q0[None], np.zeros((1, 2)), np.zeros((1, 2)))[0]
    A, B = linearise(plant.deriv, plant.params, plant.state0, tau)
    rates = np.abs(np.linalg.eigvals(A).imag) / (2 * np.pi)
    expected = free_frequencies(robot.with_payload(sc.plant.payload), q0, bending_of(sc.plant))
    for f in expected:
        assert np.min(np.abs(rates - f)) < 0.01 * f
    # the torque enters the joints' accelerations only
    assert np.all(B[:2] == 0.0) and np.all(np.abs(B[2:4]) > 0.0)
