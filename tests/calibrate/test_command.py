"""``pkmctl calibrate`` refuses bad input in one line, exit code 2, writing nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.cli_server import pkmctl


def _refused(args, out, *words):
    res = pkmctl("calibrate", *map(str, args), "--out", str(out), timeout=300)
    assert res.returncode == 2, (res.returncode, res.stderr)
    lines = [line for line in res.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists()
    return lines[0]


def _rewrite(src, dst, change):
    """The arrays of run file ``src`` changed by ``change(dict)`` and written to ``dst`` as NumPy does."""
    with np.load(src) as f:
        arrays = {k: f[k] for k in f.files}
    change(arrays)
    np.savez_compressed(dst, **arrays)


def test_a_log_with_a_gap_is_refused(real_log, tmp_path):
    def gap(a):
        n = a["t"].shape[0]
        keep = np.r_[0 : n // 2, n // 2 + 3 : n]
        for k in list(a):
            if k != "__meta__" and a[k].ndim >= 1 and a[k].shape[0] == n:
                a[k] = a[k][keep]

    _rewrite(real_log, tmp_path / "gap.npz", gap)
    _refused([tmp_path / "gap.npz"], tmp_path / "out", "gap")


def test_a_log_with_nan_samples_is_refused(real_log, tmp_path):
    def nan(a):
        a["tau"] = a["tau"].copy()
        a["tau"][100, 0] = np.nan

    _rewrite(real_log, tmp_path / "nan.npz", nan)
    _refused([tmp_path / "nan.npz"], tmp_path / "out", "non-finite")


def test_a_truncated_log_is_refused(real_log, tmp_path):
    data = real_log.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    _refused([tmp_path / "cut.npz"], tmp_path / "out", "cut.npz")


def test_a_log_that_ends_in_a_stop_is_refused_as_identify_refuses_it(real_log, tmp_path):
    """A run the supervisor stopped (in simulation here), or a robot session that did not complete: its
    data after the trip are the stop's, which no candidate model's simulation of the run makes."""
    from pkmctl import load_scenario, simulate

    stopped = tmp_path / "stopped.npz"
    simulate(load_scenario("table4_dm", ['safety.in_simulation="act"', "safety.v_max=5"])).save(stopped)
    _refused([stopped], tmp_path / "out", "supervisor stopped this run", "end in a stop")
    _refused([real_log, "--validate", stopped], tmp_path / "out", "supervisor stopped this run")

    def session_stopped(a):
        meta = json.loads(str(a["__meta__"]))
        a["__meta__"] = np.array(json.dumps({**meta, "outcome": "stopped"}))

    _rewrite(real_log, tmp_path / "session.npz", session_stopped)
    _refused([tmp_path / "session.npz"], tmp_path / "out", "did not complete", "'stopped'")


def test_an_out_where_a_file_stands_is_refused_as_every_command_refuses_it(real_log, tmp_path):
    (tmp_path / "f.toml").write_text("x = 1\n")
    res = pkmctl("calibrate", str(real_log), "--out", str(tmp_path / "f.toml"), timeout=300)
    want = f"pkmctl: error: --out {tmp_path / 'f.toml'} exists and is not a folder"
    assert res.returncode == 2 and res.stderr.strip() == want
    res = pkmctl("calibrate", str(real_log), "--out", str(tmp_path / "f.toml" / "cal"), timeout=300)
    assert res.returncode == 2 and "f.toml is a file, not a folder" in res.stderr, res.stderr
    assert (tmp_path / "f.toml").read_text() == "x = 1\n"


def test_a_log_of_another_robot_is_refused(real_log, tmp_path):
    from pkmctl import load_scenario, simulate

    simulate(load_scenario("five_bar_dm", ["trajectory.cycles=1"])).save(tmp_path / "five_bar.npz")
    _refused([real_log, tmp_path / "five_bar.npz"], tmp_path / "out", "another robot")


def test_a_log_whose_scenario_no_longer_validates_is_refused(real_log, tmp_path):
    def stale(a):
        meta = json.loads(str(a["__meta__"]))
        meta["scenario"]["plant"]["f_n"] = -1.0
        a["__meta__"] = np.array(json.dumps(meta))

    _rewrite(real_log, tmp_path / "stale.npz", stale)
    _refused([tmp_path / "stale.npz"], tmp_path / "out", "f_n")


@pytest.mark.parametrize(
    ("param", "word"),
    [
        ("plant.model=0:1", "not a number"),
        ("plant.f_n=50:10", "LO < HI"),
        ("plant.f_n=10:inf", "finite"),
        ("plant.delay_samples=0:3", "integer"),
        ("plant.nope=0:1", "unknown"),
    ],
)
def test_a_bad_param_is_refused(real_log, tmp_path, param, word):
    _refused([real_log, "--param", param], tmp_path / "out", word)
