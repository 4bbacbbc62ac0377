"""The calibration's other paths: ``--validate``, the accelerometer's residuals, the restart from the
journal (in process and after a real Ctrl-C), a Dask cluster on loopback giving the local result."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from tests.calibrate.conftest import interrupted_then_resumed, robot_log

ONE_CYCLE = ["trajectory.cycles=1"]
COULOMB = ["plant.coulomb=[3.3]", "sensor.noise_counts=0.6"]
"""A one-parameter truth: Coulomb friction 3.3 N·m on the rigid plant (the prior has none)."""


@pytest.fixture(scope="module")
def coulomb_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("coulomb") / "dm.npz"
    robot_log(path, extra=ONE_CYCLE, truth=COULOMB, nominal=[])
    return path


def test_validate_predicts_a_log_the_fit_never_saw(coulomb_log, tmp_path):
    """The validation log (PD at 15 G, not DM at 20 G) is predicted better after the fit than
    before, and its figures are those of a run with the calibrated value."""
    from pkmctl.calibrate.calibration import calibrate

    other = tmp_path / "pd.npz"
    robot_log(other, scenario="table4_pd", extra=[*ONE_CYCLE, "trajectory.peak_g=15"], truth=COULOMB,
              nominal=[], seed=3)
    cal = calibrate([coulomb_log], params=["plant.coulomb=0:20", "delay=0:2"], validate=other, points=8,
                    noise_seeds=0)
    assert abs(cal.value[0] - 3.3) < 0.1 * 3.3
    v = cal.validation
    assert v["log"] == str(other)
    for col in ("q_m.1", "q_m.2", "tau.1", "tau.2"):
        assert v["after"][col]["nrmse"] < v["before"][col]["nrmse"], col
    assert v["after"]["tau.1"]["vaf_percent"] > 90.0


def test_the_accelerometers_residuals_join_the_fit(tmp_path):
    """With the platform accelerometer logged, its signal is fitted beside the encoders and the
    torques, weighted by its own noise level, and reported; the arms' bending frequency (55 Hz; the
    log's scenario says 40 Hz) is recovered. Its cost has a local minimum every 2.5–3.5 Hz over this
    0.4 s log, and the basin of the truth is 0.7 Hz wide: no start of the global stage falls in it
    (a fit over the whole log alone ended at 48.6 Hz), the fit continued over growing horizons does."""
    from pkmctl.calibrate.calibration import calibrate

    acc = ["plant.bending_hz=55", "sensor.accelerometer=true", "sensor.noise_counts=0.6"]
    path = tmp_path / "acc.npz"
    robot_log(path, extra=[*ONE_CYCLE, "plant.substeps=2"], truth=acc,
              nominal=["plant.bending_hz=40", "sensor.accelerometer=true"])
    cal = calibrate([path], params=["plant.bending_hz=20:120"], points=8, noise_seeds=0)
    log = cal.logs[0]
    assert log.signals["y_aux"].shape == (log.samples, 2)
    assert cal.sigmas[0]["y_aux"].shape == (2,) and np.all(cal.sigmas[0]["y_aux"] > 0)
    before, after = cal.figures["before"][str(path)], cal.figures["after"][str(path)]
    assert {"y_aux.1", "y_aux.2"} <= set(after)
    assert after["y_aux.1"]["nrmse"] < before["y_aux.1"]["nrmse"]
    assert abs(cal.value[0] - 55.0) < 0.01 * 55.0


def test_a_restart_reads_the_journal_and_gives_the_same_result(coulomb_log, tmp_path):
    """A calibration whose journal lost its last candidates evaluates only those again, and ends
    where the uninterrupted one did."""
    from pkmctl.calibrate.calibration import calibrate

    journal = tmp_path / "journal"
    params = ["plant.coulomb=0:20"]
    first = calibrate([coulomb_log], params=params, points=8, journal_dir=journal, noise_seeds=0)
    lines = (journal / "global.jsonl").read_text().splitlines()
    assert len(lines) == first.fit.global_points and first.fit.resumed == 0
    (journal / "global.jsonl").write_text("\n".join(lines[:5]) + "\n" + lines[5][:7])  # a torn line too
    again = calibrate([coulomb_log], params=params, points=8, journal_dir=journal, noise_seeds=0)
    assert again.fit.resumed == 5
    np.testing.assert_array_equal(again.value, first.value)
    assert len((journal / "global.jsonl").read_text().splitlines()) >= first.fit.global_points



@pytest.mark.slow
def test_the_command_interrupted_by_ctrl_c_resumes_from_its_journal(coulomb_log, tmp_path):
    """A real ``pkmctl calibrate`` process, interrupted once its journal holds candidates, then run
    again: it reports them resumed and writes the result of an uninterrupted run."""
    out = tmp_path / "cal"
    args = [sys.executable, "-c", "from pkmctl.entry import main; main()", "calibrate", str(coulomb_log),
            "--param", "plant.coulomb=0:20", "--points", "8", "--out"]
    record, other = interrupted_then_resumed(args, out, tmp_path / "fresh", timeout=600)
    assert [p["value"] for p in record["parameters"]] == [p["value"] for p in other["parameters"]]


@pytest.mark.slow
def test_a_dask_cluster_on_loopback_gives_the_local_result(coulomb_log):
    """The same calibration on a Dask LocalCluster (one worker process, loopback, ``scheduler=``) as
    in this process, with one noise replicate: the same estimate and interval, bit for bit."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from pkmctl.calibrate.calibration import calibrate

    params = ["plant.coulomb=0:20"]
    local = calibrate([coulomb_log], params=params, points=8, noise_seeds=1)
    env = {"DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:
            remote = calibrate([coulomb_log], params=params, points=8, scheduler=cluster.scheduler_address,
                               noise_seeds=1)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    np.testing.assert_array_equal(remote.value, local.value)
    np.testing.assert_array_equal(remote.interval, local.interval)
    assert remote.fit.cost == local.fit.cost and remote.fit.replicates_run == local.fit.replicates_run == 1
