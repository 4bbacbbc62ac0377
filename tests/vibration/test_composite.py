"""The section 7.3 flexibility-aware LQG: its refusals, its design, its Kalman filter and the cut it makes."""

import re

import numpy as np
import pytest

from pkmctl.errors import ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.vibration_control import scenario as cycle
from pkmctl.loop import prepare, simulate
from pkmctl.vibration import VIBRATION
from pkmctl.vibration.composite import composite_design

LQG = ['vibration.kind="composite"']


def _residual(run):
    return run.metrics()["residual_oscillation"]["platform_x_mm"]


@pytest.mark.parametrize("extra, words", [
    (["sensor.accelerometer=true"], "set plant.bending_hz"),
    (["plant.bending_hz=40", "plant.substeps=4", 'plant.model="flexible"', "sensor.accelerometer=true"],
     'plant.model = "rigid"'),
    (["plant.bending_hz=40", "plant.substeps=4"], "sensor.accelerometer = true"),
])
def test_a_robot_the_design_cannot_model_or_measure_is_refused(extra, words):
    with pytest.raises(ScenarioError, match=re.escape(words)):
        prepare(paper_scenario("table4_dm", [*extra, *LQG]))


def test_the_regulator_and_the_estimator_are_stable_at_the_design_point():
    d = composite_design(VIBRATION["composite"](), prepare(cycle(20.0)))
    c = np.ix_(d["ctrl"], d["ctrl"])
    assert np.max(np.abs(np.linalg.eigvals(d["Phi"][c] - d["Gam"][d["ctrl"]] @ d["K"]))) < 1.0
    est = (np.eye(d["Phi"].shape[0]) - d["L"] @ d["C"]) @ d["Phi"]
    assert np.max(np.abs(np.linalg.eigvals(est))) < 1.0
    # every mechanical coordinate is fed back: tip angles, rates, modal deflections and their rates
    assert d["K"].shape == (2, 8) and np.all(np.abs(d["K"]) > 0.0)


@pytest.fixture(scope="module")
def runs():
    return simulate(cycle(20.0)), simulate(cycle(20.0, LQG))


def test_the_kalman_filter_tracks_the_arms_bending_that_the_encoders_do_not_see(runs):
    _, run = runs
    names = run.meta["vibration_state_names"]
    eta_hat = run["vibration_state"][:, [names.index("eta1_1_hat"), names.index("eta2_1_hat")]]
    eta = run["eta"]
    err = eta_hat[20:] - eta[20:]
    assert np.sqrt(np.mean(err**2)) < 0.05 * np.sqrt(np.mean((eta[20:] - eta[20:].mean(axis=0)) ** 2))


def test_the_flexibility_aware_lqg_cuts_the_residual_vibration_by_four_fifths_and_settles(runs):
    none, lqg = runs
    r0, r1 = _residual(none), _residual(lqg)
    assert r1["peak_to_peak"] < 0.2 * r0["peak_to_peak"]
    assert r1["settling_time_s"] < np.diff(lqg.meta["dwell_windows"][-1])[0]
    assert max(lqg.metrics()["peak_abs_torque_Nm"]) <= 500.0
    stop = max(abs(v) for v in lqg.metrics()["true"]["stop_point_errors_mm"]["x"])
    assert stop < 0.1  # mm: the platform stops where it should, not 5 mm off as with DM + HGO
