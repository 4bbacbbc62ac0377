"""The section 7.3 flexibility-aware LQG: its refusals, its design checks, its Kalman filter and the cut it
makes, on the nominal robot and on robots its model does not match."""

import re

import numpy as np
import pytest

from pkmctl.errors import ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.robots import CASES
from pkmctl.experiments.vibration_control import scenario as cycle
from pkmctl.loop import prepare, simulate
from pkmctl.vibration import VIBRATION
from pkmctl.vibration.composite import composite_design

LQG = ['vibration.kind="composite"']
BENT = ["plant.bending_hz=40", "plant.substeps=4", "sensor.accelerometer=true"]


def _p2p(run):
    return run.metrics()["residual_oscillation"]["platform_x_mm"]["peak_to_peak"]


@pytest.mark.parametrize("extra, words", [
    (['plant.model="flexible"'], 'set plant.model = "rigid"'),
    (["plant.delay_samples=1"], "set plant.delay_samples = 0 and plant.compute_delay = 0"),
    (["plant.compute_delay=0.5"], "set plant.delay_samples = 0 and plant.compute_delay = 0"),
    (["sensor.accelerometer=false"], "set sensor.accelerometer = true"),
])
def test_a_robot_the_design_cannot_model_or_measure_is_refused(extra, words):
    given = {e.split("=")[0] for e in extra}
    robot = [b for b in BENT if b.split("=")[0] not in given]
    with pytest.raises(ScenarioError, match=re.escape(words)):
        prepare(paper_scenario("table4_dm", [*robot, *extra, *LQG]))


def test_the_stage_refuses_rigid_arms():
    rigid = prepare(paper_scenario("table4_dm"))
    with pytest.raises(ScenarioError, match=re.escape("set plant.bending_hz > 0")):
        VIBRATION["composite"]().build(rigid)


def test_gains_that_do_not_hold_along_the_reference_are_refused_in_one_line():
    five_bar = CASES[0]
    sc = paper_scenario("table4_dm", [*five_bar.overrides, "trajectory.peak_g=15.0", "plant.tau_max=20.0",
                                      *BENT, *LQG])
    with pytest.raises(ScenarioError, match=r"leave the Kalman filter unstable at t = [0-9.]+ s") as err:
        prepare(sc)
    assert "\n" not in str(err.value)


def test_the_regulator_and_the_estimator_are_stable_along_the_reference():
    d = composite_design(VIBRATION["composite"](), prepare(cycle(20.0)))
    c = np.ix_(d["ctrl"], d["ctrl"])
    assert np.max(np.abs(np.linalg.eigvals(d["Phi"][c] - d["Gam"][d["ctrl"]] @ d["K"]))) < 1.0
    est = (np.eye(d["Phi"].shape[0]) - d["L"] @ d["C"]) @ d["Phi"]
    assert np.max(np.abs(np.linalg.eigvals(est))) <= d["radii"]["estimator"] < 1.0
    # every mechanical coordinate is fed back: tip angles, rates, modal deflections and their rates
    assert d["K"].shape == (2, 8) and np.all(np.abs(d["K"]) > 0.0)


def test_the_kalman_filter_tracks_the_arms_bending_that_the_encoders_do_not_see():
    run = simulate(cycle(20.0, LQG))
    names = run.meta["vibration_state_names"]
    eta_hat = run["vibration_state"][:, [names.index("eta1_1_hat"), names.index("eta2_1_hat")]]
    eta = run["eta"]
    err = eta_hat[20:] - eta[20:]  # the logged estimate is the corrected one, at the same instant
    assert np.sqrt(np.mean(err**2)) < 0.01 * np.sqrt(np.mean((eta[20:] - eta[20:].mean(axis=0)) ** 2))


@pytest.mark.parametrize("extra", [
    [],
    ["plant.payload=1.0"],  # a model error: the accelerometer's innovation corrects it
    ["plant.bending_modes=2", "plant.substeps=8"],
    ["plant.current_loop_hz=1000"],
    ['safety.in_simulation="act"'],  # the supervisor limits the torque's steps: the filter follows
    ["sensor.accelerometer_range=50"],  # clipped readings are left out of the correction
], ids=["nominal", "payload", "two-modes", "current-loop", "supervisor-acts", "accelerometer-clips"])
def test_the_flexibility_aware_lqg_cuts_the_residual_vibration_by_four_fifths_and_settles(extra):
    none, lqg = simulate(cycle(20.0, extra)), simulate(cycle(20.0, [*extra, *LQG]))
    r0 = none.metrics()["residual_oscillation"]["platform_x_mm"]
    r1 = lqg.metrics()["residual_oscillation"]["platform_x_mm"]
    assert r1["peak_to_peak"] < 0.2 * r0["peak_to_peak"]
    assert r1["settling_time_s"] < np.diff(lqg.meta["dwell_windows"][-1])[0]
    assert max(lqg.metrics()["peak_abs_torque_Nm"]) <= 500.0
    stop = max(abs(v) for v in lqg.metrics()["true"]["stop_point_errors_mm"]["x"])
    assert stop < 0.25  # mm: the platform stops where it should, not 5 mm off as with DM + HGO


def test_the_reference_low_pass_smooths_the_torque_s_steps():
    sharp = simulate(cycle(20.0, LQG))
    smooth = simulate(cycle(20.0, [*LQG, "vibration.reference_hz=100"]))
    step = [np.abs(np.diff(r["tau"], axis=0)).max() for r in (sharp, smooth)]
    assert step[1] < 0.6 * step[0]
    assert _p2p(smooth) < 0.2 * _p2p(simulate(cycle(20.0)))
