"""Scenario files: validation naming the key, overrides, round trip."""

import pytest

from pkmctl.control import PD, DualMode
from pkmctl.errors import ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.scenario import Scenario, apply_overrides, load_scenario, scenario_from_dict


@pytest.mark.parametrize("data, message", [
    ({"controller": {"K_q": 1.0}}, r"unknown key controller\.K_q"),
    ({"trajectory": {"peak_g": "twenty"}}, r"trajectory\.peak_g must be a number"),
    ({"trajectory": {"peak_g": -3}}, r"trajectory\.peak_g must be > 0"),
    ({"trajectory": {"cycles": 2.5}}, r"trajectory\.cycles must be an integer"),
    ({"trajectory": {"profile": "bang"}}, r"trajectory\.profile must be one of"),
    ({"sensor": {"quantize": 1}}, r"sensor\.quantize must be true or false"),
    ({"plant": {"substeps": 0}}, r"plant\.substeps must be ≥ 1"),
    ({"observer": {"kind": "magic"}}, r"observer\.kind must be one of"),
    ({"robot": {"l": 2.0}}, r"\[robot\] forearm L=0.825 m must be longer than arm"),
    ({"controller": {"theta0": [1, 0, 0, 0]}}, r"theta0 has norm"),
    ({"bogus": {}}, r"unknown section \[bogus\]"),
])
def test_bad_values_are_rejected_naming_the_key(data, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data).robot.robot()


def test_lambda_is_read_under_the_papers_name():
    sc = scenario_from_dict({"controller": {"kind": "dual_mode", "lambda": 30}})
    assert sc.controller.lambda_ == 30.0


def test_overrides_use_toml_values_and_switching_kind_drops_the_old_keys():
    data = {"controller": {"kind": "dual_mode", "gamma": 1.0}}
    sc = scenario_from_dict(apply_overrides(data, ["trajectory.peak_g=15", "controller.kind=pd",
                                                   "controller.K_p=100"]))
    assert sc.trajectory.peak_g == 15.0
    assert isinstance(sc.controller, PD) and sc.controller.K_p == 100.0
    sc = scenario_from_dict(apply_overrides({}, ["observer.kind=oracle"]))
    assert sc.observer.oracle
    with pytest.raises(ScenarioError, match="section.key=value"):
        apply_overrides({}, ["peak_g=3"])


def test_round_trip_through_toml(tmp_path):
    sc = paper_scenario("table4_dm", ["plant.payload=0.3"])
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    back = load_scenario(path)
    assert back == sc


def test_shipped_scenarios_are_the_papers_table3():
    dm = paper_scenario("table4_dm").controller
    assert isinstance(dm, DualMode)
    assert (dm.lambda_, dm.K, dm.d_bar, dm.alpha, dm.M_theta, dm.gamma) == (
        25.0, 2.0, 2.5, 0.05, 0.25, 0.3345)
    assert dm.gains_at == "motor"
    pd = paper_scenario("table4_pd").controller
    assert (pd.K_p, pd.K_d, pd.gains_at) == (94.5, 2.1, "motor")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


def test_default_scenario_is_table4_dm():
    assert Scenario().controller == paper_scenario("table4_dm").controller
