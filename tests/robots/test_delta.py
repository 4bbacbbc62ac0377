"""Delta kinematics and dynamics against finite differences, an independent Lagrangian and energy."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

from pkmctl.errors import KinematicsError
from pkmctl.robots import delta as dm
from pkmctl.robots import model
from pkmctl.robots.adapters import delta as dk
from pkmctl.robots.delta import Delta, DeltaDynamics, DeltaGeometry

ROBOT = Delta()
GEO = ROBOT.geometry
workspace = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.5, 0.8)).map(np.array)
rates = st.tuples(*[st.floats(-15, 15)] * 3).map(np.array)


def _elbow(q, i):
    e = GEO.radial(i)
    return GEO.R * e + GEO.l * (math.cos(q[i]) * e + np.array([0.0, 0.0, math.sin(q[i])]))


def test_centre_is_symmetric_and_well_conditioned():
    q = ROBOT.igm(ROBOT.centre)
    np.testing.assert_allclose(q, q[0], atol=1e-14)  # three-fold symmetry
    J = ROBOT.jacobian(q)
    # J Jᵀ is diagonal with equal horizontal entries at the centre (symmetry about the z axis)
    JJ = J @ J.T
    np.testing.assert_allclose(JJ - np.diag(np.diag(JJ)), 0.0, atol=1e-14)
    assert JJ[0, 0] == pytest.approx(JJ[1, 1], rel=1e-12)
    assert ROBOT.condition_number(q) == pytest.approx(1.766, abs=1e-3)


@settings(max_examples=200, deadline=None)
@given(workspace)
def test_dgm_inverts_igm(X):
    np.testing.assert_allclose(ROBOT.dgm(ROBOT.igm(X)), X, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-0.4, 0.7)] * 3).map(np.array))
def test_igm_inverts_dgm_in_the_working_mode(q):
    assume(dm.configuration_status_point(ROBOT.packed(), *q) == dm.OK)
    np.testing.assert_allclose(ROBOT.igm(ROBOT.dgm(q)), q, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(workspace)
def test_closure_constraint_holds(X):
    q = ROBOT.igm(X)
    for i in range(3):
        B = X + GEO.r * GEO.radial(i)
        assert np.linalg.norm(B - _elbow(q, i)) == pytest.approx(GEO.L, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(workspace)
def test_jacobian_matches_finite_differences_of_dgm(X):
    q = ROBOT.igm(X)
    h = 1e-6
    fd = np.column_stack([(ROBOT.dgm(q + h * e) - ROBOT.dgm(q - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(ROBOT.jacobian(q), fd, atol=1e-8)
    np.testing.assert_allclose(ROBOT.jacobian_inverse(q) @ ROBOT.jacobian(q), np.eye(3), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(workspace, st.tuples(*[st.floats(-20, 20)] * 3).map(np.array))
def test_jdot_qdot_matches_finite_differences(X, qdot):
    q = ROBOT.igm(X)
    h = 1e-6
    # d/dt (J(q(t)) q̇) at constant q̇ along q(t) = q + t q̇
    fd = (ROBOT.jacobian(q + h * qdot) @ qdot - ROBOT.jacobian(q - h * qdot) @ qdot) / (2 * h)
    np.testing.assert_allclose(ROBOT.jdot_qdot(q, qdot), fd, rtol=1e-6, atol=1e-6)


def _lagrangian_acceleration(robot, q, qdot, tau):
    """q̈ from Lagrange's equations with T, V differentiated numerically (independent of the model)."""
    I_a, M_tot, M_g, g, l = robot.I_a, robot.M_tot, robot.M_g, robot.dynamics.g, robot.geometry.l

    def T(q, qd):
        Xd = robot.jacobian(q) @ qd  # Ẋ from the DGM's Jacobian, itself checked by FD above
        return 0.5 * I_a * qd @ qd + 0.5 * M_tot * Xd @ Xd

    def V(q):
        return -M_g * l * np.sum(np.sin(q)) - M_tot * g * robot.dgm(q)[2]

    h, hv = 1e-5, 1.0  # T is quadratic in q̇: differences in q̇ are exact for any step hv
    E = np.eye(3)
    M = np.array([[(T(q, qdot + hv * (E[i] + E[j])) - T(q, qdot + hv * E[i])
                    - T(q, qdot + hv * E[j]) + T(q, qdot)) / hv**2 for j in range(3)]
                  for i in range(3)])

    def dT_dqdot(q):
        return np.array([(T(q, qdot + hv * e) - T(q, qdot - hv * e)) / (2 * hv) for e in E])

    d_dt = (dT_dqdot(q + h * qdot) - dT_dqdot(q - h * qdot)) / (2 * h)
    dT_dq = np.array([(T(q + h * e, qdot) - T(q - h * e, qdot)) / (2 * h) for e in E])
    dV_dq = np.array([(V(q + h * e) - V(q - h * e)) / (2 * h) for e in E])
    rhs = tau - robot.dynamics.f_v * qdot - d_dt + dT_dq - dV_dq
    return np.linalg.solve(M, rhs)


