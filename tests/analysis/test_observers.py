"""Observer analysis: the measured frequency responses match the known ones."""

import numpy as np
import pytest

from pkmctl.analysis.observers import frequency_response, resolution_study
from pkmctl.observers import FiniteDifference, HighGain, Kalman, LeadLag
from pkmctl.robots import Par2
from pkmctl.trajectory import PickAndPlace, sample_reference

ROBOT = Par2()
TS = 5e-4


def test_backward_difference_matches_its_closed_form():
    # H(e^{jωT}) = (1 − e^{−jωT})/T = (2/T) sin(ωT/2) e^{j(π/2 − ωT/2)}
    f = np.array([2.5, 50.0, 400.0])
    r = frequency_response(FiniteDifference(), ROBOT, TS, f)
    w = 2 * np.pi * f
    np.testing.assert_allclose(r["gain"], 2 / TS * np.sin(w * TS / 2) / w, rtol=1e-6)
    np.testing.assert_allclose(r["delay_ms"], 1e3 * TS / 2, rtol=1e-6)


def test_lead_lag_lags_by_its_time_constant_at_low_frequency():
    r = frequency_response(LeadLag(tau_1=0.001), ROBOT, TS, np.array([1.0, 2.5]))
    np.testing.assert_allclose(r["delay_ms"], 1.0, rtol=0.05)
    np.testing.assert_allclose(r["gain"], 1.0, atol=1e-3)


def test_every_observer_is_a_differentiator_at_low_frequency():
    for obs in (Kalman(), HighGain()):
        r = frequency_response(obs, ROBOT, TS, np.array([0.5]))
        assert r["gain"][0] == pytest.approx(1.0, abs=0.02)


def test_finer_encoders_reduce_the_error_of_the_raw_difference():
    ref = sample_reference(PickAndPlace(peak_g=15, cycles=1), ROBOT, TS)
    r = resolution_study(FiniteDifference(), ROBOT, ref, TS, [512, 8192, 2**20])
    assert r["rms_rad_s"][0] > r["rms_rad_s"][1] > r["rms_rad_s"][2]
