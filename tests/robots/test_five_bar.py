"""Five-bar kinematics and dynamics against closed-form geometry, finite differences, an independent
Lagrangian, energy conservation, and the compiled kernels against the NumPy methods."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit
from scipy.integrate import solve_ivp

from pkmctl.errors import KinematicsError
from pkmctl.robots import five_bar as fb
from pkmctl.robots import five_bar_maps as maps
from pkmctl.robots import model
from pkmctl.robots.adapters import five_bar as fk
from pkmctl.robots.base import Robot
from pkmctl.robots.five_bar import (
    ASSEMBLY_MODES,
    WORKING_MODES,
    FiveBar,
    FiveBarDynamics,
    FiveBarGeometry,
    FiveBarPacked,
)

ROBOT = FiveBar()
VERTICAL = FiveBar(dynamics=FiveBarDynamics(plane="vertical"))
GEO = ROBOT.geometry
MODES = [(w, a) for w in WORKING_MODES for a in ASSEMBLY_MODES]
ROBOTS = {(w, a): FiveBar(working_mode=w, assembly_mode=a) for w, a in MODES}
points = st.tuples(st.floats(-0.45, 0.45), st.floats(-0.45, 0.45)).map(np.array)
turn = st.floats(-math.pi / 2, 1.5 * math.pi)
angles = st.tuples(turn, turn).map(np.array)
rates = st.tuples(st.floats(-20, 20), st.floats(-20, 20)).map(np.array)


def _well_conditioned(robot, X, margin=0.02):
    """Whether X is reachable in the robot's working mode, with |det A|/L², |b_i|/(lL) > margin."""
    det, _, serial, status = fb.map_point(robot.packed(), X[0], X[1])
    return status in (fb.OK, fb.OTHER_ASSEMBLY_MODE) and abs(det) > margin and serial > margin


def _robot_holding(q):
    """The robot whose working and assembly modes contain q (assembly "+"), or None if q is singular."""
    try:
        return ROBOTS[(ROBOT.working_mode_of(q), "+")]
    except KinematicsError:
        return None


def _direct_igm(robot, X):
    """Closed-form IGM written independently of the module: (q, elbows, forearm vectors)."""
    geo = robot.geometry
    sigmas = [1.0 if c == "+" else -1.0 for c in robot.working_mode]
    q, elbows = [], []
    for px, sigma in zip(geo.pivots, sigmas, strict=True):
        r = X - np.array([px, 0.0])
        rho = np.linalg.norm(r)
        alpha = np.arccos(np.clip((rho**2 + geo.l**2 - geo.L**2) / (2 * geo.l * rho), -1, 1))
        q.append(np.arctan2(r[1], r[0]) + sigma * alpha)
        elbows.append(np.array([px, 0.0]) + geo.l * np.array([np.cos(q[-1]), np.sin(q[-1])]))
    return np.array(q), elbows, [X - a for a in elbows]


def _arm_cross_forearm(q, X):
    """b_i = a_i × u_i of configuration (q, X), from the geometry directly."""
    b = []
    for qi, px in zip(q, GEO.pivots, strict=True):
        a = GEO.l * np.array([np.cos(qi), np.sin(qi)])
        u = X - np.array([px, 0.0]) - a
        b.append(a[0] * u[1] - a[1] * u[0])
    return b


def _direct_det(robot, X):
    """det A / L² at the working mode's IGM of X, computed from the geometry directly."""
    _, _, (u1, u2) = _direct_igm(robot, X)
    return (u1[0] * u2[1] - u1[1] * u2[0]) / robot.geometry.L**2


# -- defaults and geometry -------------------------------------------------------------------------


def test_default_centre_is_isotropic_and_symmetric():
    assert ROBOT.centre == pytest.approx([0.0, 0.368])
    q = ROBOT.igm(ROBOT.centre)
    assert q[0] + q[1] == pytest.approx(math.pi, abs=1e-12)  # mirror symmetry of elbows out
    np.testing.assert_allclose(np.degrees(q), [116.589, 63.411], atol=1e-3)
    assert ROBOT.condition_number(q) == pytest.approx(1.0038, abs=1e-4)
    J = ROBOT.jacobian(q)
    np.testing.assert_allclose(J, [[-0.15411, -0.15411], [-0.15470, 0.15470]], atol=1e-5)


