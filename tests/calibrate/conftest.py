"""A simulated "real robot" for the calibration tests, and its logs.

The truth: Par2 on the flexible plant with five unknowns at values used nowhere else in the suite
(transmission at 41.7 Hz with a damping ratio of 0.062, Coulomb friction 3.3 N·m on both motors,
a current loop of 410 Hz, an actuation delay of 1.43 periods), 0.6 counts of encoder noise and the
encoders' quantization. Its logs carry the **nominal** scenario in their metadata (the flexible
plant at its defaults, ideal drives, no delay, no friction), as a robot's logs carry what the user
believed: that is the deliberately wrong start. The truth signals of the simulation are removed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

TRUTH = {
    "plant.f_n": 41.7,
    "plant.zeta": 0.062,
    "plant.coulomb": 3.3,
    "plant.current_loop_hz": 410.0,
    "delay": 1.43,
}
TRUTH_KEYS = [
    "plant.model=flexible",
    "plant.f_n=41.7",
    "plant.zeta=0.062",
    "plant.coulomb=[3.3]",
    "plant.current_loop_hz=410",
    "plant.delay_samples=1",
    "plant.compute_delay=0.43",
    "sensor.noise_counts=0.6",
]
NOMINAL_KEYS = ["plant.model=flexible"]
FIVE = ["plant.f_n", "plant.zeta", "plant.coulomb=0:20", "delay=0:4", "plant.current_loop_hz=50:700"]
"""The five unknowns (bounds of the stiffness and damping from the schema)."""
TRUTH_ONLY = ("q", "qdot", "x", "X_true", "e_X_true", "theta_m", "theta_m_dot")


def robot_log(path, scenario="table4_dm", extra=(), seed=0, truth=TRUTH_KEYS, nominal=NOMINAL_KEYS):
    """Simulate the truth on ``scenario`` (with ``extra`` overrides, encoder seed ``seed``) and save it
    at ``path`` as a robot would log it: the nominal scenario in its metadata, no truth signals.

    Returns
    -------
    Run
        The truth's run (with its truth signals).
    """
    from pkmctl import load_scenario, simulate
    from pkmctl.run import Run
    from pkmctl.scenario import load_scenario_data, scenario_from_dict

    run = simulate(load_scenario(scenario, [*truth, *extra, f"sensor.seed={seed}"]))
    data, _ = load_scenario_data(scenario, [*nominal, *extra, f"sensor.seed={seed}"])
    meta = {**run.meta, "scenario": scenario_from_dict(data).to_dict()}
    Run({k: v for k, v in run.signals.items() if k not in TRUTH_ONLY}, meta).save(path)
    return run


@pytest.fixture(scope="session")
def real_log(tmp_path_factory):
    """The Table 4 DM cycle (20 G, 3 cycles, 1.2 s) on the truth, seed 0."""
    path = tmp_path_factory.mktemp("logs") / "real_dm.npz"
    robot_log(path)
    return path


@pytest.fixture(scope="session")
def five(real_log):
    """The five unknowns calibrated from the one log (without the noise replicates: the tests of them
    check the estimate, not its interval)."""
    from pkmctl.calibrate.calibration import calibrate

    return calibrate([real_log], params=FIVE, noise_seeds=0)


def _default_sigint():
    """In the child before exec: SIGINT at its default, so that Python turns it into KeyboardInterrupt
    (a shell's background job starts with SIGINT ignored, which the child would inherit)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupted_then_resumed(args: list, out, fresh, timeout: float) -> tuple[dict, dict]:
    """A real ``pkmctl calibrate`` (``args``, ending with ``--out``) into ``out``, interrupted by SIGINT
    once its journal holds candidates and run again there, then run afresh into ``fresh``; the two
    ``calibration.json`` records. Checked: the interrupted run wrote no result, the resumed one reports
    candidates resumed, the fresh one none (skipped when the run ends before it can be interrupted)."""
    proc = subprocess.Popen([*args, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    journal = out / "journal" / "global.jsonl"
    end = time.time() + 600
    while proc.poll() is None and time.time() < end and not (journal.exists() and journal.read_text()):
        time.sleep(0.05)
    interrupted = proc.poll() is None
    if interrupted:
        proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=300)
    if not interrupted:
        pytest.skip("the calibration finished before it could be interrupted")
    assert not (out / "calibration.json").exists()
    done = subprocess.run([*args, str(out)], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "calibration.json").read_text())
    assert record["resumed_points"] >= 1
    again = subprocess.run([*args, str(fresh)], capture_output=True, text=True, timeout=timeout)
    assert again.returncode == 0, again.stderr
    other = json.loads((fresh / "calibration.json").read_text())
    assert other["resumed_points"] == 0
    return record, other
