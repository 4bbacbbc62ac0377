"""Closed loop: sample semantics (saturation, delay), divergence, the no-JIT debugging path."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pkmctl.control import PD
from pkmctl.errors import DivergenceError
from pkmctl.loop import simulate
from pkmctl.scenario import PlantConfig, Scenario
from pkmctl.trajectory import PickAndPlace


def test_saturation_is_applied_to_the_commanded_torque():
    run = simulate(Scenario(plant=PlantConfig(tau_max=60.0)))
    assert np.abs(run["tau_cmd"]).max() > 60.0
    np.testing.assert_allclose(run["tau"], np.clip(run["tau_cmd"], -60, 60))


def test_delay_applies_the_command_d_periods_later():
    run = simulate(Scenario(plant=PlantConfig(delay_samples=3)))
    np.testing.assert_array_equal(run["tau"][3:], np.clip(run["tau_cmd"][:-3], -500, 500))
    np.testing.assert_array_equal(run["tau"][:3], 0.0)


def test_zero_order_hold_and_logging_at_sample_times():
    run = simulate(Scenario())
    assert run["t"][1] == pytest.approx(5e-4)
    np.testing.assert_allclose(run["q"][0], run["q_d"][0])  # starts on the reference, at rest
    assert np.all(run["qdot"][0] == 0)


def test_divergence_stops_the_run_saying_when_and_why():
    falling = Scenario(controller=PD(K_p=0.0, K_d=0.0), name="falling")
    with pytest.raises(DivergenceError, match=r"'falling' diverged at t = \d\.\d{4} s .*working mode"):
        simulate(falling)


def test_disabled_jit_runs_the_same_code():
    code = ("import json, numba; assert numba.config.DISABLE_JIT; "
            "from pkmctl.loop import simulate; from pkmctl.scenario import Scenario; "
            "from pkmctl.trajectory import PickAndPlace; "
            "r = simulate(Scenario(trajectory=PickAndPlace(peak_g=5, cycles=1))); "
            "print(json.dumps(r.metrics()['measured']['error_peaks_mm']))")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=300)
    pure = json.loads(out.stdout)
    jit = simulate(Scenario(trajectory=PickAndPlace(peak_g=5, cycles=1))).metrics()
    for ax in ("x", "z"):
        np.testing.assert_allclose(pure[ax], jit["measured"]["error_peaks_mm"][ax], rtol=1e-9,
                                   atol=1e-9)


def test_payload_changes_the_plant_not_the_controller():
    light = simulate(Scenario())
    heavy = simulate(Scenario(plant=PlantConfig(payload=1.5)))
    assert heavy.meta["scenario"]["plant"]["payload"] == 1.5
    # the DM model (no plate) is unchanged, so the heavier plate shows as larger errors
    assert (heavy.metrics()["measured"]["rms_mm"]["x"] > 1.2 * light.metrics()["measured"]["rms_mm"]["x"])


def test_a_batch_gives_exactly_the_single_runs_and_keeps_failures_apart():
    from pkmctl.experiments import paper_scenario
    from pkmctl.loop import run_batch

    scenarios = [paper_scenario("table4_dm", [f"plant.payload={p}", "trajectory.cycles=1"])
                 for p in (0.0, 0.7, 1.4)]
    scenarios.append(paper_scenario("table4_pd", ["controller.K_p=0", "controller.K_d=0"]))
    scenarios.append(paper_scenario("table4_dm", ["trajectory.peak_g=80"]))
    results = run_batch(scenarios)
    for sc, res in zip(scenarios[:3], results[:3], strict=True):
        single = simulate(sc)
        for name in ("q", "q_m", "qdot_hat", "tau", "controller_state"):
            np.testing.assert_array_equal(res[name], single[name])
    assert isinstance(results[3], DivergenceError)
    from pkmctl.errors import KinematicsError

    assert isinstance(results[4], KinematicsError)


@pytest.mark.parametrize("kind", ["par2", "five_bar", "delta"])
def test_the_measured_task_position_is_the_dgm_of_the_logged_joints(kind):
    from pkmctl.experiments import paper_scenario
    from pkmctl.experiments.cartesian import robot_scenario
    from pkmctl.loop import prepare, run_compiled
    from pkmctl.run import measured_positions, task_positions

    sc = (paper_scenario("table4_dm", ["trajectory.cycles=1"]) if kind == "par2"
          else robot_scenario(kind, "dual_mode", "high_gain", cycles=1))
    for extra, logged in ((None, True), ("off", False), ("tight", False)):
        case = sc if extra is None else (sc.set("safety.in_simulation", "off") if extra == "off"
                                         else sc.set("safety.e_max", 1e-4))  # monitor mode, trips early
        prepared = prepare(case)
        logs = run_compiled(prepared)  # every period: a monitoring supervisor never stops the run
        assert logs["periods"] == prepared.periods
        X = measured_positions(prepared, logs)
        assert (X is logs["X_measured"]) == logged, (kind, extra)  # the supervisor's own DGM, when valid
        again = task_positions(prepared.robot, np.ascontiguousarray(logs["q_m"]))
        assert np.array_equal(X, again), (kind, extra)  # bit for bit either way