def test_default_parameters():
    assert GEO.l == GEO.L == 0.23 and GEO.d == 0.12
    d = ROBOT.dynamics
    assert d.I_arm == pytest.approx(d.M_arm * GEO.l**2 / 3 + d.M_forearm / 2 * GEO.l**2, rel=0.02)
    assert d.M_tot == pytest.approx(0.2) and d.M_g == 0.0 and d.g_plane == 0.0
    assert VERTICAL.dynamics.M_g == pytest.approx(9.81 * 0.15)
    np.testing.assert_allclose(ROBOT.nominal_parameters(), [0.0082, 0.0082, 0.02, 0.0])


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_has_a_regular_centre(mode):
    robot = ROBOTS[mode]
    q = robot.igm(robot.centre)
    assert robot.working_mode_of(q) == mode[0]
    assert robot.centre[1] > 0
    np.testing.assert_allclose(robot.dgm(q), robot.centre, atol=1e-13)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(MODES), points)
def test_closure_constraints_hold(mode, X):
    robot = ROBOTS[mode]
    assume(_well_conditioned(robot, X))
    assume(np.sign(fb.map_point(robot.packed(), X[0], X[1])[0]) == (1 if mode[1] == "+" else -1))
    q = robot.igm(X)
    for qi, px in zip(q, GEO.pivots, strict=True):
        elbow = np.array([px, 0.0]) + GEO.l * np.array([np.cos(qi), np.sin(qi)])
        assert np.linalg.norm(X - elbow) == pytest.approx(GEO.L, abs=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (q - _direct_igm(robot, X)[0]))), 0.0, atol=1e-12)


# -- round trips ------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(WORKING_MODES), points)
def test_dgm_inverts_igm_in_every_mode(working, X):
    """DGM∘IGM = identity, in exactly one assembly mode (the other is beyond the type-2 locus)."""
    plus, minus = ROBOTS[(working, "+")], ROBOTS[(working, "-")]
    assume(_well_conditioned(plus, X))
    results = []
    for robot in (plus, minus):
        try:
            results.append((robot, robot.igm(X)))
        except KinematicsError as err:
            assert "other assembly mode" in str(err)
    assert len(results) == 1
    robot, q = results[0]
    np.testing.assert_allclose(robot.dgm(q), X, atol=1e-12)
    assert np.all((q > -np.pi / 2) & (q <= 1.5 * np.pi))


@settings(max_examples=300, deadline=None)
@given(angles, st.sampled_from(ASSEMBLY_MODES))
def test_igm_inverts_dgm_in_every_mode(q, assembly):
    """IGM∘DGM = identity (mod 2π) in the working mode that q is in."""
    try:
        X = ROBOTS[("+-", assembly)].dgm(q)
        working = ROBOT.with_modes(assembly_mode=assembly).working_mode_of(q)
    except KinematicsError:
        assume(False)
    robot = ROBOTS[(working, assembly)]
    assume(_well_conditioned(robot, X))
    back = robot.igm(X)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back - q))), 0.0, atol=1e-12)


def test_round_trips_cover_all_four_working_modes():
    rng = np.random.default_rng(1)
    seen = set()
    for q in rng.uniform(-np.pi / 2, 1.5 * np.pi, (400, 2)):
        try:
            seen.add(ROBOT.working_mode_of(q))
        except KinematicsError:
            pass
    assert seen == set(WORKING_MODES)


