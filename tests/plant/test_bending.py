"""Arm bending (assumed modes of a clamped beam with a tip mass): configured frequencies, ring-down,
energy, equilibrium and the rigid limit."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pkmctl.experiments import paper_scenario
from pkmctl.loop import integrate_held, simulate
from pkmctl.plant.bending import (
    Bending,
    bending_deriv,
    bending_plant,
    clamped_mass_modes,
    free_frequencies,
    held_bending_frequencies,
    mass_matrix,
)
from pkmctl.plant.rigid import holding_torque
from pkmctl.robots import Par2, Par2Dynamics
from pkmctl.scenario import PlantConfig

ROBOT = Par2()


def _linearised(plant, x0, u, eps=1e-7):
    """Central-difference Jacobian of the plant's derivative at ``(x0, u)``."""
    nx = x0.size
    A = np.empty((nx, nx))
    dp, dm = np.empty(nx), np.empty(nx)
    for j in range(nx):
        xp, xm = x0.copy(), x0.copy()
        h = eps * max(1.0, abs(x0[j]))
        xp[j] += h
        xm[j] -= h
        bending_deriv(plant.params, xp, u, dp)
        bending_deriv(plant.params, xm, u, dm)
        A[:, j] = (dp - dm) / (2 * h)
    return A


@pytest.mark.parametrize("mu", [0.0, 1.0, 5.0])
def test_mode_shapes_are_clamped_and_satisfy_the_tip_mass_condition(mu):
    """``φ(0) = φ'(0) = 0``; at the tip ``φ''(1) = 0`` and the shear balances the tip mass's inertia,
    ``φ'''(1) = −μ (βl)⁴ φ(1)`` (dimensionless); the classical clamped-free root for ``μ = 0``."""
    modes = clamped_mass_modes(mu, 2)
    assert np.allclose(modes.shape([0.0]), 0.0, atol=1e-12)
    assert np.allclose(modes.slope([0.0]), 0.0, atol=1e-12)
    assert np.allclose(modes.curvature([1.0]), 0.0, atol=1e-8)
    h = 1e-5
    third = (modes.curvature([1.0]) - modes.curvature([1.0 - h]))[:, 0] / h
    np.testing.assert_allclose(third, -mu * modes.beta_l**4 * modes.shape([1.0])[:, 0],
                               rtol=2e-3, atol=1e-3 * modes.beta_l.max() ** 3)
    if mu == 0.0:
        assert modes.beta_l[0] == pytest.approx(1.875104069, rel=1e-9)


@pytest.mark.parametrize("f_b", [20.0, 40.0, 90.0])
@pytest.mark.parametrize("r", [1, 2])
def test_linearised_held_frequency_is_the_configured_one(f_b, r):
    bending = Bending(f_b, 0.01, r)
    _, mi = bending.beam(ROBOT)
    q = ROBOT.igm(ROBOT.geometry.centre)
    f = held_bending_frequencies(ROBOT, q, mi, bending.rigidity(ROBOT))
    assert f[0] == pytest.approx(f_b, rel=1e-10)
    assert f.size == 2 * r


def test_plant_linearisation_has_the_free_frequencies_and_the_stiffness_proportional_damping():
    """The eigenvalues of the compiled derivative's Jacobian are the free structure's frequencies
    (:func:`free_frequencies`), each with ratio ``ζ f/f_b``."""
    robot = Par2(dynamics=Par2Dynamics(g=0.0, f_v=0.0))
    config = PlantConfig(bending_hz=40.0, bending_zeta=0.02)
    q0 = robot.igm(robot.geometry.centre)
    plant = bending_plant(robot, q0, config)
    lam = np.linalg.eigvals(_linearised(plant, plant.state0, np.zeros(2)))
    osc = lam[lam.imag > 1.0]
    f = np.sort(np.abs(osc)) / (2 * np.pi)
    expected = free_frequencies(robot, q0, Bending(40.0, 0.02, 1))
    np.testing.assert_allclose(f, expected, rtol=1e-5)
    zeta = -osc.real / np.abs(osc)
    np.testing.assert_allclose(np.sort(zeta), np.sort(0.02 * expected / 40.0), rtol=1e-4)


@pytest.mark.parametrize("r", [1, 2])
def test_ring_down_with_the_hubs_held_has_the_configured_frequency_and_damping(r):
    """A very heavy hub holds the arm: released from a deflection, the tip rings at ``f_b``, ``ζ``."""
    robot = Par2(dynamics=Par2Dynamics(g=0.0, f_v=0.0, I_mot=1e6))
    f_b, zeta = 40.0, 0.02
    plant = bending_plant(robot, robot.igm(robot.geometry.centre), PlantConfig(bending_hz=f_b,
                                                                                bending_zeta=zeta,
                                                                                bending_modes=r))
    x0 = plant.state0.copy()
    x0[4:4 + 2 * r:r] += 1e-4  # the first modal coordinate of both arms
    Ts = 1e-4
    xs = integrate_held(plant.deriv, plant.params, x0, np.zeros((4000, 2)), Ts, 1)
    tip = xs[:, 4]  # arm 1's first modal coordinate (its tip deflection over φ(1)): the hub stays put
    n_fft = 1 << 17
    spec = np.abs(np.fft.rfft((tip - tip.mean()) * np.hanning(tip.size), n=n_fft))
    f = np.fft.rfftfreq(n_fft, Ts)
    assert f[np.argmax(spec)] == pytest.approx(f_b, rel=0.005)
    if r == 1:  # a single mode: a clean exponential envelope
        peaks = [i for i in range(1, tip.size - 1) if tip[i - 1] < tip[i] > tip[i + 1] and tip[i] > 0]
        slope = np.polyfit(np.arange(tip.size)[peaks] * Ts, np.log(tip[peaks]), 1)[0]
        assert -slope / (2 * np.pi * f_b) == pytest.approx(zeta, rel=0.02)


