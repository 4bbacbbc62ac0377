"""``pkmctl bench --rt``: a short run against the simulated robot writes the timing table and its JSON;
bad options are one line and exit 2 with nothing written."""

import json
import os
import subprocess
import sys

import pytest

from pkmctl import load_scenario
from pkmctl.bench.realtime import MOTION
from tests.cli_server import pkmctl

CLI = [sys.executable, "-m", "pkmctl.cli"]


@pytest.mark.slow
def test_rt_bench_measures_every_period_of_the_experiment(tmp_path):
    res = subprocess.run([*CLI, "bench", "--rt", "--duration", "0.5", "--transports", "shm", "--pacing",
                          "fifo", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "rt_timing.json").read_text())
    cycle = load_scenario("table4_dm", list(MOTION)).trajectory.cycle_time
    periods = round(report["cycles"] * cycle / 5e-4)
    assert report["cycles"] * cycle >= 0.5 > (report["cycles"] - 1) * cycle
    (run,) = report["runs"]
    assert (run["transport"], run["pacing"], run["outcome"]) == ("shm", "fifo", "completed"), run
    assert run["periods"] == periods and 0 <= run["missed_deadlines"] <= periods
    for what in ("lateness", "compute", "io"):
        s = run[what]
        assert 0 <= s["p50_us"] <= s["p99_us"] <= s["p99_9_us"] <= s["max_us"], (what, s)
    assert run["compute"]["p50_us"] > 0 and run["robot"]["periods"] > periods
    assert 0 < report["kernel_compute"]["per_period_ns_median"] < 1e5
    table = (tmp_path / "rt_timing.md").read_text()
    assert f"| shm | SCHED_FIFO, sleep + spin | {periods} |" in table and table.strip() in res.stdout
    assert report["floor"] and all(f["duration_s"] >= 0.5 for f in report["floor"])
    assert "Machine floor" in table


@pytest.mark.slow
def test_rt_bench_over_the_virtual_ethercat_link(tmp_path):
    from pkmctl.hardware.ethercat_slave.netns import unavailable

    if (reason := unavailable()) is not None:
        pytest.skip(f"no virtual EtherCAT link: {reason}")
    res = subprocess.run([*CLI, "bench", "--rt", "--duration", "0.5", "--transports", "ethercat", "--pacing",
                          "fifo", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    (run,) = json.loads((tmp_path / "rt_timing.json").read_text())["runs"]
    assert (run["transport"], run["outcome"]) == ("ethercat", "completed"), run
    service = run["robot"]["frame_service_us"]
    assert service["frames"] >= run["periods"] and 0 < service["p50"] <= service["max"]
    table = (tmp_path / "rt_timing.md").read_text()
    assert "| ethercat | SCHED_FIFO, sleep + spin |" in table and "Virtual EtherCAT drives" in table


def test_a_configuration_leaves_the_scheduler_and_the_cpus_as_it_found_them():
    """What a session sets for its run (``SCHED_FIFO``, one CPU) does not outlive its configuration:
    the next one, and the processes it starts (its robot, its live stream's server), begin on the
    normal scheduler and on every CPU, whatever the one before asked for."""
    from pkmctl.bench.realtime import _restored

    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    with _restored():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            pytest.skip("SCHED_FIFO refused to this process")
        os.sched_setaffinity(0, {min(before[1])})
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before


@pytest.mark.parametrize(("args", "message"), [
    (["--transports", "tcp"], "--transports: unknown value 'tcp' (known: shm, udp, ethercat)"),
    (["--pacing", "nap"], "--pacing: unknown value 'nap' (known: sleep, busy, fifo)"),
    (["--duration", "0"], "duration"),
])
def test_bad_rt_bench_options_are_one_line(tmp_path, args, message):
    out = tmp_path / "out"
    res = pkmctl("bench", "--rt", *args, "--out", str(out), timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and message in res.stderr, res.stderr
    assert not out.exists()


def test_the_steady_rate_leaves_out_the_start_up_and_the_outputs():
    from pkmctl.bench.loop import PERIODS_PER_RUN, steady_rate

    # two workers start in 2 s, then finish a 16-run chunk every 0.1 s in turn; outputs take 1 s
    marks = [(0.0, 0)] + [(2.0 + 0.1 * i, 16 * (i + 1)) for i in range(20)]
    res = steady_rate(marks, 0.0, 2.0 + 0.1 * 19 + 1.0, workers=2)
    assert res["steady_periods_per_s"] == pytest.approx(16 * PERIODS_PER_RUN / 0.1)
    assert res["start_up_s"] == pytest.approx(2.0) and res["outputs_s"] == pytest.approx(1.0)
    assert steady_rate(marks[:3], 0.0, 3.0, workers=2) == {}  # too few chunks to say


def test_the_batch_ratios_divide_by_the_lower_loop_cost(tmp_path):
    res = subprocess.run([*CLI, "bench", "--json", "--no-compile", "--repeats", "3", "--batch-runs", "32",
                          "--modes", "serial"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    both = (report["per_period_us_median"], report["per_period_us_after_batches"])
    assert report["loop_cost_us"] == min(both) and 0 < min(both) < 100
    (batch,) = report["batch"]
    assert batch["mode"] == "serial" and batch["runs"] == 32 and batch["periods_per_s"] > 0