# -- velocity and acceleration -------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(angles)
def test_jacobian_matches_finite_differences_of_dgm(q):
    robot = _robot_holding(q)
    assume(robot is not None and _well_conditioned(robot, robot.dgm(q), margin=0.05))
    h = 1e-6
    fd = np.column_stack([(robot.dgm(q + h * e) - robot.dgm(q - h * e)) / (2 * h) for e in np.eye(2)])
    J = robot.jacobian(q)
    np.testing.assert_allclose(J, fd, atol=1e-7 * max(1.0, np.abs(J).max()))
    np.testing.assert_allclose(robot.jacobian_inverse(q) @ J, np.eye(2), atol=1e-10)


@settings(max_examples=150, deadline=None)
@given(angles, rates)
def test_jdot_qdot_matches_finite_differences(q, qdot):
    robot = _robot_holding(q)
    assume(robot is not None and _well_conditioned(robot, robot.dgm(q), margin=0.05))
    h = 1e-6
    # d/dt (J(q(t)) q̇) at constant q̇ along q(t) = q + t q̇
    fd = (robot.jacobian(q + h * qdot) @ qdot - robot.jacobian(q - h * qdot) @ qdot) / (2 * h)
    exact = robot.jdot_qdot(q, qdot)
    np.testing.assert_allclose(exact, fd, rtol=1e-5, atol=1e-5 * max(1.0, np.abs(exact).max()))


# -- dynamics --------------------------------------------------------------------------------------


def _lagrangian_acceleration(robot, q, qdot, tau):
    """q̈ from Lagrange's equations with T, V differentiated numerically (independent of the model)."""
    dyn, l = robot.dynamics, robot.geometry.l
    g = dyn.g if dyn.plane == "vertical" else 0.0
    m_g = g * (dyn.M_arm + dyn.M_forearm) / 2
    m_tot = dyn.M_ee + dyn.M_forearm

    def T(q, qd):
        Xd = robot.jacobian(q) @ qd  # Ẋ from the DGM's Jacobian, checked against FD above
        return 0.5 * (dyn.I_mot + dyn.I_arm) * qd @ qd + 0.5 * m_tot * Xd @ Xd

    def V(q):
        return -m_g * l * np.sum(np.sin(q)) - m_tot * g * robot.dgm(q)[1]

    h, hv = 1e-5, 1.0  # T is quadratic in q̇: differences in q̇ are exact for any step hv
    E = np.eye(2)
    M = np.array([[(T(q, qdot + hv * (E[i] + E[j])) - T(q, qdot + hv * E[i])
                    - T(q, qdot + hv * E[j]) + T(q, qdot)) / hv**2 for j in range(2)] for i in range(2)])

    def dT_dqdot(q):
        return np.array([(T(q, qdot + hv * e) - T(q, qdot - hv * e)) / (2 * hv) for e in E])

    d_dt = (dT_dqdot(q + h * qdot) - dT_dqdot(q - h * qdot)) / (2 * h)
    dT_dq = np.array([(T(q + h * e, qdot) - T(q - h * e, qdot)) / (2 * h) for e in E])
    dV_dq = np.array([(V(q + h * e) - V(q - h * e)) / (2 * h) for e in E])
    return np.linalg.solve(M, tau - dyn.f_v * qdot - d_dt + dT_dq - dV_dq)


@pytest.mark.parametrize("plane", ["vertical", "horizontal"])
@pytest.mark.parametrize("mode, X, qdot, tau", [
    (("+-", "+"), [0.0, 0.368], [0.0, 0.0], [0.0, 0.0]),
    (("+-", "+"), [0.1, 0.3], [5.0, -3.0], [2.0, -4.0]),
    (("+-", "-"), [-0.05, 0.06], [-12.0, 8.0], [-6.0, 3.0]),
    (("++", "+"), [0.02, 0.08], [4.0, 9.0], [1.0, 1.5]),
    (("-+", "-"), [0.03, 0.15], [-7.0, -2.0], [0.5, -2.5]),
])
def test_full_dynamics_match_independent_lagrangian(plane, mode, X, qdot, tau):
    robot = FiveBar(dynamics=FiveBarDynamics(plane=plane, M_ee=0.35), working_mode=mode[0],
                    assembly_mode=mode[1])
    q = robot.igm(np.array(X))
    expected = _lagrangian_acceleration(robot, q, np.array(qdot), np.array(tau))
    got = robot.forward_dynamics(q, qdot, tau)
    np.testing.assert_allclose(got, expected, rtol=2e-5, atol=2e-5 * max(1.0, np.abs(expected).max()))


