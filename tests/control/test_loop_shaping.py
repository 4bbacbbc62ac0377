"""Glover–McFarlane loop shaping of the piezo damping loop: synthesis, discretisation, anti-windup."""

import numpy as np
import pytest

from pkmctl.control.anti_windup import (
    ControllerPacked,
    anti_windup_gain,
    controller_offsets,
    loop_shaping_step,
    pack_controller,
    settling_time,
    simulate_loop,
)
from pkmctl.control.coprime_factors import (
    gamma_min_hankel,
    ncf_controller,
    ncf_riccati,
    normalized_left_coprime,
)
from pkmctl.control.glover_mcfarlane import (
    band_damping,
    discretise_design,
    loop_responses,
    loop_shaping_design,
    margin_sweep,
)
from pkmctl.control.hinf_routes import compare_routes
from pkmctl.errors import SynthesisError
from pkmctl.lti import (
    StateSpace,
    as_state_space,
    band_pass_weight,
    c2d,
    closed_loop_poles,
    d2c_bilinear,
    four_block,
    hinf_norm,
    series,
    stability_margin,
)
from pkmctl.plant.piezo import Amplifier, amplifier_step
from pkmctl.vibration import reduced_model as rm

TS = 0.5e-3
F_MODE, ZETA_MODE, K_HF = 30.0, 0.02, 0.5  # a 30 Hz mode, ζ = 0.02; 0.5 m/s² per V above it
AMP = Amplifier(gain=40.0)  # the output range saturates first, at ±5 V in


def _plant() -> StateSpace:
    """Amplifier input (V) → platform acceleration (m/s²): the amplifier lag, then ``k s²/Δ``.

    States ``[amplifier output about the bias (V), modal displacement, modal velocity]``.
    """
    w, wa, g = 2 * np.pi * F_MODE, 2 * np.pi * AMP.bandwidth_hz, K_HF / AMP.gain
    A = np.array([[-wa, 0, 0], [0, 0, 1], [g, -w * w, -2 * ZETA_MODE * w]])
    B = np.array([[wa * AMP.gain], [0], [0]])
    return StateSpace(A, B, [[g, -w * w, -2 * ZETA_MODE * w]], [[0.0]])


G = _plant()
GD = c2d(G, TS, "zoh")
W1 = band_pass_weight(F_MODE, 2.0, 0.7)  # the recommended weight
W1D = c2d(W1, TS, "tustin", F_MODE)


@pytest.fixture(scope="module")
def design():
    return loop_shaping_design(G, W1, None, margin=0.1)


@pytest.fixture(scope="module")
def discrete():
    return loop_shaping_design(GD, W1D, None, margin=0.1, route="discrete")


# --- synthesis -------------------------------------------------------------------------------


def test_continuous_design_stabilises_with_the_guaranteed_margin(design):
    assert np.all(design.closed_loop_poles().real < 0)
    b = design.achieved_margin()
    assert design.epsilon_claimed * (1 - 1e-9) <= b <= design.epsilon_max * (1 + 1e-9)


def test_achieved_margin_tends_to_epsilon_max_with_the_margin():
    sweep = margin_sweep(G, W1, None, margins=(1e-6, 1e-3, 0.1, 1.0))
    b, claim, emax = sweep["epsilon_achieved"], sweep["epsilon_claimed"], sweep["epsilon_max"]
    assert np.all(b >= claim * (1 - 1e-9)) and np.all(b <= emax * (1 + 1e-9))
    assert b[0] == pytest.approx(claim[0], rel=1e-6)  # margin 1e-6: b = 1/γ to 1e-6
    assert b[1] == pytest.approx(claim[1], rel=1e-4)
    assert np.all(np.diff(b) < 0)


def test_gamma_min_equals_the_hankel_norm_formula():
    Gs = series(W1, G)
    assert ncf_riccati(Gs).gamma_min == pytest.approx(gamma_min_hankel(Gs), rel=1e-8)
    Gsd = series(W1D, GD)
    gd = ncf_riccati(Gsd).gamma_min
    assert gd == pytest.approx(gamma_min_hankel(Gsd), rel=1e-8)
    # the bilinear map preserves the normalised coprime factors' Hankel norm
    assert gd == pytest.approx(ncf_riccati(d2c_bilinear(Gsd)).gamma_min, rel=1e-9)