@pytest.mark.parametrize("r", [1, 2])
def test_energy_is_conserved_without_damping_friction_or_input(r):
    robot = Par2(dynamics=Par2Dynamics(f_v=0.0))
    bending = Bending(40.0, 0.0, r)
    q0 = robot.igm([0.05, 0.9])
    plant = bending_plant(robot, q0, PlantConfig(bending_hz=40.0, bending_zeta=0.0, bending_modes=r))
    mi, K, _ = bending.matrices(robot)
    dyn, n, nr = robot.dynamics, 2, 2 * r
    Kb = np.kron(np.eye(n), K)

    def energy(x):
        q, qd, eta, etad = x[:n], x[n:2 * n], x[2 * n:2 * n + nr], x[2 * n + nr:2 * n + 2 * nr]
        M, _ = mass_matrix(robot, q, mi, dyn.I_mot)
        v = np.concatenate([qd, etad])
        pot = -dyn.M_g * robot.geometry.l * np.sum(np.sin(q)) - dyn.M_tot * dyn.g * robot.dgm(q)[1]
        return 0.5 * v @ M @ v + pot + 0.5 * eta @ Kb @ eta

    def f(t, x):
        dx = np.empty(x.size)
        bending_deriv(plant.params, x, np.zeros(2), dx)
        return dx

    x0 = plant.state0.copy()
    x0[n:2 * n] = [2.0, -1.0]
    x0[2 * n + nr] = 0.05
    sol = solve_ivp(f, (0, 0.1), x0, method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True)
    E = [energy(x) for x in sol.sol(np.linspace(0, 0.1, 40)).T]
    swing = max(abs(e - E[0]) for e in E)
    kinetic = 0.5 * x0[n:2 * n] @ mass_matrix(robot, q0, mi, dyn.I_mot)[0][:n, :n] @ x0[n:2 * n]
    assert swing < 1e-8 * kinetic


def test_starts_in_static_equilibrium_under_the_holding_torque():
    q0 = ROBOT.igm([0.1, 0.9])
    plant = bending_plant(ROBOT, q0, PlantConfig(bending_hz=40.0))
    dx = np.empty(plant.state0.size)
    bending_deriv(plant.params, plant.state0, holding_torque(ROBOT, q0), dx)
    np.testing.assert_allclose(dx, 0.0, atol=1e-9)
    assert np.all(plant.state0[4:6] != 0.0)  # the beams sag under gravity


def test_tends_to_the_rigid_plant_as_the_bending_frequency_grows():
    base = ["sensor.quantize=false", "plant.substeps=4"]
    rigid = simulate(paper_scenario("table4_dm", base))
    errors = [np.abs(simulate(paper_scenario("table4_dm", [*base, f"plant.bending_hz={f_b}"]))["X_true"]
                     - rigid["X_true"]).max() for f_b in (40.0, 400.0)]
    assert errors[1] < 0.03 * errors[0]
    assert errors[1] < 1e-4  # m


def test_bending_makes_the_platform_ring_at_the_stop_points():
    def p2p(extra):
        run = simulate(paper_scenario("table4_dm", ["plant.substeps=4", *extra]))
        return run.metrics()["residual_oscillation"]["platform_x_mm"]["peak_to_peak"]

    assert p2p(["plant.bending_hz=40"]) > 3 * p2p([])
    assert p2p(["plant.bending_hz=40", "trajectory.peak_g=25"]) > p2p(["plant.bending_hz=40"])


def test_rigidity_scales_as_the_square_of_the_frequency():
    assert Bending(80.0).rigidity(ROBOT) == pytest.approx(4 * Bending(40.0).rigidity(ROBOT), rel=1e-12)
    assert math.isclose(Bending(40.0).rigidity(ROBOT), Bending(40.0, 0.3).rigidity(ROBOT))


def test_a_current_loop_faster_than_the_integration_step_is_refused():
    from pkmctl.errors import ScenarioError
    from pkmctl.loop import prepare

    with pytest.raises(ScenarioError, match="plant.substeps = 4 is too few"):
        prepare(paper_scenario("table4_dm", ["plant.bending_hz=40", "plant.substeps=4",
                                             "plant.current_loop_hz=5000"]))