def _simulate(robot, X0, qdot0, T):
    q0 = robot.igm(X0)

    def f(t, x):
        return np.concatenate([x[2:], robot.forward_dynamics(x[:2], x[2:], np.zeros(2))])

    sol = solve_ivp(f, (0, T), np.concatenate([q0, qdot0]), rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.status == 0
    return sol


def test_energy_is_conserved_without_friction_or_torque_in_a_vertical_plane():
    robot = VERTICAL.with_dynamics(f_v=0.0)
    sol = _simulate(robot, [0.05, 0.35], [3.0, -2.0], 0.2)
    states = sol.sol(np.linspace(0, 0.2, 40)).T
    E = [robot.energy(x[:2], x[2:]) for x in states]
    potential = [robot.energy(x[:2], np.zeros(2)) for x in states]
    assert np.ptp(potential) > 0.05  # gravity does work
    assert np.ptp(E) < 1e-9 * max(1.0, abs(E[0]))
    assert all(fb.configuration_status_point(robot.packed(), *x[:2]) == fb.OK for x in states)


def test_friction_dissipates_energy():
    sol = _simulate(VERTICAL, [0.05, 0.35], [3.0, -2.0], 0.05)
    q0, qd0 = sol.y[:2, 0], sol.y[2:, 0]
    assert VERTICAL.energy(sol.y[:2, -1], sol.y[2:, -1]) < VERTICAL.energy(q0, qd0)


def test_gravity_pulls_down_only_in_a_vertical_plane():
    q = ROBOT.igm(ROBOT.centre)
    assert np.all(ROBOT.forward_dynamics(q, np.zeros(2), np.zeros(2)) == 0.0)
    qdd = VERTICAL.forward_dynamics(q, np.zeros(2), np.zeros(2))
    Xdd = VERTICAL.jacobian(q) @ qdd
    assert Xdd[1] > 0 and abs(Xdd[0]) < 1e-12  # y points down; symmetric configuration
    # holding torque = −Jᵀ (weight of the end effector) − arm gravity (virtual work)
    d = VERTICAL.dynamics
    weight = d.M_tot * d.g * np.array([0.0, 1.0])
    hold = -VERTICAL.jacobian(q).T @ weight - d.M_g * GEO.l * np.cos(q)
    np.testing.assert_allclose(VERTICAL.inverse_dynamics(q, np.zeros(2), np.zeros(2))[0], hold, atol=1e-12)


def test_inertia_is_symmetric_positive_definite():
    M = ROBOT.inertia(ROBOT.igm([0.1, 0.3]))
    np.testing.assert_allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > ROBOT.dynamics.I_a - 1e-12)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["vertical", "horizontal"]), points, rates,
       st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000)).map(np.array))
def test_inverse_dynamics_inverts_forward_dynamics(plane, X, qdot, qddot):
    robot = ROBOT.with_dynamics(plane=plane)
    assume(_well_conditioned(robot, X, margin=0.05) and fb.igm_point(robot.packed(), *X)[2] == fb.OK)
    q = robot.igm(X)
    tau = robot.inverse_dynamics(q, qdot, qddot)[0]
    np.testing.assert_allclose(robot.forward_dynamics(q, qdot, tau), qddot, atol=1e-8 * 2000)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["vertical", "horizontal"]), points, rates,
       st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000)).map(np.array))