@pytest.mark.parametrize("discrete_time", [False, True])
def test_coprime_factors_are_normalised(discrete_time):
    Gs = series(W1D, GD) if discrete_time else series(W1, G)
    f = np.geomspace(0.5, 990.0, 40)
    NM = normalized_left_coprime(Gs).freqresp(f)
    np.testing.assert_allclose(np.einsum("kij,klj->kil", NM, NM.conj())[:, 0, 0].real, 1.0, atol=1e-9)
    # and G_s = M̃⁻¹Ñ
    np.testing.assert_allclose(NM[:, 0, 0] / NM[:, 0, 1], Gs.freqresp(f)[:, 0, 0], rtol=1e-8)


def test_balancing_conditions_the_riccati_equations_without_changing_the_design():
    raw = loop_shaping_design(G, W1, None, 0.1, balance=False)
    bal = loop_shaping_design(G, W1, None, 0.1, balance=True)
    assert bal.gamma_min == pytest.approx(raw.gamma_min, rel=1e-12)
    assert max(r.condition for r in bal.reports) < 1e3
    assert bal.achieved_margin() == pytest.approx(raw.achieved_margin(), rel=1e-9)


def test_the_loop_damps_the_mode(discrete):
    assert band_damping(GD.poles(), 10, 90, TS) == pytest.approx(ZETA_MODE, rel=1e-6)
    poles = discrete.closed_loop_poles()
    assert np.all(np.abs(poles) < 1)
    assert band_damping(poles, 10, 90, TS) > 10 * ZETA_MODE


# --- discrete time ---------------------------------------------------------------------------


def test_direct_discrete_routes_meet_their_claim(discrete):
    wplane = loop_shaping_design(GD, W1D, None, 0.1, route="w-plane")
    assert wplane.gamma_min == pytest.approx(discrete.gamma_min, rel=1e-9)
    for d in (discrete, wplane):
        assert np.all(np.abs(d.closed_loop_poles()) < 1)
        assert d.epsilon_claimed * (1 - 1e-9) <= d.achieved_margin() <= d.epsilon_max * (1 + 1e-9)


def test_tustin_discretisation_keeps_the_margin_of_the_recommended_design(design):
    dd = discretise_design(design, TS, prewarp_hz=F_MODE)
    assert np.all(np.abs(dd.closed_loop_poles()) < 1)
    assert dd.achieved_margin() == pytest.approx(design.achieved_margin(), rel=0.01)


def test_tustin_route_loses_the_margin_of_near_optimal_designs():
    # a high-gain weight and a small margin: the continuous claim is not met after Tustin, the
    # direct discrete design meets its own
    W1_hi = band_pass_weight(F_MODE, 20.0, 0.7)
    rows = {r.route: r for r in compare_routes(G, W1_hi, None, TS, 0.01, F_MODE, slycot=False)}
    assert rows["tustin"].shortfall > 0.2
    assert rows["discrete"].shortfall <= 1e-9 and rows["w-plane"].shortfall <= 1e-9


def test_bilinear_map_is_inverted_and_warps_frequency_as_tan():
    Gw = d2c_bilinear(GD)
    f = np.array([1.0, 30.0, 300.0, 900.0])
    np.testing.assert_allclose(c2d(Gw, TS, "tustin").freqresp(f), GD.freqresp(f), rtol=1e-10)
    fw = np.tan(np.pi * f * TS) / (np.pi * TS)
    np.testing.assert_allclose(Gw.freqresp(fw), GD.freqresp(f), rtol=1e-10)


def test_prewarped_tustin_is_exact_at_the_prewarp_frequency():
    W1p = c2d(W1, TS, "tustin", prewarp_hz=F_MODE)
    assert W1p.freqresp([F_MODE])[0, 0, 0] == pytest.approx(1.0 * 2.0, rel=1e-10)


# --- SciPy against SLICOT (slycot / python-control) ------------------------------------------


