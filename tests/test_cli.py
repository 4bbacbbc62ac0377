"""The pkmctl command as a user runs it: outputs, bad input (one line, exit 2), no half-written files."""

import json

import pytest

from tests.cli_server import pkmctl as cli


def pkmctl(*args, cwd=None):
    return cli(*args, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def table4(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    res = pkmctl("reproduce", "table4", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out


def test_reproduce_table4_writes_the_table_beside_the_papers(table4):
    md = (table4 / "table4.md").read_text()
    assert "[-44.60, 44.90]" in md and "gains_at = \"motor\"" in md
    csv = (table4 / "table4.csv").read_text().splitlines()
    assert csv[0].startswith("metric,axis,controller")
    m = json.loads((table4 / "metrics.json").read_text())
    assert m["gains_at"] == "motor" and 19.99 < m["peak_g_reference_measured"] <= 20
    assert m["runs"]["DM"]["measured"]["rms_mm"]["x"] < m["runs"]["PD"]["measured"]["rms_mm"]["x"]
    for fig in ("fig09_trajectory_20G", "fig11_tracking_pd_vs_dm_20G", "fig12_errors_pd_vs_dm_20G",
                "fig13_torques_pd_vs_dm_20G"):
        assert (table4 / f"{fig}.png").stat().st_size > 10_000
    assert not [p for p in table4.parent.iterdir() if "staging" in p.name]


@pytest.mark.slow
def test_reproduce_all_writes_every_table_and_a_self_contained_report(tmp_path):
    res = pkmctl("reproduce", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    for name in ("table4.md", "table6.md", "table6.csv", "observers.md", "stability.md",
                 "fig18_velocity_error_motor1_15G.png", "fig08_f_of_s.png"):
        assert (tmp_path / name).exists(), name
    md = (tmp_path / "report.md").read_text()
    for heading in ("## Table 4", "## Table 6", "## Velocity observers", "## Stability analysis",
                    "## Vibrations",
                    "## Deviations from the paper"):
        assert heading in md
    assert "[-1.47, 3.56]" in md  # the paper's value beside ours
    html = (tmp_path / "report.html").read_text()
    assert html.count(";base64,") == md.count("](")
    m = json.loads((tmp_path / "table6_metrics.json").read_text())
    for label in ("ABG", "LL", "HGO"):
        assert max(m["runs"][label]["velocity_estimation"]["peak_percent"]) < 5.0


@pytest.mark.parametrize("kind", ["high_gain", "lead_lag", "alpha_beta_gamma", "finite_difference",
                                  "kalman", "oracle"])
def test_every_observer_is_selectable_with_set(tmp_path, kind):
    from pkmctl.experiments import paper_scenario

    sc = tmp_path / "s.toml"
    sc.write_text(paper_scenario("table6_hgo").to_toml())
    res = pkmctl("run", str(sc), "--out", str(tmp_path / "o"), "--set", f"observer.kind={kind}",
                 "--set", "trajectory.cycles=1", "--json")
    assert res.returncode == 0, res.stderr
    assert max(json.loads(res.stdout)["velocity_estimation"]["peak_percent"]) < 5.0


def test_run_with_overrides_and_json(tmp_path):
    from pkmctl.experiments import paper_scenario

    sc = tmp_path / "s.toml"
    sc.write_text(paper_scenario("table4_dm").to_toml())
    res = pkmctl("run", str(sc), "--out", str(tmp_path / "o"), "--set", "trajectory.peak_g=15",
                 "--set", "trajectory.cycles=1", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["peak_g_requested"] == 15.0
    assert (tmp_path / "o" / "table4_dm.npz").exists()


@pytest.mark.parametrize("args, message", [
    (["run", "missing.toml"], "does not exist"),
    (["run", "SCENARIO", "--set", "controller.K_q=3"], "unknown key controller.K_q"),
    (["run", "SCENARIO", "--set", "trajectory.peak_g=80"], "outside the reachable workspace"),
    (["run", "SCENARIO", "--set", "controller.kind=pd", "--set", "controller.K_p=0",
      "--set", "controller.K_d=0"], "diverged at t ="),
    (["reproduce", "table99"], "unknown experiment"),
    (["bench", "--repeats", "1"], "repeats"),
    (["bench", "--rt", "--logs"], "--rt and --logs are two different benchmarks"),
    (["bench", "--batch-runs", "0", "--modes", "serial,quantum"], "--modes: unknown value 'quantum'"),
    (["bench", "--transports", "can"], "--transports: unknown value 'can'"),
    # a delay as long as the run: no torque would reach the plant, which would fall with exit 0
    (["run", "SCENARIO", "--set", "plant.delay_samples=10000", "--set", "trajectory.cycles=1"],
     "not shorter than the run"),
    (["tune", "SCENARIO", "--param", "controller.K=0.5:1e9"], "outside the range of controller.K"),
    (["tune", "SCENARIO", "--param", "observer.kind=1:2"], "observer.kind is not a number"),
    (["robot-sim", "SCENARIO", "--shm", "x", "--drive-fault-code", "zz"], "16-bit error code"),
    (["robot-sim", "SCENARIO", "--shm", "x", "--late-us", "5"], "frame faults act on EtherCAT frames"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, message):
    from pkmctl.experiments import paper_scenario

    sc = tmp_path / "s.toml"
    sc.write_text(paper_scenario("table4_dm").to_toml())
    out = tmp_path / "out"
    args = [str(sc) if a == "SCENARIO" else a for a in args]
    res = pkmctl(*args, "--out", str(out)) if args[0] not in ("bench", "robot-sim") else pkmctl(*args)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith("pkmctl: note:")]
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["run", "table4_dm", "--out", ""], "--out is empty"),
    (["run", "table4_dm", "--out="], "--out is empty"),
    (["sweep", "table4_dm", "--grid", "plant.payload=0,1", "--out", " "], "--out is empty"),
    (["run", "", "--out", "o"], "the scenario is empty"),
])
def test_an_empty_path_is_refused_not_read_as_the_current_folder(tmp_path, args, message):
    res = pkmctl(*args, cwd=tmp_path)
    assert res.returncode == 2 and message in res.stderr and res.stderr.count("\n") == 1, res.stderr
    assert not any(tmp_path.iterdir())


def test_existing_results_survive_a_failed_run(tmp_path, table4):
    before = sorted(p.name for p in table4.iterdir())
    res = pkmctl("run", "missing.toml", "--out", str(table4))
    assert res.returncode == 2
    assert sorted(p.name for p in table4.iterdir()) == before


def test_stability_prints_figure8_numbers_and_the_assumption_check(tmp_path):
    res = pkmctl("stability", "--out", str(tmp_path), "--json", "--box", "-0.27,0.27,0.85,0.95")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    box = data["analysis"]["workspace_box"]
    assert 0.2 < box["C_m_kgm2"] < box["C_M_kgm2"] < 0.4
    assert data["figure8"]["1"]["positive_interval_end"] == 3.0
    hgo = data["analysis"]["cases"]["high_gain_observer"]
    assert "d_bar_above_d_max" in hgo["assumptions"]
    assert (tmp_path / "fig08_f_of_s.png").exists()
    res = pkmctl("stability", "--out", str(tmp_path / "x"), "--set", "controller.kind=pd")
    assert res.returncode == 2 and "Dual Mode" in res.stderr
    res = pkmctl("stability", "--out", str(tmp_path / "y"), "--box", "1,0,2")
    assert res.returncode == 2 and "--box expects" in res.stderr


def test_stability_prints_a_summary_and_writes_the_whole_analysis(tmp_path):
    res = pkmctl("stability", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 5 and not res.stdout.strip()
    assert lines[0].startswith("Figure 8, configuration 1 (d̄ = 220 N·m, ε = 0.3): f ≥ 0 up to ‖s‖ = 3 rad/s")
    assert "high-gain observer (HGO): all assumptions hold; bound (57) = " in lines[3]
    assert "fails: d̄ > d_max" in lines[2] and "--set controller.d_bar=" in lines[2]
    assert (tmp_path / "stability.md").exists() and (tmp_path / "stability.json").exists()


def test_reproduce_says_each_experiment_as_it_finishes_when_not_on_a_terminal(tmp_path):
    res = pkmctl("reproduce", "stability", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    done = [i for i, ln in enumerate(lines) if ln.startswith("pkmctl: reproduce: stability done (1 of 1,")]
    wrote = [i for i, ln in enumerate(lines) if ln.startswith("wrote ")]
    assert done and wrote and done[0] < wrote[0], lines
