"""Hostile input to ``pkmctl identify`` and ``pkmctl excite``: one line naming the real cause and exit 2
(nothing written), or a correct result; poor logs are refused, or written marked unusable with --force.

The logs are real runs of the shipped Table 4 scenario, cut short or broken the way a user's files
are (a run of one cycle, a 0.2 G run, a run the supervisor stopped, a truncated or foreign file)."""

import functools
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pkmctl.identify.excite import ExcitationScenario, pick_and_place_condition
from pkmctl.loop import simulate
from pkmctl.robots.five_bar import FiveBar
from pkmctl.scenario import load_scenario
from tests.cli_server import pkmctl

ONE_CYCLE = ["trajectory.cycles=1"]


@functools.cache
def _run(*overrides):
    return simulate(load_scenario("table4_dm", list(overrides)))


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A good log, poor logs, and files broken in the ways of the audit."""
    d = tmp_path_factory.mktemp("logs")
    good = _run(*ONE_CYCLE)
    good.save(d / "good.npz")
    _run("trajectory.cycles=1", "trajectory.peak_g=0.2", "sensor.noise_counts=2").save(d / "slow.npz")
    _run('safety.in_simulation="act"', "safety.v_max=5").save(d / "stopped.npz")
    raw = dict(np.load(d / "good.npz"))

    def save(name, **changes):
        np.savez(d / name, **{**raw, **changes})

    save("zero_rows.npz", **{k: v[:0] for k, v in raw.items() if v.ndim})
    save("three_rows.npz", **{k: v[:3] for k, v in raw.items() if v.ndim})
    save("tau_str.npz", tau=np.array(["a"] * len(raw["tau"])))
    save("meta_list.npz", __meta__=np.array("[1, 2, 3]"))
    q = raw["q_m"].copy()
    q[50:60] = np.nan
    save("nan_qm.npz", q_m=q)
    (d / "empty.npz").write_bytes(b"")
    (d / "folder.npz").mkdir()
    return d


def _refused(res, *words):
    """Exit 2, one line ``pkmctl: error: …`` holding every word, no traceback."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith("pkmctl: error:"), res.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


@pytest.mark.parametrize(("args", "words"), [
    (["--outlier-sigma", "0"], ["--outlier-sigma", "≥ 2"]),
    (["--outlier-sigma", "-1"], ["--outlier-sigma"]),
    (["--outlier-sigma", "nan"], ["--outlier-sigma"]),
    (["--low-speed", "100"], ["--low-speed = 100 rad/s leaves out 100 %"]),
    (["--low-speed", "inf"], ["'--low-speed': must be a finite number ≥ 0"]),
    (["--low-speed", "nan"], ["--low-speed"]),
    (["--cutoff", "1e-6"], ["--cutoff = 1e-06 Hz is below the parallel filter's cut-off"]),
    (["--cutoff", "1e4"], ["--cutoff = 10000 Hz is above 0.4 × the sampling rate"]),
    (["--filter", "inf"], ["'--filter': must be a finite number > 0"]),
    (["--filter", "1e4"], ["--filter = 10000 Hz is above"]),
    (["--filter", "0.5"], ["--filter = 0.5 Hz is below the trajectory's bandwidth"]),
    (["--filter", "20", "--cutoff", "10"], ["--cutoff = 10 Hz is below"]),
    (["--decimation", "1000000"], ["too few", "--decimation"]),
    (["--torque-delay", "nan"], ["'--torque-delay': must be a finite number ≥ 0 and ≤ 10"]),
    (["--torque-delay", "-0.5"], ["--torque-delay"]),
])
def test_bad_options_name_the_option(logs, tmp_path, args, words):
    _refused(pkmctl("identify", logs / "good.npz", "--out", tmp_path / "id", *args), *words)
    assert not (tmp_path / "id").exists()


@pytest.mark.parametrize(("name", "words"), [
    ("zero_rows.npz", ["has no samples"]),
    ("three_rows.npz", ["the file is cut short"]),
    ("tau_str.npz", ["tau is not numeric"]),
    ("meta_list.npz", ["its metadata is not a JSON object"]),
    ("nan_qm.npz", ["signal q_m has non-finite values"]),
    ("empty.npz", ["is empty"]),
    ("folder.npz", ["is a folder"]),
])
def test_broken_logs_are_refused_with_their_fault(logs, tmp_path, name, words):
    _refused(pkmctl("identify", logs / name, "--out", tmp_path / "id"), *words)
    assert not (tmp_path / "id").exists()


