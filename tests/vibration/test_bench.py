"""The section 7.2 bench: its amplifier's saturation, its white force, and the H∞ loop in the linear
range and in deep saturation, with and without anti-windup."""

import numpy as np
import pytest

from pkmctl.experiments.piezo_bench import NOMINAL, Variant, paper_bench
from pkmctl.lti import modal_damping
from pkmctl.vibration import bench as vb

LINEAR, DEEP = 0.1e-3, 3.2e-3
"""Initial tip deflections, m: the amplifier never saturates at the first, saturates for the whole first
part of the decay at the second (``pkmctl reproduce piezo-bench``)."""


@pytest.fixture(scope="module")
def bench():
    return paper_bench(NOMINAL)


@pytest.fixture(scope="module")
def design(bench):
    return vb.design(bench, vb.SHAPED_PEAK)


@pytest.fixture(scope="module")
def narrow(bench, design):
    """The same bench's identification, a narrow-band weight (ζ_w = 0.05): a lightly damped controller."""
    return vb.design(bench, vb.SHAPED_PEAK, weight_zeta=0.05, identified=(design.fit, design.u, design.y))


def _played(bench, volts):
    """The amplifier's logged input and output under a held excitation, no controller."""
    n = 400
    s = vb._simulate(bench, np.zeros(bench.model.n_states), np.zeros(n), np.full(n, volts), None, False, 0)
    return s[:, 2], s[:, 3]


def test_the_amplifier_saturates_at_10_V_in_and_0_400_V_out(bench):
    v_in, v_out = _played(bench, 15.0)
    assert np.all(v_in == 10.0) and v_out.max() == pytest.approx(400.0, abs=1e-9)
    v_in, v_out = _played(bench, -15.0)
    assert np.all(v_in == -10.0) and v_out.min() == pytest.approx(0.0, abs=1e-9)
    _, v_out = _played(bench, 5.0)
    assert v_out[-1] == pytest.approx(200.0 + 20.0 * 5.0, rel=1e-9)  # 20 V/V about the 200 V bias


def test_the_white_force_has_the_asked_open_loop_rms(bench):
    s = vb.forced(bench, 1e-4, None, duration=20.0)
    m = vb.metrics(bench, s, skip=0.5)
    assert m["rms_tip_mm"] == pytest.approx(0.1, rel=0.05)


def test_the_loop_identified_on_the_bench_is_stable_on_the_true_arm_and_damps_its_first_mode(bench, design):
    assert design.mode_hz == pytest.approx(bench.arm.frequencies_hz()[0], rel=0.01)
    on = design.on_bench(bench)
    assert on["stable"]
    near = [z for f, z in zip(on["modes_hz"], on["damping"], strict=True) if 80.0 < f < 160.0]
    assert near and min(near) > 5 * bench.arm.damping_ratios()[0]  # 0.030 open loop


def test_in_the_linear_range_the_loop_cuts_settling_and_rms_and_anti_windup_changes_nothing(bench, design):
    none = vb.release(bench, LINEAR, None)
    runs = {aw: vb.release(bench, LINEAR, design, aw) for aw in (False, True)}
    m0 = vb.metrics(bench, none)
    for s in runs.values():
        m = vb.metrics(bench, s)
        assert m["saturated_s"] == 0.0
        assert m["settling_s"] < 0.3 * m0["settling_s"]  # measured: 20.5 against 133.5 ms
    np.testing.assert_array_equal(runs[False]["tip_m"], runs[True]["tip_m"])  # the observer form is K itself
    forced = [vb.metrics(bench, vb.forced(bench, LINEAR / 4, d), skip=0.2)["rms_tip_mm"]
              for d in (None, design)]
    assert forced[1] < 0.6 * forced[0]  # measured: −53 %


def test_deep_in_saturation_this_controller_does_not_wind_up(bench, design):
    """The project's band-pass weight (ζ_w = 0.7) gives a well-damped controller, whose state stays near
    the one the applied voltage would give: with or without anti-windup the saturated loop settles within
    one period of the first mode of each other, and its RMS agrees to 2 %."""
    assert modal_damping(design.design.K.poles(), bench.Ts)[1].min() > 0.3
    m = {aw: vb.metrics(bench, vb.release(bench, DEEP, design, aw)) for aw in (False, True)}
    assert m[True]["saturated_s"] > 0.03  # the first 30 ms and more at the 10 V limit
    assert abs(m[True]["settling_s"] - m[False]["settling_s"]) <= 1.0 / bench.arm.frequencies_hz()[0]
    assert m[True]["rms_tip_mm"] == pytest.approx(m[False]["rms_tip_mm"], rel=0.02)
    none = vb.metrics(bench, vb.release(bench, DEEP, None))
    assert m[True]["settling_s"] < 0.6 * none["settling_s"]  # still far better than no control


def test_a_lightly_damped_controller_winds_up_and_anti_windup_restores_it(bench, narrow):
    """With a narrow-band weight the controller rings at the mode: without anti-windup, the state it
    built up while saturated keeps driving the patches after the amplifier leaves its limit, and the arm
    settles much later (measured: 100 against 55.5 ms)."""
    assert modal_damping(narrow.design.K.poles(), bench.Ts)[1].min() < 0.06
    m = {aw: vb.metrics(bench, vb.release(bench, DEEP, narrow, aw)) for aw in (False, True)}
    assert m[False]["settling_s"] > 1.5 * m[True]["settling_s"]
    linear = {aw: vb.metrics(bench, vb.release(bench, LINEAR, narrow, aw))["settling_s"]
              for aw in (False, True)}
    assert linear[False] == linear[True]


def test_bad_amplitudes_are_refused(bench):
    with pytest.raises(ValueError, match="initial deflection"):
        vb.release(bench, 0.0, None)
    with pytest.raises(ValueError, match="RMS"):
        vb.forced(bench, float("nan"), None)


def test_a_stronger_patch_saturates_later_in_proportion():
    """The loop is specified on the identified plant: with the robot's larger k_p the controller's gain is
    lower in proportion, so the same arm motion asks the amplifier for fewer volts."""
    weak, strong = paper_bench(NOMINAL), paper_bench(Variant("robot", ideal_bonding=True))
    peak = []
    for b in (weak, strong):
        d = vb.design(b, vb.SHAPED_PEAK)
        peak.append(vb.metrics(b, vb.release(b, LINEAR, d))["peak_amplifier_V"])
    force = [b.arm.patch_force()[0] for b in (weak, strong)]
    assert peak[1] / peak[0] == pytest.approx(force[0] / force[1], rel=0.05)
