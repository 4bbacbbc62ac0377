"""The machine's latency floor: a clock-reading loop counts the time it loses its CPU, and a real stall
(the process stopped by a signal) is measured at its length."""

import json
import signal
import subprocess
import sys
import time

import pytest

from pkmctl.runtime.latency import THRESHOLDS_US, spin_floor

PROGRAM = ("import json, sys; from pkmctl.runtime.latency import spin_floor; spin_floor(0.01); "
           "print('ready', flush=True); print(json.dumps(spin_floor(float(sys.argv[1]))))")


def test_the_gap_counts_fall_with_the_threshold_and_cover_the_duration():
    f = spin_floor(0.2)
    counts = [f["gaps_over_us"][str(us)]["count"] for us in THRESHOLDS_US]
    assert counts == sorted(counts, reverse=True)
    assert 0.2 <= f["duration_s"] < 0.3 and f["reads"] > 1000
    assert (f["max_gap_us"] >= 1000) == (counts[-1] > 0) and f["max_gap_us"] > 0  # a read takes time
    one = f["gaps_over_us"]["100"]
    assert one["per_1e4_periods"] == pytest.approx(one["count"] / (f["duration_s"] / 5e-4) * 1e4)


def test_a_stopped_process_is_a_gap_of_the_stop_s_length():
    proc = subprocess.Popen([sys.executable, "-c", PROGRAM, "3.0"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)
        proc.send_signal(signal.SIGSTOP)
        time.sleep(0.2)
        proc.send_signal(signal.SIGCONT)
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    f = json.loads(out)
    assert 150_000 <= f["max_gap_us"] < 2_000_000, f
    assert f["gaps_over_us"]["1000"]["count"] >= 1


def test_a_duration_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="positive"):
        spin_floor(0.0)
    with pytest.raises(ValueError, match="positive"):
        spin_floor(0.1, period=0.0)