def test_scipy_and_slicot_give_the_same_designs():
    pytest.importorskip("slycot")
    pytest.importorskip("control")
    rows = compare_routes(G, W1, None, TS, 0.1, F_MODE)
    by = {(r.route, r.solver): r for r in rows}
    assert not [r.error for r in rows if r.error]
    for route, other in (("continuous", "slycot sb10fd"), ("tustin", "slycot sb10fd"),
                         ("discrete", "slycot sb10dd")):
        assert by[(route, other)].epsilon_achieved == pytest.approx(by[(route, "scipy")].epsilon_achieved,
                                                                    rel=1e-7)
    # python-control's hinfsyn iterates γ down to the optimum: it finds γ_min
    assert by[("continuous", "python-control hinfsyn")].gamma == pytest.approx(
        by[("continuous", "scipy")].gamma_min, rel=1e-6)


@pytest.mark.parametrize("discrete_time", [False, True])
def test_hinf_norm_agrees_with_slicot_ab13dd(design, discrete, discrete_time):
    control = pytest.importorskip("control")
    pytest.importorskip("slycot")
    d = discrete if discrete_time else design
    T = four_block(d.shaped, d.K_inf)
    ours = hinf_norm(T)[0]
    theirs = control.linfnorm(control.ss(T.A, T.B, T.C, T.D, T.dt))[0]
    assert ours == pytest.approx(float(theirs), rel=1e-8)


# --- design data -----------------------------------------------------------------------------


def test_loop_responses_are_consistent(design):
    f = np.geomspace(1, 900, 50)
    r = loop_responses(design, f)
    L = -design.plant.freqresp(f)[:, 0, 0] * design.K.freqresp(f)[:, 0, 0]
    np.testing.assert_allclose(r["S"][:, 0], np.abs(1 / (1 + L)), rtol=1e-10)
    np.testing.assert_allclose(r["T"][:, 0], np.abs(L / (1 + L)), rtol=1e-10)
    np.testing.assert_allclose(r["G_s"][:, 0], r["G"][:, 0] * np.abs(W1.freqresp(f)[:, 0, 0]), rtol=1e-9)


# --- amplifier, compiled step, anti-windup ---------------------------------------------------


def test_amplifier_saturates_at_its_output_range_and_lags_like_its_model():
    assert AMP.input_limit == pytest.approx(5.0)
    ap, st = AMP.packed(TS), np.zeros(1)
    out = [amplifier_step(ap, st, 10.0) for _ in range(40)]
    assert out[-1] == pytest.approx(400.0) and max(out) <= 400.0
    st[:] = 0.0
    assert min(amplifier_step(ap, st, -30.0) for _ in range(40)) == pytest.approx(0.0)
    st[:] = 0.0
    lin = c2d(AMP.linear(), TS, "zoh")
    x, v = np.zeros(1), np.sin(np.arange(50) * 0.3)
    for vk in v:
        x = lin.A @ x + lin.B[:, 0] * vk
        assert amplifier_step(ap, st, vk) - AMP.bias == pytest.approx((lin.C @ x)[0], abs=1e-9)


