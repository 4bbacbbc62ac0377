"""The platform accelerometer: specific force, range, noise density, seeded noise."""

import numpy as np
import pytest

from pkmctl.experiments import paper_scenario
from pkmctl.loop import simulate
from pkmctl.plant.accelerometer import Accelerometer
from pkmctl.plant.auxiliary import draw_gaussians, read_aux
from pkmctl.robots import G_EARTH

BENT = ["plant.bending_hz=40", "plant.substeps=4", "sensor.accelerometer=true"]


def test_noise_std_is_the_density_over_the_low_pass_noise_bandwidth():
    a = Accelerometer(noise_density=1e-3, bandwidth_hz=1000.0)
    assert a.noise_std == pytest.approx(1e-3 * np.sqrt(np.pi / 2 * 1000.0))


def test_readings_are_noisy_with_the_configured_std_and_clipped_to_the_range():
    a = Accelerometer(range=50.0, noise_density=1e-2, bandwidth_hz=1000.0, seed=3)
    aux = a.channels(2)
    values = np.array([read_aux(aux, 0, 1.0) for _ in range(20000)])
    assert values.std() == pytest.approx(a.noise_std, rel=0.03)
    assert values.mean() == pytest.approx(1.0, abs=4 * a.noise_std / np.sqrt(values.size))
    assert read_aux(aux, 1, 80.0) == 50.0 and read_aux(aux, 1, -80.0) == -50.0


def test_noise_is_seeded():
    def draws(seed):
        out = np.empty(100)
        draw_gaussians(Accelerometer(seed=seed).channels(2), out)
        return out

    np.testing.assert_array_equal(draws(1), draws(1))
    assert np.abs(draws(1) - draws(2)).max() > 0.1


def test_reads_minus_g_at_rest_and_the_platform_acceleration_in_motion():
    run = simulate(paper_scenario("table4_dm", [*BENT, "sensor.accelerometer_noise_density=0"]))
    y = run["y_aux"]
    assert y[0, 1] == pytest.approx(-G_EARTH, rel=1e-9) and y[0, 0] == pytest.approx(0.0, abs=1e-9)
    Ts = run.meta["Ts"]
    acc = np.gradient(np.gradient(run["X_true"][:, 0], Ts), Ts)  # true platform acceleration, x
    # the 1 kHz low-pass lags by about 1/(2π·1 kHz): compare with a one-period allowance
    err = y[2:-2, 0] - acc[2:-2]
    assert np.sqrt(np.mean(err**2)) < 0.05 * np.sqrt(np.mean(acc**2))
    assert np.abs(y[:, 0]).max() > 15 * G_EARTH  # the 20 G cycle


def test_the_same_seed_gives_the_same_run_and_another_seed_another_noise():
    def run(seed):
        return simulate(paper_scenario("table4_dm", [*BENT, f"sensor.seed={seed}", "sensor.quantize=false"]))

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a["y_aux"], b["y_aux"])
    diff = a["y_aux"][:, 0] - c["y_aux"][:, 0]
    std = Accelerometer().noise_std
    assert np.std(diff) == pytest.approx(np.sqrt(2) * std, rel=0.05)


def test_accelerometer_without_bending_is_refused():
    from pkmctl.errors import ScenarioError

    with pytest.raises(ScenarioError, match="bending"):
        simulate(paper_scenario("table4_dm", ["sensor.accelerometer=true"]))


def test_in_a_horizontal_plane_it_reads_no_gravity_at_rest():
    from pkmctl.experiments.robots import CASES
    from pkmctl.loop import prepare

    five_bar = CASES[0]
    p = prepare(paper_scenario("table4_dm", [*five_bar.overrides, "trajectory.peak_g=15.0",
                                             "plant.tau_max=20.0", *BENT]))
    y = np.zeros(2 * p.n + 2)
    p.plant.sense(p.plant.params.copy(), p.plant.state0.copy(), y)
    np.testing.assert_array_equal(y[2 * p.n:], [0.0, 0.0])  # gravity is normal to the plane of motion