def test_validating_on_the_identification_log_itself_is_refused(logs, tmp_path):
    _refused(pkmctl("identify", logs / "good.npz", "--validate", logs / "good.npz", "--out", tmp_path / "id"),
             "--validate", "identification data themselves")
    copy = tmp_path / "copy.npz"
    copy.write_bytes((logs / "good.npz").read_bytes())
    _refused(pkmctl("identify", logs / "good.npz", "--validate", copy, "--out", tmp_path / "id"),
             "identification data themselves")
    assert not (tmp_path / "id").exists()


def test_a_poor_log_is_refused_naming_each_implausible_estimate(logs, tmp_path):
    line = _refused(pkmctl("identify", logs / "slow.npz", "--out", tmp_path / "id"), "not usable as a model",
                    "--force")
    assert "I_a1" in line and "M_tot" in line and "within 27" in line        # 27 % fit error
    assert not (tmp_path / "id").exists()


def test_a_run_the_supervisor_stopped_is_refused(logs, tmp_path):
    _refused(pkmctl("identify", logs / "stopped.npz", "--out", tmp_path / "id"),
             "supervisor stopped this run",
             "t = 0.02 s", "--force")
    assert not (tmp_path / "id").exists()


def test_forced_poor_estimates_are_written_marked_unusable_and_never_recommended(logs, tmp_path):
    res = pkmctl("identify", logs / "stopped.npz", "--out", tmp_path / "id", "--force")
    assert res.returncode == 0, res.stderr
    assert "use it with" not in res.stderr and "NOT usable" in res.stderr.splitlines()[-1]
    assert "supervisor stopped" in res.stderr and "is not determined" in res.stderr
    text = (tmp_path / "id" / "identified.toml").read_text(encoding="utf-8")
    assert text.startswith("# NOT USABLE AS A MODEL: do not pass this file to --with")
    report = json.loads((tmp_path / "id" / "identification.json").read_text())
    assert report["usable"] is False and len(report["problems"]) >= 2


def test_a_good_log_is_recommended_with_its_zero_friction_written_as_zero(logs, tmp_path):
    """The shipped scenario has no Coulomb friction: an estimate a hair below 0 is written as 0."""
    res = pkmctl("identify", logs / "good.npz", "--out", tmp_path / "id")
    assert res.returncode == 0, res.stderr
    assert f"use it with --with {tmp_path / 'id' / 'identified.toml'}" in res.stderr.splitlines()[-1]
    report = json.loads((tmp_path / "id" / "identification.json").read_text())
    assert report["usable"] and report["converged"]
    for p in report["parameters"]:
        assert p["written"] == (0.0 if p["estimate"] < 0 else p["estimate"]), p
        assert p["relative_error"] is None or math.isfinite(p["relative_error"])
        if p["name"].startswith(("I_a", "M_")):
            assert abs(p["relative_error"]) < 0.01, p
    res = pkmctl("run", "table4_dm", "--set", "trajectory.cycles=1",
                 "--with", tmp_path / "id" / "identified.toml",
                 "--out", tmp_path / "run")
    assert res.returncode == 0, res.stderr                              # the model file is accepted


OPTIONS = {"--cutoff": "Hz", "--filter": "Hz", "--torque-delay": "", "--low-speed": "", "--outlier-sigma": ""}
HOSTILE = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e-300, 1e-300, 1e300]) | st.floats(
    min_value=-1e4, max_value=1e4, allow_nan=False)


@pytest.mark.slow  # 25 identify processes; the default run checks every option in-process (test_options)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(sorted(OPTIONS)), value=HOSTILE)
def test_any_numeric_option_of_identify_is_refused_naming_it_or_identifies(logs, tmp_path_factory, option,
                                                                           value):
    out = tmp_path_factory.mktemp("id") / "id"
    res = pkmctl("identify", logs / "good.npz", "--out", out, option, repr(value))
    if res.returncode == 2:
        line = _refused(res)
        assert option in line or "too few" in line or "not usable as a model" in line, line
        assert not out.exists()
        return
    assert res.returncode == 0, res.stderr
    report = json.loads((out / "identification.json").read_text())
    assert all(math.isfinite(p["estimate"]) and math.isfinite(p["std"]) for p in report["parameters"])


EXCITE = ["excite", "--maxiter", "1", "--time-limit", "0"]