def test_compiled_step_equals_the_state_space_when_unsaturated(discrete):
    K = discrete.K
    for aw in (False, True):
        cp, st = pack_controller(discrete, 1e6, anti_windup=aw)
        x, u = np.zeros(K.n_states), np.zeros(1)
        for yk in np.random.default_rng(0).standard_normal(300):
            ret = loop_shaping_step(cp, st, np.array([yk]), u)
            expect = (K.C @ x + K.D[:, 0] * yk)[0]
            x = K.A @ x + K.B[:, 0] * yk
            assert u[0] == ret == pytest.approx(expect, rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(st[:K.n_states], x, rtol=1e-12, atol=1e-12)


def test_compiled_step_saturates_and_feeds_the_excess_back(discrete):
    K = discrete.K
    H = anti_windup_gain(discrete)
    y = np.array([50.0])  # m/s²: the raw command is far beyond ±5 V
    for aw in (False, True):
        cp, st = pack_controller(discrete, AMP.input_limit, H, anti_windup=aw)
        x0 = np.random.default_rng(1).standard_normal(K.n_states) * 10
        st[:K.n_states] = x0
        u = np.zeros(1)
        loop_shaping_step(cp, st, y, u)
        raw = (K.C @ x0 + K.D[:, 0] * y)[0]
        assert abs(raw) > AMP.input_limit and u[0] == pytest.approx(np.sign(raw) * AMP.input_limit)
        expect = K.A @ x0 + K.B[:, 0] * y[0] + (H[:, 0] * (u[0] - raw) if aw else 0.0)
        np.testing.assert_allclose(st[:K.n_states], expect, rtol=1e-12, atol=1e-9)


def test_packed_layout_is_named():
    K = StateSpace(np.diag([0.5, 0.2]), [[1.0], [2.0]], [[3.0, 4.0]], [[5.0]], TS)
    cp, st = pack_controller(K, 5.0, H=[[0.1], [0.2]])
    off = controller_offsets(2, 1, 1)
    P = ControllerPacked
    assert (cp[P.N_STATES], cp[P.N_MEAS], cp[P.N_CTRL], cp[P.U_LIMIT], cp[P.ANTI_WINDUP]) == (2, 1, 1, 5, 1)
    np.testing.assert_array_equal(cp[off["A"]:off["B"]], [0.5, 0, 0, 0.2])
    np.testing.assert_array_equal(cp[off["C"]:off["D"]], [3, 4])
    np.testing.assert_array_equal(cp[off["H"]:off["end"]], [0.1, 0.2])
    assert cp.size == off["end"] and st.size == 2 * 2 + 1


def _settling(d, aw, v0=1.0, n=16000):
    """Stop-point vibration: modal velocity v0 (m/s, 188 m/s² of acceleration at 30 Hz)."""
    cp, st = pack_controller(d, AMP.input_limit, anti_windup=aw)
    out = simulate_loop(GD, cp, st, n, x0=[0.0, 0.0, v0])
    saturated = np.mean(np.abs(out["u"]) >= AMP.input_limit * (1 - 1e-12))
    return settling_time(out["y"], TS, 0.02), saturated


def test_anti_windup_removes_the_windup_of_a_resonant_controller():
    # a narrow band-pass weight (ζ_w = 0.05) makes a resonant controller, which winds up when the
    # amplifier saturates: measured by the time the acceleration envelope takes to fall to 2 % of
    # its peak after a stop-point vibration of 188 m/s²
    d = loop_shaping_design(GD, c2d(band_pass_weight(F_MODE, 2.0, 0.05), TS, "tustin", F_MODE),
                               None, 0.1, "discrete")
    t_without, sat = _settling(d, aw=False)
    t_with, _ = _settling(d, aw=True)
    assert sat > 0.02  # the amplifier does saturate
    assert t_with < 0.75 * t_without


def test_anti_windup_is_harmless_on_the_recommended_design(discrete):
    t_without, sat = _settling(discrete, aw=False)
    t_with, _ = _settling(discrete, aw=True)
    assert sat > 0.02
    assert t_with <= 1.02 * t_without


def test_model_consistent_gain_needs_a_discrete_route_design(design):
    with pytest.raises(SynthesisError, match="discrete"):
        anti_windup_gain(design)
    with pytest.raises(SynthesisError, match="spectral radius"):
        anti_windup_gain(loop_shaping_design(GD, W1D, None, 0.1, "discrete"), "hanus")


def test_gamma_below_gamma_min_is_refused():
    Gs = series(W1, G)
    ric = ncf_riccati(Gs)
    with pytest.raises(SynthesisError, match="γ_min"):
        ncf_controller(Gs, 0.99 * ric.gamma_min, ric)


def test_a_design_on_the_identified_model_damps_the_true_plant():
    # identification experiment on the true plant (PRBS, 10 % noise), a mode and a real pole for
    # the amplifier, no feedthrough; the design is verified on the true sampled plant
    u = rm.prbs(12, 4, periods=5, seed=3)
    clean = rm.simulate_experiment(G, u, 1 / TS)
    y = clean + 0.1 * np.std(clean) * np.random.default_rng(7).standard_normal(u.size)
    fit = rm.identify(u, y, 1 / TS, 1, period=4095 * 4, band_hz=(5, 400), n_real=1, feedthrough=False)
    assert fit.frequencies_hz[0] == pytest.approx(F_MODE, rel=0.01)
    d = loop_shaping_design(c2d(as_state_space(fit), TS, "zoh"), W1D, None, 0.1, "discrete")
    poles = closed_loop_poles(GD, d.K)
    assert np.all(np.abs(poles) < 1)
    assert band_damping(poles, 10, 90, TS) > 10 * ZETA_MODE
    b_true = stability_margin(series(W1D, GD), d.K_inf)
    assert b_true == pytest.approx(d.achieved_margin(), rel=0.02)
