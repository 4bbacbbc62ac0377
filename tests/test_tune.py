"""Tuning: the optimiser improves on the scenario's gains and writes a scenario that reproduces it."""

import json
import re

import numpy as np
import pytest

from pkmctl import tune
from pkmctl.errors import PkmctlError, ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.loop import simulate
from pkmctl.scenario import load_scenario, scenario_from_dict, set_keys
from pkmctl.sweep import flatten
from tests.cli_server import pkmctl


def test_tuned_pd_is_better_and_its_scenario_reproduces_the_score(tmp_path):
    base = paper_scenario("table4_pd", ["trajectory.cycles=1"]).to_dict()
    params = [tune.parse_param("controller.K_p=50:400"), tune.parse_param("controller.K_d=0.5:10")]
    result = tune.tune(base, params, "measured.rms_mm.x", maxiter=4, popsize=4, seed=1)
    assert result.best_value < result.baseline_value
    assert result.history == sorted(result.history, reverse=True)  # best-so-far never worsens
    files = tune.write_outputs(result, base, tmp_path)
    assert {f.name for f in files} >= {"tuned.toml", "tune.json", "convergence.png"}
    rerun = simulate(load_scenario(tmp_path / "tuned.toml")).metrics()["measured"]["rms_mm"]["x"]
    assert rerun == pytest.approx(result.best_value, rel=1e-9)


def test_bad_parameters_and_objectives_are_rejected():
    with pytest.raises(ScenarioError, match="low < high"):
        tune.parse_param("controller.K_p=5:1")
    base = paper_scenario("table4_pd", ["trajectory.cycles=1"]).to_dict()
    with pytest.raises(PkmctlError, match="unknown objective"):
        tune.tune(base, [tune.parse_param("controller.K_p=50:60")], "rms", maxiter=1, popsize=2)


def test_tune_cli(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text(paper_scenario("table4_dm", ["trajectory.cycles=1"]).to_toml())
    res = pkmctl("tune", str(sc), "--param", "controller.K=1:10", "--maxiter", "2",
                 "--popsize", "3", "--workers", "2", "--out", str(tmp_path / "t"), timeout=1200)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "t" / "tune.json").read_text())
    assert data["best_value"] <= data["baseline_value"]
    res = pkmctl("tune", str(sc), "--param", "controller.K=1:10", "--objective", "nope", timeout=1200)
    assert res.returncode == 2 and "unknown objective" in res.stderr



def _pd(*extra):
    return paper_scenario("table4_pd", ["trajectory.cycles=1", *extra]).to_dict()


PD_GAINS = [tune.parse_param("controller.K_p=50:400"), tune.parse_param("controller.K_d=0.5:10")]


def _value(base, metric, point, variations=None):
    """The metric of ``base`` at the tuned values ``point`` (worst over ``variations``), run afresh."""
    return tune.Objective(base, list(point), metric, [], variations).evaluate(list(point.values())).value


def test_a_torque_roughness_constraint_binds_and_holds_in_the_tuned_scenario(tmp_path):
    base = _pd()
    free = tune.tune(base, PD_GAINS, "measured.rms_mm.x", maxiter=4, popsize=4, seed=2)
    rough_free, rough_base = (_value(base, "torque_roughness", p) for p in (free.best, free.baseline))
    assert rough_free > rough_base          # stiffer gains track better and pass more encoder noise on
    bound = 0.5 * (rough_free + rough_base)
    limited = tune.tune(base, PD_GAINS, "measured.rms_mm.x", constraints=[f"torque_roughness<={bound}"],
                        maxiter=4, popsize=4, seed=2)
    assert limited.best_feasible and limited.better
    assert _value(base, "torque_roughness", limited.best) <= bound       # the free optimum breaks it
    files = tune.write_outputs(limited, base, tmp_path)
    assert (tmp_path / "tuned.toml") in files
    rerun = flatten(simulate(load_scenario(tmp_path / "tuned.toml")).metrics())
    assert tune.NAMED_METRICS["torque_roughness"].value(rerun) <= bound
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["constraints"][0]["unit"] == "N·m" and data["tuned_toml_written"] is True


def test_the_worst_case_objective_is_the_largest_emax_over_the_payloads():
    base = _pd()
    payloads = tune.parse_worst_case(["plant.payload=0,1.5"])
    result = tune.tune(base, PD_GAINS[:1], "max_abs_error", worst_case=payloads, maxiter=2, popsize=3, seed=0)
    assert len(result.best_evaluation.records) == 2
    for point, value in ((result.best, result.best_value), (result.baseline, result.baseline_value)):
        each = [_value(base, "max_abs_error", point, [v]) for v in payloads]
        assert value == pytest.approx(max(each), rel=1e-12)
        assert each[1] > each[0]                     # the heavier platform is the worst case
        run = simulate(scenario_from_dict(set_keys(base, [*point.items(), ("plant.payload", 1.5)])[0]))
        assert each[1] <= 1e3 * np.max(np.abs(run["e_X_measured"])) + 1e-9   # a peak of |e|, mm
    assert result.best_value <= result.baseline_value or not result.better