@pytest.mark.parametrize("X, qdot, tau", [
    ([0.0, 0.0, 0.625], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([0.1, -0.05, 0.7], [5.0, -3.0, 2.0], [20.0, -40.0, 10.0]),
    ([-0.2, 0.15, 0.55], [-12.0, 8.0, 4.0], [-100.0, 60.0, 30.0]),
])
def test_full_dynamics_match_independent_lagrangian(X, qdot, tau):
    q = ROBOT.igm(np.array(X))
    expected = _lagrangian_acceleration(ROBOT, q, np.array(qdot), np.array(tau))
    np.testing.assert_allclose(ROBOT.forward_dynamics(q, qdot, tau), expected, rtol=2e-5, atol=2e-4)


def _free_motion(robot, q0, qdot0, t_end):
    from scipy.integrate import solve_ivp

    def f(t, x):
        return np.concatenate([x[3:], robot.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    return solve_ivp(f, (0, t_end), np.concatenate([q0, qdot0]), rtol=1e-11, atol=1e-12, dense_output=True)


def test_energy_is_conserved_without_friction_or_torque():
    robot = ROBOT.with_dynamics(f_v=0.0)
    q0 = robot.igm([0.05, -0.03, 0.65])
    sol = _free_motion(robot, q0, np.array([3.0, -2.0, 1.0]), 0.15)
    E = [robot.energy(x[:3], x[3:]) for x in sol.sol(np.linspace(0, 0.15, 30)).T]
    assert np.linalg.norm(sol.y[:3, -1] - q0) > 0.05  # it moved: the test is not vacuous
    assert np.ptp(E) < 1e-7 * max(1.0, abs(E[0]))


def test_friction_dissipates_energy():
    q0 = ROBOT.igm([0.05, -0.03, 0.65])
    qdot0 = np.array([3.0, -2.0, 1.0])
    sol = _free_motion(ROBOT, q0, qdot0, 0.05)
    assert ROBOT.energy(sol.y[:3, -1], sol.y[3:, -1]) < ROBOT.energy(q0, qdot0) - 1e-3


def test_inertia_is_symmetric_positive_definite():
    M = ROBOT.inertia(ROBOT.igm([0.1, 0.2, 0.7]))
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(M) > ROBOT.I_a - 1e-12)


@settings(max_examples=50, deadline=None)
@given(workspace, rates, st.tuples(*[st.floats(-400, 400)] * 3).map(np.array))
def test_inverse_dynamics_inverts_forward_dynamics(X, qdot, qddot):
    q = ROBOT.igm(X)
    tau = ROBOT.inverse_dynamics(q[None], qdot[None], qddot[None])[0]
    np.testing.assert_allclose(ROBOT.forward_dynamics(q, qdot, tau), qddot, atol=1e-9 * 400)


@settings(max_examples=50, deadline=None)
@given(workspace, rates, st.tuples(*[st.floats(-500, 500)] * 3).map(np.array))
def test_regressor_times_base_parameters_is_the_model(X, qdot, qddot):
    robot = ROBOT.with_payload(1.3).with_dynamics(f_v=0.6)
    q = robot.igm(X)
    W = robot.regressor(q, qdot, qddot)
    # the model's torque, computed from its forward dynamics
    tau = _torque_from_forward_dynamics(robot, q, qdot, qddot)
    np.testing.assert_allclose(W[0] @ robot.base_parameters(), tau, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(robot.inverse_dynamics(q, qdot, qddot)[0], tau, rtol=1e-9, atol=1e-8)


def _torque_from_forward_dynamics(robot, q, qdot, qddot):
    """τ = M q̈ + (τ that gives q̈ = 0), both from forward_dynamics (it is affine in τ)."""
    free = robot.forward_dynamics(q, qdot, np.zeros(3))
    M = np.column_stack([robot.forward_dynamics(q, qdot, e) - free for e in np.eye(3)])
    return np.linalg.solve(M, qddot - free)


def test_simplified_model_is_the_full_one_without_platform_mass():
    robot = ROBOT.with_dynamics(M_platform=0.0, elbow_fraction=1.0)
    assert robot.M_tot == 0.0
    q, qd, tau = robot.igm([0.1, 0.0, 0.7]), np.array([2.0, -1.0, 3.0]), np.array([5.0, -7.0, 1.0])
    p = robot.packed()
    simplified = dm.simplified_dynamics_point(p, *q, *qd, *tau)[:3]
    np.testing.assert_allclose(simplified, robot.forward_dynamics(q, qd, tau), rtol=1e-12)
    I_a, f_v, M_g = robot.nominal_parameters()[[0, 3, 4]]
    np.testing.assert_allclose(simplified, (tau - f_v * qd + M_g * GEO.l * np.cos(q)) / I_a, rtol=1e-12)


def test_forearm_mass_split_enters_arm_inertia_gravity_and_platform_mass():
    dyn = DeltaDynamics(M_forearm=0.3, elbow_fraction=0.5, M_platform=0.4, M_arm=0.6, arm_com=0.15,
                        I_arm_body=0.02, I_mot=0.1)
    robot = Delta(dynamics=dyn)
    l = GEO.l
    assert robot.M_tot == pytest.approx(0.4 + 3 * 0.5 * 0.3)
    assert robot.I_a == pytest.approx(0.1 + 0.02 + 0.5 * 0.3 * l * l)
    assert robot.M_g == pytest.approx(dyn.g * (0.6 * 0.15 + 0.5 * 0.3 * l) / l)
    assert DeltaDynamics().elbow_fraction == pytest.approx(2 / 3)


@pytest.mark.parametrize("X", [[0.0, 0.0, 2.0], [0.0, 0.0, 0.05], [1.5, 0.0, 0.6], [0.0, 0.0, -0.6]])
def test_unreachable_point_raises_naming_it(X):
    with pytest.raises(KinematicsError, match=r"X = \(.*\) m is outside the reachable workspace"):
        ROBOT.igm(X)


def test_serial_singularity_raises_not_nan():
    # chain 1 folded: X at distance L − l from its equivalent pivot in its plane (arccos argument −1)
    rho, theta = GEO.L - GEO.l + 1e-13, 1.2
    X = np.array([GEO.R - GEO.r + rho * math.cos(theta), 0.0, rho * math.sin(theta)])
    with pytest.raises(KinematicsError, match="serial singularity"):
        ROBOT.igm(X)
    Q = np.zeros((1, 3))
    assert dk.igm_batch(ROBOT.packed(), X[None], Q)[0] == dm.SERIAL_SINGULAR
    assert np.all(np.isfinite(Q))


def test_parallel_singularity_raises_not_nan():
    # symmetric arms with the forearm spheres' centres on a circle of radius L: the forearms are
    # horizontal and coplanar, det A = 0; slightly higher arms put the centres beyond reach
    robot = Delta(DeltaGeometry(R=0.5, r=0.05, l=0.4, L=0.6, z0=0.4))
    q_star = math.acos((0.6 - 0.45) / 0.4)
    for q in (q_star, q_star - 1e-3):
        with pytest.raises(KinematicsError, match="parallel singularity"):
            robot.dgm([q, q, q])
        r = dm.kinematics_point(robot.packed(), q, q, q, 1.0, 1.0, 1.0)
        assert r[15] == dm.PARALLEL_SINGULAR and np.all(np.isfinite(r[:15]))
    q = q_star + 1e-5  # just inside: regular but badly conditioned
    assert 100 < robot.condition_number([q, q, q]) < np.inf


def test_knees_in_configuration_is_detected():
    X = np.array([0.05, 0.1, 0.7])
    q = ROBOT.igm(X)
    a = X @ GEO.radial(0) - (GEO.R - GEO.r)
    theta0 = math.atan2(X[2], a)
    q_in = q.copy()
    q_in[0] = 2 * theta0 - q[0]  # the other root of chain 1's circle–sphere intersection
    assert np.linalg.norm(X + GEO.r * GEO.radial(0) - _elbow(q_in, 0)) == pytest.approx(GEO.L, abs=1e-12)
    p = ROBOT.packed()
    assert dm.configuration_status_point(p, *q) == dm.OK
    assert dm.configuration_status_point(p, *q_in) == dm.OTHER_MODE


def test_batch_error_names_the_first_bad_point():
    X = np.array([[0.0, 0.0, 0.6], [0.0, 0.1, 0.7], [0.0, 0.0, 5.0]])
    with pytest.raises(KinematicsError) as err:
        ROBOT.igm(X)
    assert err.value.index == 2
    assert "(0, 0, 5)" in str(err.value)


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="l must be a positive"):
        DeltaGeometry(l=-1.0)
    with pytest.raises(ValueError, match="longer than arm"):
        DeltaGeometry(l=1.0, L=0.5)
    with pytest.raises(ValueError, match="smaller than base radius"):
        DeltaGeometry(R=0.1, r=0.2)
    with pytest.raises(ValueError, match="elbow_fraction"):
        DeltaDynamics(elbow_fraction=1.5)
    with pytest.raises(ValueError, match="M_platform"):
        ROBOT.with_dynamics(M_platform=float("nan"))
    assert ROBOT.with_payload(1.5).dynamics.M_platform == pytest.approx(1.9)
    assert ROBOT.with_payload(1.5).M_tot - ROBOT.M_tot == pytest.approx(1.5)


def test_delta_implements_the_robot_protocol():
    from pkmctl.robots.base import Robot

    assert isinstance(ROBOT, Robot)
    p = ROBOT.packed()
    assert p[0] == ROBOT.code == 3 and p[dm.DeltaPacked.CODE] == 3
    assert ROBOT.axes == ("x", "y", "z") and ROBOT.vertical_axis == 2 and ROBOT.n_joints == 3
    assert ROBOT.regressor_names()[-2:] == ("M_g", "M_tot")
    np.testing.assert_allclose(ROBOT.nominal_parameters(), [ROBOT.I_a] * 3 + [ROBOT.dynamics.f_v, ROBOT.M_g])
    assert "serial singularity" in ROBOT.status_text(dm.SERIAL_SINGULAR)


def test_sketch_closes_each_chain_on_the_platform():
    q = ROBOT.igm([0.1, -0.05, 0.7])
    lines = ROBOT.sketch(q)
    assert len(lines) == 5 and all(line.shape[1] == 3 for line in lines)
    for chain in lines[1:4]:
        assert np.linalg.norm(chain[1] - chain[0]) == pytest.approx(GEO.l)
        assert np.linalg.norm(chain[2] - chain[1]) == pytest.approx(GEO.L)
    np.testing.assert_allclose(lines[-1][:3].mean(axis=0), [0.1, -0.05, 0.7], atol=1e-12)


# -- compiled kernels -----------------------------------------------------------------------------


@njit
def _call_kernels(p, X, qd, tau):
    q = np.empty(3)
    st_igm = dk.igm(p, X, q)
    Xb = np.empty(3)
    st_dgm = dk.dgm(p, q, Xb)
    J = np.empty((3, 3))
    Xk = np.empty(3)
    jdqd = np.empty(3)
    st_kin = dk.kinematics(p, q, qd, Xk, J, jdqd)
    qdd = np.empty(3)
    s = np.concatenate((q, qd))
    st_fd = dk.forward_dynamics(p, s, 0, tau, 0, qdd, 0)
    qdd_s = np.empty(3)
    st_sd = dk.simplified_dynamics(p, s, 0, tau, 0, qdd_s, 0)
    status = np.array([st_igm, st_dgm, st_kin, st_fd, st_sd, dk.configuration_status(p, q)])
    grav = np.array([dm.arm_gravity(p, q, 0), dm.arm_gravity(p, q, 1), dm.arm_gravity(p, q, 2)])
    return q, Xb, Xk, J, jdqd, qdd, qdd_s, status, grav


@settings(max_examples=30, deadline=None)
@given(workspace, rates, st.tuples(*[st.floats(-50, 50)] * 3).map(np.array))
def test_inline_kernels_agree_with_the_numpy_methods(X, qd, tau):
    q, Xb, Xk, J, jdqd, qdd, qdd_s, status, grav = _call_kernels(ROBOT.packed(), X, qd, tau)
    assert np.all(status == dm.OK)
    np.testing.assert_array_equal(q, ROBOT.igm(X))
    np.testing.assert_array_equal(Xb, ROBOT.dgm(q))
    np.testing.assert_array_equal(Xk, Xb)
    np.testing.assert_array_equal(J, ROBOT.jacobian(q))
    np.testing.assert_array_equal(jdqd, ROBOT.jdot_qdot(q, qd))
    np.testing.assert_array_equal(qdd, ROBOT.forward_dynamics(q, qd, tau))
    I_a, f_v, M_g = ROBOT.nominal_parameters()[[0, 3, 4]]
    np.testing.assert_allclose(grav, -GEO.l * np.cos(q), rtol=1e-15)
    # τ_i = I_a q̈_i + f_v q̇_i + M_g·arm_gravity_i
    np.testing.assert_allclose(I_a * qdd_s + f_v * qd + M_g * grav, tau, rtol=1e-12, atol=1e-12)


def test_inline_kernels_return_a_status_not_nan_outside_the_workspace():
    q, Xb, Xk, J, jdqd, qdd, qdd_s, status, _ = _call_kernels(
        ROBOT.packed(), np.array([0.0, 0.0, 3.0]), np.zeros(3), np.zeros(3))
    assert status[0] == dm.UNREACHABLE
    assert np.all(np.isfinite(q))


@settings(max_examples=50, deadline=None)
@given(workspace, st.tuples(*[st.floats(-3, 3)] * 3).map(np.array),
       st.tuples(*[st.floats(-100, 100)] * 3).map(np.array))
def test_joint_reference_batch_matches_the_numpy_methods(X, Xd, Xdd):
    n = 1
    Q, Qd, Qdd, cond = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
    status = model.joint_reference_batch(ROBOT.packed(), X[None], Xd[None], Xdd[None], Q, Qd, Qdd, cond)
    assert status[0] == dm.OK
    q = ROBOT.igm(X)
    Jinv = ROBOT.jacobian_inverse(q)
    np.testing.assert_allclose(Q[0], q, atol=1e-15)
    np.testing.assert_allclose(Qd[0], Jinv @ Xd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Qdd[0], Jinv @ (Xdd - ROBOT.jdot_qdot(q, Qd[0])), rtol=1e-10, atol=1e-9)
    assert cond[0] == pytest.approx(ROBOT.condition_number(q), rel=1e-9)


# -- workspace ------------------------------------------------------------------------------------


def _cycle(centre, azimuth, n=200):
    """The standard 25/305/25 mm pick-and-place path centred on ``centre``, along ``azimuth``."""
    e = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    low = centre + [0.0, 0.0, 0.0125]  # z down: the picks are 12.5 mm below the centre
    up = np.array([0.0, 0.0, -0.025])
    a, b = low - 0.1525 * e, low + 0.1525 * e
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.vstack([a + t * up, a + up + t * (b - a), b + up - t * up])


def test_standard_pick_and_place_cycle_is_well_conditioned_around_the_centre():
    worst = 0.0
    for azimuth in np.radians(np.arange(0, 180, 15)):
        path = _cycle(ROBOT.centre, azimuth)
        worst = max(worst, ROBOT.condition_number(ROBOT.igm(path)).max())
    assert worst < 3.0
    assert worst == pytest.approx(1.89, abs=0.01)  # measured


def test_working_disc_of_1130_mm_is_reachable_and_regular():
    azimuths = np.radians(np.arange(0, 360, 3))
    for z in (0.5, 0.625, 0.75):
        rim = np.column_stack([0.565 * np.cos(azimuths), 0.565 * np.sin(azimuths), np.full(azimuths.size, z)])
        assert ROBOT.condition_number(ROBOT.igm(rim)).max() < 5.0


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=9, max_size=9).map(lambda v: np.reshape(v, (3, 3))),
       st.sampled_from([None, (1.0, 1.0, 2.0), (3.0, 0.5, 0.5), (1.0, 1.0, 1.0)]))
