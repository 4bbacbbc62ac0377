"""Run: signals, metrics, save/load, DataFrame export."""

import numpy as np
import pytest

from pkmctl.loop import simulate
from pkmctl.metrics import stop_point_errors
from pkmctl.run import Run
from pkmctl.scenario import Scenario


@pytest.fixture(scope="module")
def run():
    return simulate(Scenario())


def test_save_load_round_trip(run, tmp_path):
    path = run.save(tmp_path / "r.npz")
    back = Run.load(path)
    assert back.meta == run.meta
    for k, v in run.signals.items():
        np.testing.assert_array_equal(back[k], v)
    assert back.metrics() == run.metrics()


def test_refuses_to_write_non_finite_signals(run, tmp_path):
    bad = Run({**run.signals, "q": np.full_like(run["q"], np.nan)}, run.meta)
    with pytest.raises(ValueError, match="non-finite"):
        bad.save(tmp_path / "bad.npz")
    assert not list(tmp_path.iterdir())


def test_dataframe_has_one_column_per_channel(run):
    df = run.to_dataframe()
    assert len(df) == run["t"].size
    assert {"q[0]", "q[1]", "tau[0]", "e_X_measured[1]"} <= set(df.columns)


def test_task_space_errors_are_from_measured_joints(run):
    np.testing.assert_allclose(run["e_X_measured"], run["X_d"] - run["X_measured"])
    assert not np.allclose(run["X_measured"], run["X_true"], atol=1e-9)  # quantization shows


def test_stop_point_metric_takes_signed_extreme_per_window():
    t = np.arange(0, 1, 0.1)
    err = np.zeros((10, 2))
    err[1, 0], err[2, 0], err[6, 0] = 0.003, -0.005, 0.004
    windows = np.array([[0.05, 0.35], [0.55, 0.65]])
    out = stop_point_errors(t, err, windows)
    assert out["x"] == pytest.approx([-5.0, 4.0])


def test_metrics_report_the_requested_and_measured_acceleration(run):
    m = run.metrics()
    assert m["peak_g_requested"] == 20.0
    assert 19.99 < m["peak_g_reference"] <= 20.0
    assert m["gains_at"] == "motor"
