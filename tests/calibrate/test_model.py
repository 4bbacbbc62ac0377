"""The output-error model's parametric bootstrap replicates
(:meth:`pkmctl.calibrate.model.Model.replicate`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.calibrate.conftest import robot_log


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """The model of a one-cycle log of the tests' "real robot", with two parameters."""
    from pkmctl.calibrate.calibration import _model_of
    from pkmctl.calibrate.logs import load_calibration_log
    from pkmctl.calibrate.parameters import parse_parameter

    path = tmp_path_factory.mktemp("replicate") / "log.npz"
    robot_log(path, extra=["trajectory.cycles=1"], seed=3)
    log = load_calibration_log(path)
    params = [parse_parameter(t, log.data, log.n_motors) for t in ("plant.coulomb=0:20", "delay=0:4")]
    return _model_of([log], params)


def test_a_replicate_is_the_log_simulated_at_the_values_as_it_was_recorded(model):
    """Quantized like the log, with the noise estimated from it and a seed of its own; the model that
    fits it is the same model with its own noise reseeded."""
    from pkmctl import simulate
    from pkmctl.calibrate.model import REPLICA_SEED, model_data
    from pkmctl.scenario import scenario_from_dict

    values = [3.0, 1.2]
    rep = model.replicate(values, 2)
    recorded = dict(model.recorded[0])
    assert recorded["sensor.seed"] == 3 + REPLICA_SEED
    assert recorded["sensor.noise_counts"] == pytest.approx(0.6, rel=0.25)  # estimated from the log
    settings = [("sensor.noise_counts", recorded["sensor.noise_counts"]),
                ("sensor.seed", 3 + REPLICA_SEED + 2)]
    data = model_data(model.datas[0], model.params, values, 2, settings=settings)
    by_hand = simulate(scenario_from_dict(data))
    assert by_hand.meta["scenario"]["sensor"]["quantize"] is True
    for name, y in rep.measured[0].items():
        sim = np.asarray(by_hand.signals[name], dtype=float)
        np.testing.assert_array_equal(y, (sim[:, None] if sim.ndim == 1 else sim)[: y.shape[0]])
        assert y.shape == model.measured[0][name].shape
    assert rep.settings == model.reseeded(2).settings and rep.settings != model.settings
    assert rep.sigmas is model.sigmas  # weighted as the log is


def test_two_replicates_draw_two_realisations_of_the_logs_noise(model):
    one, two = model.replicate([3.0, 1.2], 1), model.replicate([3.0, 1.2], 2)
    assert not np.array_equal(one.measured[0]["q_m"], two.measured[0]["q_m"])
    # rad: noise, not another motion
    assert np.abs(one.measured[0]["q_m"] - two.measured[0]["q_m"]).max() < 1e-3


def test_a_model_that_does_not_know_how_its_logs_were_recorded_has_no_replicate(model):
    assert dataclasses.replace(model, recorded=None).replicate([3.0, 1.2], 1) is None