def test_compiled_condition_number_matches_numpy(M, singular_values):
    if singular_values is not None:  # repeated singular values, as on the Delta's axis
        U, _, Vt = np.linalg.svd(M + 3 * np.eye(3))
        M = U @ np.diag(singular_values) @ Vt
    expected = np.linalg.cond(M)
    assume(expected < 100)
    assert dm.condition_number_point(*M.ravel()) == pytest.approx(expected, rel=1e-10)


def test_batch_dynamics_match_single_points_and_shapes_are_checked():
    Q = ROBOT.igm(np.array([[0.0, 0.0, 0.6], [0.1, -0.2, 0.7]]))
    Qd = np.array([[1.0, -2.0, 0.5], [0.0, 3.0, -1.0]])
    T = np.array([[10.0, 0.0, -5.0], [2.0, 2.0, 2.0]])
    batch = ROBOT.forward_dynamics(Q, Qd, T)
    for k in range(2):
        np.testing.assert_array_equal(batch[k], ROBOT.forward_dynamics(Q[k], Qd[k], T[k]))
    with pytest.raises(ValueError, match="same shape"):
        ROBOT.forward_dynamics(Q, Qd[0], T)
    with pytest.raises(ValueError, match="same shape"):
        ROBOT.inverse_dynamics(Q, Qd, T[:1])