def test_regressor_times_base_parameters_is_the_inverse_dynamics(plane, X, qdot, qddot):
    robot = FiveBar(dynamics=FiveBarDynamics(plane=plane, M_ee=0.7, f_v=0.05))
    assume(_well_conditioned(robot, X, margin=0.05) and fb.igm_point(robot.packed(), *X)[2] == fb.OK)
    q = robot.igm(X)
    W = robot.regressor(q, qdot, qddot)
    assert W.shape == (1, 2, len(robot.regressor_names())) == (1, 2, len(robot.base_parameters()))
    np.testing.assert_allclose(W[0] @ robot.base_parameters(), robot.inverse_dynamics(q, qdot, qddot)[0],
                               rtol=1e-10, atol=1e-9)


def test_regressor_names_drop_gravity_in_a_horizontal_plane():
    assert ROBOT.regressor_names() == ("I_a1", "I_a2", "f_v1", "f_v2", "M_tot")
    assert VERTICAL.regressor_names() == ("I_a1", "I_a2", "f_v1", "f_v2", "M_g", "M_tot")


# -- compiled kernels ------------------------------------------------------------------------------


@njit
def _call_kernels(p, X, qd, tau):
    q, Xo, J, jdqd = np.empty(2), np.empty(2), np.empty((2, 2)), np.empty(2)
    qdd, qdd_s, status = np.empty(2), np.empty(2), np.empty(6, dtype=np.int64)
    status[0] = fk.igm(p, X, q)
    status[1] = fk.dgm(p, q, Xo)
    status[2] = fk.kinematics(p, q, qd, Xo, J, jdqd)
    s = np.concatenate((q, qd))
    status[3] = fk.forward_dynamics(p, s, 0, tau, 0, qdd, 0)
    status[4] = fk.simplified_dynamics(p, s, 0, tau, 0, qdd_s, 0)
    status[5] = fk.configuration_status(p, q)
    return q, Xo, J, jdqd, qdd, qdd_s, fb.arm_gravity(p, q, 0), fb.arm_gravity(p, q, 1), status


@pytest.mark.parametrize("plane", ["vertical", "horizontal"])
@pytest.mark.parametrize("mode, X", [(("+-", "+"), [0.08, 0.33]), (("+-", "-"), [0.02, 0.05]),
                                     (("++", "+"), [0.03, 0.07]), (("-+", "-"), [-0.04, 0.12])])
def test_compiled_kernels_agree_with_numpy_methods(plane, mode, X):
    robot = FiveBar(dynamics=FiveBarDynamics(plane=plane), working_mode=mode[0], assembly_mode=mode[1])
    X, qd, tau = np.array(X), np.array([2.5, -4.0]), np.array([0.3, -0.7])
    q, Xo, J, jdqd, qdd, qdd_s, g0, g1, status = _call_kernels(robot.packed(), X, qd, tau)
    assert np.all(status == fb.OK)
    np.testing.assert_array_equal(q, robot.igm(X))
    np.testing.assert_allclose(Xo, X, atol=1e-13)
    np.testing.assert_allclose(J, robot.jacobian(q), rtol=1e-14)
    np.testing.assert_allclose(jdqd, robot.jdot_qdot(q, qd), rtol=1e-14)
    np.testing.assert_allclose(qdd, robot.forward_dynamics(q, qd, tau), rtol=1e-13)
    d = robot.dynamics
    np.testing.assert_allclose(qdd_s, (tau + d.M_g * GEO.l * np.cos(q) - d.f_v * qd) / d.I_a, rtol=1e-14)
    gravity = -GEO.l * np.cos(q) if plane == "vertical" else np.zeros(2)
    np.testing.assert_allclose([g0, g1], gravity, atol=1e-15)


def test_joint_references_satisfy_the_velocity_and_acceleration_closures():
    X = np.array([[0.0, 0.368], [0.1, 0.3], [-0.15, 0.25]])
    Xd, Xdd = np.array([[1.0, -0.5]] * 3), np.array([[100.0, 50.0]] * 3)
    Q, Qd, Qdd, cond = np.empty_like(X), np.empty_like(X), np.empty_like(X), np.empty(3)
    status = model.joint_reference_batch(ROBOT.packed(), X, Xd, Xdd, Q, Qd, Qdd, cond)
    assert np.all(status == fb.OK)
    np.testing.assert_allclose(Q, ROBOT.igm(X))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", ROBOT.jacobian(Q), Qd), Xd, atol=1e-12)
    acc = np.einsum("nij,nj->ni", ROBOT.jacobian(Q), Qdd) + ROBOT.jdot_qdot(Q, Qd)
    np.testing.assert_allclose(acc, Xdd, atol=1e-9)
    np.testing.assert_allclose(cond, ROBOT.condition_number(Q), rtol=1e-10)