@pytest.mark.parametrize(("args", "words"), [
    (["--x-min=-0.35,0.6,0", "--x-max=0.35,1.1,0.1"],
     ["--x-min must have 2 coordinates (x, z) for the par2"]),
    (["--x-min=-0.35,0.6", "--x-max=0.35,1.1,0.1"], ["--x-max must have 2 coordinates"]),
    (["--x-min=-0.35"], ["--x-min must have 2 coordinates", "got 1"]),
    (["--x-min=0.35,1.1", "--x-max=-0.35,0.6"], ["is reversed along x"]),
    (["--x-min=0,0.9", "--x-max=0.0001,0.9001"], ["is 0.1 mm wide along x", "at least 10 mm"]),
    (["--x-min=5,5", "--x-max=6,6"], ["does not contain the start", "(0, 0.9) m"]),
    (["--x-min=0.05,0.6", "--x-max=0.35,1.1"], ["does not contain the start", "x = 0 m"]),
    (["--robot", "delta", "--x-min=-0.1,0.5", "--x-max=0.1,0.7"],
     ["--x-min must have 3 coordinates (x, y, z)"]),
    (["--cond-max", "0"], ["'--cond-max': must be a finite number > 1", "got 0"]),
    (["--cond-max", "inf"], ["'--cond-max': must be a finite number > 1", "got inf"]),
    (["--cond-max", "1"], ["--cond-max"]),
    (["--base-hz", "1e-6"], ["--base-hz 1e-06 with --cycles 10 makes a 1e+07 s run", "MiB"]),
    (["--base-hz", "1e6"], ["'--base-hz': must be a finite number > 0 and ≤ 100 Hz"]),
    (["--harmonics", "1000"], ["'--harmonics': must be an integer ≥ 2 and ≤ 20"]),
    (["--cycles", "100000"], ["'--cycles': must be an integer ≥ 1 and ≤ 10000"]),
    (["--qd-max", "nan"], ["'--qd-max': must be a finite number > 0", "got nan"]),
    (["--coulomb", "-1"], ["'--coulomb': must be a finite number ≥ 0", "N·m"]),
    (["--time-limit", "nan"], ["--time-limit"]),
])
def test_bad_excite_options_name_the_option(tmp_path, args, words):
    _refused(pkmctl(*EXCITE, "--out", tmp_path / "t.toml", *args), *words)
    assert not (tmp_path / "t.toml").exists()


EXCITE_OPTIONS = ["--base-hz", "--qd-max", "--qdd-max", "--tau-max", "--cond-max", "--coulomb",
                  "--time-limit"]


@pytest.mark.slow  # 20 excite processes; the default run checks every option in-process (test_options)
@settings(max_examples=20, deadline=None)
@given(option=st.sampled_from(EXCITE_OPTIONS),
       value=st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e-300, 1.0, 1e300]))
def test_any_numeric_option_of_excite_is_refused_naming_it_or_designs(tmp_path_factory, option, value):
    out = tmp_path_factory.mktemp("ex") / "t.toml"
    res = pkmctl(*EXCITE, "--out", out, option, repr(value))
    if res.returncode == 2:
        line = _refused(res)
        assert option in line or "no admissible exciting trajectory" in line, line
        assert not out.exists()
        return
    assert res.returncode == 0, res.stderr
    assert "nan" not in res.stderr.splitlines()[-1] and load_scenario(out).trajectory.kind == "fourier"


def test_the_comparison_cycle_fits_every_robot_or_the_text_says_why():
    """The 20 G cycle leaves the five-bar's workspace: it is compared with the 10 G one instead."""
    condition, g = pick_and_place_condition(FiveBar(), 0.0005, 3.0)
    assert g == 10.0 and math.isfinite(condition) and condition > 1
    sc = load_scenario("table4_dm")
    fake = ExcitationScenario(sc, None, 6.2, condition, g)
    assert fake.comparison() == f"cond(W_s) 6.2 (the 10 G pick-and-place cycle: {condition:.4g})"
    none = ExcitationScenario(sc, None, 6.2, math.nan, math.nan)
    assert "no comparison: no pick-and-place cycle of 20, 10, 5, 2, 1 G fits the par2's workspace" in \
        none.comparison()
    assert "nan" not in none.comparison().split("(")[1]
    worse = ExcitationScenario(sc, None, 10 * condition, condition, g)
    assert "worse conditioned than the 10 G pick-and-place cycle" in worse.worse_than_cycle()
    assert ExcitationScenario(sc, None, condition / 2, condition, g).worse_than_cycle() == ""
    assert none.worse_than_cycle() == ""
