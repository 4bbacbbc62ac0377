"""The piezo loop-shaping kind: identification at the stop point, verified discrete design, the compiled
stage (anti-windup, schedule)."""

import numpy as np
import pytest

from pkmctl.control.anti_windup import loop_shaping_step, pack_controller, simulate_loop
from pkmctl.errors import ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.loop import prepare, simulate
from pkmctl.vibration import VIBRATION
from pkmctl.vibration import reduced_model as rm
from pkmctl.vibration.piezo_damping import loop_shaping_stage_step, stage

BENT = ["plant.bending_hz=40", "plant.substeps=4", "plant.piezo=true", "sensor.accelerometer=true"]


@pytest.fixture(scope="module")
def nominal():
    return prepare(paper_scenario("table4_dm", BENT))


@pytest.fixture(scope="module")
def designs(nominal):
    return VIBRATION["loop_shaping"]().designs(nominal)


def test_identified_mode_is_the_peak_of_the_measured_response(designs):
    idf = designs[0].identified
    fr = rm.frequency_response(idf.u, idf.y, 2000.0, 2046).band(20.0, 200.0)
    peak = fr.f_hz[np.argmax(np.abs(fr.response))]
    assert designs[0].mode_hz == pytest.approx(peak, rel=0.15)
    assert designs[0].mode_hz > 40.0  # above the held frequency: the DM does not hold the hubs rigidly
    assert idf.fit.relative_error < 0.6


def test_the_design_is_stable_in_discrete_time_and_achieves_its_claimed_margin(designs):
    check = designs[0].verification()
    assert check["stable"]
    claimed, achieved, best = check["epsilon_claimed"], check["epsilon_achieved"], check["epsilon_max"]
    assert claimed * (1 - 1e-9) <= achieved <= best * (1 + 1e-9)
    assert designs[0].design.K.dt == pytest.approx(0.5e-3)


def test_the_stage_runs_the_packed_controller_along_the_input_direction(nominal, designs):
    comp = stage(nominal, designs, True, "nearest", 0)
    cp, st = pack_controller(designs[0].design, 10.0, anti_windup=True)
    state = comp.state0.copy()
    ref = nominal.reference.rows()[0].copy()
    q = designs[0].identified.q
    u_aux, tau = np.zeros(2), np.zeros(2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        y = rng.normal(0, 3.0, 2)
        y_aux = np.array([y[0] + ref[3 * 2 + 2 * 2], -9.81])  # the reference's specific force added
        loop_shaping_stage_step(nominal.robot.packed(), comp.params, state, q, np.zeros(2), y_aux, ref,
                                np.zeros(2), tau, u_aux)
        u = np.zeros(1)
        loop_shaping_step(cp, st, np.array([y[0]]), u)
        np.testing.assert_allclose(u_aux, designs[0].identified.direction * u[0], atol=1e-9)
    assert np.all(tau == 0.0)


def test_the_schedule_weights_are_one_hot_at_a_design_point_and_a_partition_between(nominal):
    kind = VIBRATION["loop_shaping"](schedule_points=2, schedule="interpolated")
    ds = kind.designs(nominal)
    comp = stage(nominal, ds, True, "interpolated", 0)
    ref = nominal.reference.rows()[0].copy()
    for q, hot in ((ds[0].identified.q, 0), (0.5 * (ds[0].identified.q + ds[1].identified.q), None)):
        state = comp.state0.copy()
        loop_shaping_stage_step(nominal.robot.packed(), comp.params, state, q, np.zeros(2), np.zeros(2), ref,
                                np.zeros(2), np.zeros(2), np.zeros(2))
        w = state[1:3]
        assert w.sum() == pytest.approx(1.0)
        if hot is not None:
            assert w[hot] == 1.0
        else:
            assert w == pytest.approx([0.5, 0.5], abs=1e-6)


def test_anti_windup_helps_when_the_amplifier_saturates(nominal):
    """On the identified model, with a strong weight, a vibration large enough to saturate the amplifier
    decays faster with the observer-form anti-windup than without."""
    d = VIBRATION["loop_shaping"](weight_gain=60.0).designs(nominal)[0].design
    G = d.plant
    x0 = np.linalg.pinv(G.C) @ np.array([300.0])  # 300 m/s² of ringing at the stop
    ends = {}
    for aw in (True, False):
        cp, st = pack_controller(d, 10.0, anti_windup=aw)
        out = simulate_loop(G, cp, st, 600, x0=x0)
        ends[aw] = (np.mean(np.abs(out["u"]) >= 10.0 * (1 - 1e-12)), np.abs(out["y"][300:]).max())
    assert ends[True][0] > 0.02  # it does saturate
    assert ends[True][1] < ends[False][1]


def test_the_loop_runs_and_logs_the_piezo_command():
    run = simulate(paper_scenario("table4_dm", [*BENT, 'vibration.kind="loop_shaping"']))
    assert run["u_aux"].shape[1] == 2 and np.abs(run["u_aux"]).max() > 0.1
    assert np.all((run["piezo_voltage"] >= 0.0) & (run["piezo_voltage"] <= 400.0))
    assert "loop_shaping" in run.meta["vibration"]


def test_loop_shaping_without_patches_is_refused():
    with pytest.raises(ScenarioError, match="piezo"):
        prepare(paper_scenario("table4_dm", ["plant.bending_hz=40", "plant.substeps=4",
                                             "sensor.accelerometer=true", 'vibration.kind="loop_shaping"']))