def test_five_bar_implements_the_robot_protocol():
    assert isinstance(ROBOT, Robot)
    p = ROBOT.packed()
    assert p.shape == (len(FiveBarPacked),) and p[FiveBarPacked.CODE] == ROBOT.code == 2
    assert FiveBarPacked.CODE == 0 and ROBOT.axes == ("x", "y") and ROBOT.n_joints == 2
    assert p[FiveBarPacked.SIGMA_1] == 1 and p[FiveBarPacked.SIGMA_2] == -1
    assert ROBOT.kind == "five_bar" and ROBOT.vertical_axis == 1


# -- singularities and errors ----------------------------------------------------------------------


@pytest.mark.parametrize("X", [[0.0, 0.6], [0.6, 0.0], [-0.3, -0.4]])
def test_unreachable_point_raises_naming_it(X):
    with pytest.raises(KinematicsError, match=r"X = \(.*\) m is outside the reachable workspace"):
        ROBOT.igm(X)


def test_serial_singularities_raise_not_nan():
    # chain 1 stretched (ρ_1 = l + L), and chain 1 folded onto its pivot (l = L)
    r = GEO.l + GEO.L - 1e-14  # sine of the arm–forearm angle 4e-7
    with pytest.raises(KinematicsError, match="serial singularity"):
        ROBOT.igm([GEO.pivots[0] + r * np.cos(1.3), r * np.sin(1.3)])
    with pytest.raises(KinematicsError, match="serial singularity"):
        ROBOT.igm([GEO.pivots[0], 0.0])


def test_coincident_elbows_are_a_parallel_singularity():
    e = math.sqrt(GEO.l**2 - GEO.d**2 / 4)  # elbows both at (0, e)
    q = np.array([math.atan2(e, GEO.d / 2), math.atan2(e, -GEO.d / 2)])
    with pytest.raises(KinematicsError, match="parallel singularity"):
        ROBOT.dgm(q)
    with pytest.raises(KinematicsError, match="parallel singularity"):
        ROBOT.jacobian(q)
    assert fb.configuration_status_point(ROBOT.packed(), *q) == fb.PARALLEL_SINGULAR


def test_kernels_return_finite_values_and_a_status_at_singularities():
    p = ROBOT.packed()
    e = math.sqrt(GEO.l**2 - GEO.d**2 / 4)
    q_sing = (math.atan2(e, GEO.d / 2), math.atan2(e, -GEO.d / 2))
    results = (fb.kinematics_point(p, *q_sing, 1.0, 1.0), fb.forward_dynamics_point(p, *q_sing, 1, 1, 1, 1),
               fb.igm_point(p, 0.0, 0.9), fb.dgm_point(p, math.pi, 0.0))
    for result in results:
        assert result[-1] != fb.OK and np.all(np.isfinite(result[:-1]))


def test_batch_error_names_the_first_bad_point():
    X = np.array([[0.0, 0.368], [0.05, 0.3], [0.0, 5.0]])
    with pytest.raises(KinematicsError) as err:
        ROBOT.igm(X)
    assert err.value.index == 2 and "(0, 5)" in str(err.value)


