"""Tuning: the optimiser improves on the scenario's gains and writes a scenario that reproduces it."""

import json
import subprocess
import sys

import pytest

from pkmctl import tune
from pkmctl.errors import PkmctlError, ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.loop import simulate
from pkmctl.scenario import load_scenario

CLI = [sys.executable, "-m", "pkmctl.cli"]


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
    res = subprocess.run([*CLI, "tune", str(sc), "--param", "controller.K=1:10", "--maxiter", "2",
                          "--popsize", "3", "--workers", "2", "--out", str(tmp_path / "t")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "t" / "tune.json").read_text())
    assert data["best_value"] <= data["baseline_value"]
    res = subprocess.run([*CLI, "tune", str(sc), "--param", "controller.K=1:10", "--objective", "nope"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "unknown objective" in res.stderr