def test_a_tuned_scenario_worse_than_the_start_is_not_written(tmp_path):
    base = paper_scenario("table4_dm", ["trajectory.cycles=1"]).to_dict()
    weak = [tune.parse_param("controller.K=0:0.05")]              # the scenario's own K is 2
    result = tune.tune(base, weak, "measured.rms_mm.x", maxiter=2, popsize=3)
    assert result.baseline_feasible and result.best_value > result.baseline_value
    assert not result.better and "no candidate beat the scenario's own value" in result.verdict
    files = tune.write_outputs(result, base, tmp_path)
    assert not (tmp_path / "tuned.toml").exists() and (tmp_path / "tune.json") in files
    assert json.loads((tmp_path / "tune.json").read_text())["tuned_toml_written"] is False
    impossible = tune.tune(_pd(), PD_GAINS[:1], "measured.rms_mm.x", constraints=["peak_torque<=1"],
                           maxiter=1, popsize=3)
    assert not impossible.best_feasible and "no candidate is feasible" in impossible.verdict
    assert "peak_torque" in impossible.verdict and not impossible.better


def test_tune_cli_takes_with_layers(tmp_path):
    (tmp_path / "heavy.toml").write_text("[plant]\npayload = 1.0\n", encoding="utf-8")
    sc = tmp_path / "s.toml"
    sc.write_text(paper_scenario("table4_pd", ["trajectory.cycles=1"]).to_toml())
    res = pkmctl("tune", str(sc), "--param", "controller.K_p=50:400", "--with",
                 str(tmp_path / "heavy.toml"), "--constraint", "saturation<=0", "--maxiter", "1",
                 "--popsize", "2", "--workers", "1", "--out", str(tmp_path / "t"), timeout=900)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "t" / "tune.json").read_text())
    heavy = simulate(load_scenario(sc, layers=[tmp_path / "heavy.toml"])).metrics()["measured"]["rms_mm"]["x"]
    light = simulate(load_scenario(sc)).metrics()["measured"]["rms_mm"]["x"]
    assert data["baseline_value"] == pytest.approx(heavy, rel=1e-12) and heavy != light


@pytest.mark.parametrize(("extra", "message"), [
    (["--constraint", "peak_torque<400"], "--constraint expects"),
    (["--constraint", "nope!<=3"], "is not a metric"),
    (["--worst-case", "controller.K_p=100,200"], "also a tuned --param"),
    (["--worst-case", "plant.payload=0:1:2000"], "above 1000"),
    (["--with", "missing.toml"], "missing.toml"),
])
def test_tune_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, extra, message):
    res = pkmctl("tune", "table4_pd", "--param", "controller.K_p=50:400", *extra,
                 "--out", "t", timeout=900, cwd=tmp_path)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("pkmctl: error:"), res.stderr
    assert message in lines[0]
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("args, words", [
    (["--param", "controller.K=0:inf"], "the bounds must be finite"),
    (["--param", "controller.K=nan:1"], "low < high"),
    (["--param", "controller.K=2:1"], "low < high"),
    (["--param", "controller.gains_at=0:1"], "controller.gains_at is not a number"),
    (["--param", "controller.theta0=0:0.1"], "controller.theta0 is not a number"),
    (["--param", "trajectory.cycles=1:3"], "is an integer key"),
    (["--param", "controller.K=1:2", "--param", "controller.K=1:3"], "given twice"),
])
def test_a_tuning_that_cannot_be_is_refused_in_one_line_before_any_run(tmp_path, args, words):
    res = pkmctl("tune", "table4_dm", *args, "--out", str(tmp_path / "t"), timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and words in res.stderr and len(lines) == 1, res.stderr
    assert not (tmp_path / "t").exists()


def test_a_tuning_where_nothing_is_feasible_says_so_and_never_prints_inf(tmp_path):
    import dataclasses

    from pkmctl.commands.tune import _best, _summary

    result = tune.tune(_pd(), [tune.parse_param("controller.K_p=50:60")], "measured.rms_mm.x",
                       constraints=["max_abs_error<=1e-6"], maxiter=1, popsize=2, seed=0)
    assert not result.better
    assert "tuned.toml not written" in _summary(result, "measured.rms_mm.x", tmp_path)
    failed = dataclasses.replace(result, best_value=float("inf"))  # as when every candidate's run failed
    line = _summary(failed, "measured.rms_mm.x", tmp_path)
    assert not re.search(r"\binf\b", line) and "none feasible" in line
    assert _best(float("inf")) == _best(None) == "no feasible candidate yet"


def test_the_command_exits_1_when_no_candidate_meets_the_constraints(tmp_path):
    """The search ran and its outputs are written (tune.json, the convergence figure), but no candidate
    is feasible: a script chaining the tuned gains must not go on, so the exit code says it."""
    out = tmp_path / "t"
    res = pkmctl("tune", "table4_pd", "--param", "controller.K_p=50:60", "--constraint",
                 "max_abs_error<=1e-6", "--maxiter", "1", "--popsize", "2", "--workers", "1",
                 "--out", str(out), timeout=300)
    assert res.returncode == 1, res.stderr
    assert "none feasible" in res.stderr or "infeasible" in res.stderr
    record = json.loads((out / "tune.json").read_text())
    assert record["tuned_toml_written"] is False and not (out / "tuned.toml").exists()