def test_configuration_status_detects_leaving_the_working_mode():
    p = ROBOT.packed()
    q0 = ROBOT.igm(ROBOT.centre)
    path = [q0 + [dq, 0.0] for dq in np.linspace(0.0, -1.2, 121)]  # arm 1 turns, X follows
    status = np.array([fb.configuration_status_point(p, *q) for q in path])
    k = int(np.argmax(status != fb.OK))
    assert k > 0 and np.all(status[:k] == fb.OK) and np.all(status[k:] == fb.OTHER_WORKING_MODE)
    b1 = [_arm_cross_forearm(q, ROBOT.dgm(q))[0] for q in path[k - 1:k + 1]]
    assert b1[0] < 0 < b1[1]  # b_1 changed sign: chain 1 went through its serial singularity
    after = path[-1]
    assert ROBOT.working_mode_of(after) == "--"
    X = ROBOT.dgm(after)
    assert np.max(np.abs(ROBOT.igm(X) - after)) > 0.1  # the IGM of "+-" no longer returns it
    np.testing.assert_allclose(ROBOTS[("--", "+")].igm(X), after, atol=1e-12)


def test_configuration_status_stops_at_the_parallel_singularity():
    """Opening both arms symmetrically drives the forearms into line: det A → 0, then no assembly."""
    p = ROBOT.packed()
    theta = np.linspace(np.radians(117), np.radians(140), 2301)
    status = np.array([fb.configuration_status_point(p, t, np.pi - t) for t in theta])
    k = int(np.argmax(status != fb.OK))
    assert k > 0 and np.all(status[:k] == fb.OK) and np.all(status[k:] == fb.PARALLEL_SINGULAR)
    # the elbows are 2L apart at cos θ* = (d/2 − L)/l
    theta_star = math.acos((GEO.d / 2 - GEO.L) / GEO.l)
    assert theta[k - 1] < theta_star <= theta[k]
    near = theta_star - 1e-9
    centre = ROBOT.condition_number(ROBOT.igm(ROBOT.centre))
    assert ROBOT.condition_number([near, np.pi - near]) > 1e3 * centre


def test_pose_status_detects_the_other_assembly_mode():
    p = ROBOT.packed()
    q = ROBOT.igm([0.05, 0.3])
    other = ROBOTS[("+-", "-")].dgm(q)  # same joints, the other circle intersection
    assert fb.pose_status_point(p, *q, *ROBOT.dgm(q)) == fb.OK
    assert fb.pose_status_point(p, *q, *other) == fb.OTHER_ASSEMBLY_MODE
    q_other_mode = ROBOTS[("++", "+")].igm([0.05, 0.3])
    assert fb.pose_status_point(p, *q_other_mode, 0.05, 0.3) == fb.OTHER_WORKING_MODE


def test_igm_rejects_points_beyond_the_type_2_locus():
    with pytest.raises(KinematicsError, match="other assembly mode"):
        ROBOT.igm([0.0, 0.05])  # in "+-", this point needs assembly "-"
    other = ROBOTS[("+-", "-")]
    np.testing.assert_allclose(other.dgm(other.igm([0.0, 0.05])), [0.0, 0.05], atol=1e-15)


# -- singularity map -------------------------------------------------------------------------------

GRID = np.linspace(-0.5, 0.5, 201)


@pytest.mark.parametrize("working", WORKING_MODES)
def test_singularity_map_finds_the_type_2_locus(working):
    robot = ROBOTS[(working, "+")]
    m = maps.singularity_map(robot, GRID, GRID)
    assert len(m.parallel_locus) > 50
    dets = np.array([_direct_det(robot, X) for X in m.parallel_locus])
    assert np.max(np.abs(dets)) < 1e-10  # det A computed directly vanishes on the locus
    for X in m.parallel_locus[::10]:
        with pytest.raises(KinematicsError, match="parallel singularity"):
            robot.igm(X)
    # the locus separates the assembly modes: det A takes both signs around each point
    X = m.parallel_locus[0]
    around = [_direct_det(robot, X + 1e-4 * np.array([np.cos(t), np.sin(t)])) for t in np.linspace(0, 6, 12)]
    assert min(around) < 0 < max(around)


