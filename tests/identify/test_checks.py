"""The plausibility checks of an identification and the Newey–West covariance, on constructed cases."""

import dataclasses
import math

import numpy as np
import pytest

from pkmctl.identify.checks import FIT_ERROR_MAX, TORQUE_SHARE_MAX, Z95, plausibility
from pkmctl.identify.hac import hac_covariance, newey_west_lags
from pkmctl.identify.identification import CrossValidation
from tests.identify.test_idim import reference_identification


def _with(result, name, theta=None, std=None, share=None):
    """``result`` with parameter ``name`` set to ``theta`` ± ``std`` (and its torque share)."""
    i = result.names.index(name)
    values = {"theta": result.theta.copy(), "std": result.std.copy(), "torque_std": result.torque_std.copy()}
    for key, value in (("theta", theta), ("std", std), ("torque_std", share)):
        if value is not None:
            values[key][i] = value
    return dataclasses.replace(result, **values)


def _fit(overall):
    return CrossValidation(np.array([overall, overall]), overall, np.array([1.0, 1.0]), 100)


def test_a_good_identification_passes_every_check():
    result = reference_identification()
    checks = plausibility(result, _fit(0.001))
    assert checks.usable and not checks.zeroed, checks.problems
    np.testing.assert_array_equal(checks.written(result), result.theta)


@pytest.mark.parametrize(("name", "theta", "std", "words"), [
    ("I_a1", -0.125, 0.01, "is not positive"),          # a negative inertia
    ("M_tot", 0.0, 0.01, "is not positive"),             # a massless platform
    ("M_tot", 0.006, 0.02, "95 % interval reaches 0"),   # positive, but the data cannot tell it from 0
    ("f_c2", -1.0, 0.2, "negative beyond its uncertainty"),
    ("M_g", -5.0, 1.0, "negative beyond its uncertainty"),
    ("f_v1", math.nan, 0.01, "not finite"),
    ("I_a2", 0.209, math.inf, "not finite"),
])
def test_physically_impossible_or_undetermined_estimates_are_problems(name, theta, std, words):
    result = _with(reference_identification(), name, theta, std)
    checks = plausibility(result, _fit(0.001))
    assert not checks.usable
    assert len(checks.problems) == 1 and name in checks.problems[0] and words in checks.problems[0]


def test_a_negative_friction_within_its_uncertainty_is_written_as_zero():
    result = _with(reference_identification(), "f_c1", -0.002, 0.004)
    checks = plausibility(result, _fit(0.001))
    assert checks.usable and checks.zeroed == ("f_c1",) and "consistent with 0" in checks.notes[0]
    written = checks.written(result)
    assert written[result.names.index("f_c1")] == 0.0
    assert np.count_nonzero(written != result.theta) == 1


def test_a_parameter_whose_torque_is_not_pinned_down_is_a_problem_whatever_its_value():
    result = reference_identification()
    i = result.names.index("M_g")
    share = 1.01 * TORQUE_SHARE_MAX / Z95
    bad = _with(result, "M_g", share=share)
    assert not plausibility(bad, _fit(0.001)).usable
    assert "not determined" in plausibility(bad, _fit(0.001)).problems[0]
    assert plausibility(_with(result, "M_g", share=0.99 * TORQUE_SHARE_MAX / Z95), _fit(0.001)).usable
    assert result.torque_std[i] * Z95 < 0.05 * TORQUE_SHARE_MAX      # the reference is far inside (1.2 %)


def test_a_fit_error_above_the_threshold_is_a_problem():
    result = reference_identification()
    assert plausibility(result, _fit(0.99 * FIT_ERROR_MAX)).usable
    checks = plausibility(result, _fit(1.0))
    assert not checks.usable and "100 % RMS" in checks.problems[0]
    assert not plausibility(result, _fit(math.nan)).usable


def _ar1(rng, n, rho):
    e = np.empty(n)
    e[0] = rng.normal()
    for k in range(1, n):
        e[k] = rho * e[k - 1] + math.sqrt(1 - rho**2) * rng.normal()
    return e


@pytest.mark.parametrize("rho", [0.0, 0.6])
def test_newey_west_covariance_matches_the_spread_of_estimates_with_correlated_residuals(rho):
    """OLS on a slowly varying regressor with AR(1) residuals: the textbook covariance is too small by
    about (1 + ρ)/(1 − ρ) = 4 at ρ = 0.6; Newey–West's is within 30 % of the Monte Carlo spread."""
    rng = np.random.default_rng(0)
    T = 400
    t = np.arange(T)
    X = np.c_[np.ones(T), np.sin(2 * np.pi * t / 200), np.cos(2 * np.pi * t / 150)]
    estimates, hac, textbook = [], [], []
    for _ in range(1500):  # the spread's own standard error: √(2/1500) ≈ 4 %
        e = _ar1(rng, T, rho)
        theta = np.linalg.lstsq(X, e, rcond=None)[0]
        res = e - X @ theta
        estimates.append(theta)
        hac.append(np.diag(hac_covariance(X, res, t, T, lags=20)))
        textbook.append(np.diag(np.linalg.inv(X.T @ X)) * (res @ res) / (T - 3))
    spread = np.var(estimates, axis=0)
    np.testing.assert_allclose(np.mean(hac, axis=0) / spread, 1.0, atol=0.3)
    if rho > 0:
        assert np.all(np.mean(textbook, axis=0) < 0.5 * spread)
    else:
        np.testing.assert_allclose(np.mean(textbook, axis=0) / spread, 1.0, atol=0.2)


def test_newey_west_lags_grow_slowly_with_the_record():
    assert [newey_west_lags(n) for n in (1, 100, 500, 10_000)] == [1, 4, 5, 11]
