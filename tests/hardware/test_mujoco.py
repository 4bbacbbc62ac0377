"""The MuJoCo robot behind simulated drives: the runtime's closed loop against MuJoCo tracks like pkmctl's
simulation; the backend reads counts, holds on its brakes, faults out of the workspace and refuses what
MuJoCo does not model."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from pkmctl.hardware.interface import Feedback, HardwareError  # noqa: E402
from pkmctl.hardware.mujoco import MujocoRobot  # noqa: E402
from pkmctl.loop import simulate  # noqa: E402
from pkmctl.runtime.session import Session  # noqa: E402
from pkmctl.scenario import load_scenario  # noqa: E402
from pkmctl.simulation import simulate as simulate_any  # noqa: E402


@pytest.fixture(scope="module")
def table4():
    sc = load_scenario("table4_dm", ["trajectory.cycles=1"])
    return sc, simulate(sc)


def test_the_runtime_against_mujoco_tracks_like_the_simulation(table4):
    """Same observer, controller and encoder: the true tracking errors agree within 1e-5 m (measured
    4.8 µm, against peaks of 5.3 mm: the encoder counts differ now and then by one)."""
    sc, sim = table4
    robot = MujocoRobot(sc)
    result = Session(sc, robot).run()
    assert result.outcome == "completed"
    run = result.experiment
    assert run["t"].size == sim["t"].size
    assert np.abs(run["e_X_true"] - sim["e_X_true"]).max() < 1e-5
    assert np.abs(run["q"] - sim["q"]).max() < 5e-5
    ours, theirs = run.metrics()["measured"]["rms_mm"], sim.metrics()["measured"]["rms_mm"]
    for axis in ours:
        assert ours[axis] == pytest.approx(theirs[axis], rel=1e-3)
    assert robot.statistics()["max_closure_error_m"] < 1e-7


def test_with_a_fine_encoder_the_closed_loops_agree_to_nanometres():
    """With 2^30 counts per motor turn no count differs, and the closed loops agree within 2e-8 m
    (measured 3.9 nm)."""
    sc = load_scenario("table4_dm", ["trajectory.cycles=1", "sensor.counts_per_rev=1073741824"])
    sim = simulate(sc)
    result = Session(sc, MujocoRobot(sc)).run()
    assert result.outcome == "completed"
    assert np.abs(result.experiment["e_X_true"] - sim["e_X_true"]).max() < 2e-8


def test_the_backend_reads_counts_holds_on_brakes_and_faults_when_thrown_out_of_the_workspace(
        table4, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc, _ = table4
    robot = MujocoRobot(sc)
    feedback = Feedback(2)
    q_start = robot.true_state[:2]
    robot.configure()
    assert robot.read(feedback) and feedback.fresh
    np.testing.assert_array_equal(feedback.counts, np.floor(q_start / robot.drives[0].joint_per_count + 0.5))
    with pytest.raises(HardwareError, match=r"write\(\) on the MuJoCo robot, which is inactive"):
        robot.write(np.array([400.0, -400.0]))  # not enabled: refused, the brakes hold it
    np.testing.assert_array_equal(robot.true_state[:2], q_start)
    robot.activate()
    for _ in range(400):
        robot.write(np.array([1e4, -1e4]))  # saturated to 500 N·m: through the workspace's edge
    state = robot.true_state
    assert robot.read(feedback)
    assert all(code & 0x4F == 0x08 for code in feedback.statusword)  # CiA 402 fault
    robot.write(np.zeros(2))
    np.testing.assert_array_equal(robot.true_state, state)  # torque off, frozen


@pytest.mark.parametrize("override, why", [
    ("plant.model=\"flexible\"", "rigid"),
    ("plant.coulomb=[0.5]", "ideal drives"),
    ("sensor.quantize=false", "encoder counts"),
])
def test_the_backend_refuses_what_mujoco_does_not_model(override, why):
    sc = load_scenario("table4_dm", ["trajectory.cycles=1", override])
    with pytest.raises(HardwareError, match=why):
        MujocoRobot(sc)




def test_a_mujoco_plant_is_simulated_through_the_runtime_not_the_compiled_loop(table4):
    """The compiled loop refuses a plant it does not integrate (it used to run the rigid plant's
    stand-in); :func:`pkmctl.simulation.simulate` runs MuJoCo and tracks like the compiled rigid plant."""
    from pkmctl.errors import ScenarioError

    rigid, sim = table4
    sc = rigid.set("plant.model", "mujoco")
    with pytest.raises(ScenarioError, match="pkmctl.simulate"):
        simulate(sc)
    run = simulate_any(sc)
    assert run.meta["plant"] == "mujoco" and run["t"].size == sim["t"].size
    assert np.abs(run["e_X_true"] - sim["e_X_true"]).max() < 1e-5