def test_equal_links_type_2_locus_contains_the_coincident_elbow_circles_and_the_axis_crossing():
    m = maps.singularity_map(ROBOT, GRID, GRID)
    P = m.parallel_locus
    e = math.sqrt(GEO.l**2 - GEO.d**2 / 4)
    for centre_y in (e, -e):
        assert np.any(np.abs(np.hypot(P[:, 0], P[:, 1] - centre_y) - GEO.L) < 1e-9)
    # forearms aligned on the symmetry axis: elbows at x = ±L, X = (0, √(l² − (L − d/2)²))
    y_axis = math.sqrt(GEO.l**2 - (GEO.L - GEO.d / 2) ** 2)
    on_axis = P[np.abs(P[:, 0]) < 1e-12]
    assert np.any(np.abs(on_axis[:, 1] - y_axis) < 1e-9)
    assert y_axis == pytest.approx(0.1549, abs=1e-4)


def test_singularity_map_values_agree_with_the_robot():
    m = maps.singularity_map(ROBOT, GRID[::5], GRID[::5])
    assert m.cond.shape == m.det_a.shape == (len(GRID[::5]), len(GRID[::5]))
    assert np.all(m.in_mode <= m.reachable) and not np.any(np.isnan(m.cond))
    j, i = np.nonzero(m.in_mode)
    for jj, ii in list(zip(j, i, strict=True))[::37]:
        X = np.array([m.x[ii], m.y[jj]])
        assert m.cond[jj, ii] == pytest.approx(ROBOT.condition_number(ROBOT.igm(X)), rel=1e-9)
        assert m.det_a[jj, ii] == pytest.approx(_direct_det(ROBOT, X), abs=1e-12)
        assert m.det_a[jj, ii] > 0  # assembly "+"
    assert np.all(np.isinf(m.cond[~m.reachable]))


def test_serial_singularity_curves_are_where_an_arm_and_forearm_align():
    curves = maps.serial_singularity_curves(GEO)
    assert len(curves) == 4 and curves[1].shape == (1, 2)  # l = L: the inner circle is the pivot
    p = ROBOT.packed()
    for X in curves[0][::30]:  # ρ_1 = l + L, pulled in by 1e-12 m
        Xin = X + 1e-12 * (np.array([GEO.pivots[0], 0.0]) - X) / np.linalg.norm(X)
        assert fb.map_point(p, *Xin)[2] < 1e-5 or fb.map_point(p, *Xin)[3] == fb.UNREACHABLE


# -- parameters, copies, sketch --------------------------------------------------------------------


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="l must be a positive"):
        FiveBarGeometry(l=-1.0)
    with pytest.raises(ValueError, match="working_mode must be one of"):
        FiveBar(working_mode="+")
    with pytest.raises(ValueError, match="assembly_mode"):
        FiveBar(assembly_mode="up")
    with pytest.raises(ValueError, match="plane"):
        FiveBarDynamics(plane="tilted")
    with pytest.raises(ValueError, match="workspace_centre"):
        FiveBar(workspace_centre=(0.0, 2.0))
    assert FiveBarGeometry(l=0.3).L == 0.3


def test_copies():
    assert ROBOT.with_payload(0.5).dynamics.M_ee == pytest.approx(0.6)
    assert ROBOT.with_dynamics(I_mot=0.0).dynamics.I_a == pytest.approx(0.0062)
    other = ROBOT.with_modes("-+", "-")
    assert other.working_mode == "-+" and other.assembly_mode == "-" and other.centre[1] > 0


def test_sketch_closes_each_chain_on_the_end_effector():
    q = ROBOT.igm([0.1, 0.3])
    chain1, chain2, base = ROBOT.sketch(q)
    for chain in (chain1, chain2):
        assert np.linalg.norm(chain[1] - chain[0]) == pytest.approx(GEO.l)
        assert np.linalg.norm(chain[2] - chain[1]) == pytest.approx(GEO.L)
        np.testing.assert_allclose(chain[2], [0.1, 0.3], atol=1e-12)
    np.testing.assert_allclose(base, [[-0.06, 0.0], [0.06, 0.0]])
