"""Section 5 formulas against numerical maximisers and dense sampling."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pkmctl.analysis import stability as sa
from pkmctl.errors import PkmctlError
from pkmctl.robots import Par2
from pkmctl.trajectory import PickAndPlace, sample_reference


@settings(max_examples=200, deadline=None)
@given(st.floats(1.0, 500.0), st.floats(1.01, 5.0), st.floats(0.01, 30.0))
def test_argmax_and_maximum_match_a_numerical_maximiser(d_max, ratio, eps):
    d_bar = ratio * d_max
    lo, hi = sa.positive_interval(d_max, d_bar, eps)
    s = np.linspace(lo, hi, 200_001)
    values = sa.f(s, d_max, d_bar, eps)
    i = int(np.argmax(values))
    assert sa.s_argmax(d_max, d_bar, eps) == pytest.approx(s[i], abs=2 * (hi - lo) / 200_000)
    assert sa.f_max(d_max, d_bar, eps) == pytest.approx(values[i], rel=1e-8, abs=1e-12)
    assert sa.f(hi, d_max, d_bar, eps) == pytest.approx(0.0, abs=1e-9 * d_max * hi)
    assert sa.f(1.1 * hi, d_max, d_bar, eps) < 0


def test_figure8_configuration_2_has_the_smaller_positive_region():
    n = sa.figure8_numbers()
    assert n["2"]["positive_interval_end"] < n["1"]["positive_interval_end"]
    assert n["2"]["f_max"] < n["1"]["f_max"]
    assert n["1"]["positive_interval_end"] == pytest.approx(200 * 0.3 / 20)


def test_analysis_refuses_dbar_not_above_dmax():
    with pytest.raises(PkmctlError, match="d_bar > d_max"):
        sa.s_argmax(10.0, 2.5, 20.0)


def test_inertia_bounds_enclose_a_dense_sampling():
    robot = Par2()
    ref = sample_reference(PickAndPlace(), robot, 0.0005)
    C_m, C_M = sa.inertia_bounds(robot, ref.q)
    dense = sample_reference(PickAndPlace(), robot, 0.00005)
    eig = np.linalg.eigvalsh(robot.inertia(dense.q))
    assert C_m <= eig.min() + 1e-6 and eig.max() <= C_M + 1e-6
    assert C_m >= robot.dynamics.I_a  # I_eq = I_a + J^T M J ≥ I_a
    box = sa.inertia_bounds_box(robot, (-0.27, 0.27), (0.85, 0.95))
    assert box[0] <= C_m and box[1] >= C_M


def test_residual_bound_decays_to_its_residual():
    b = sa.ResidualBound(C_m=0.2, C_M=0.3, k=42.0, gamma=0.3345, theta_M=0.25, eps=20.0,
                         d_max=40.0, d_bar=52.5)
    t = np.array([0.0, 0.001, 100.0])
    v = b(t, s0=1.0)
    assert v[0] == pytest.approx(b.C + b.residual)
    assert v[-1] == pytest.approx(b.residual)
    assert np.all(np.diff(v) < 0)


def test_design_curves_shrink_with_gamma_dbar_k_and_grow_with_eps(tmp_path):
    from pkmctl.experiments.stability import design_curves

    b = sa.ResidualBound(C_m=0.22, C_M=0.28, k=42.0, gamma=0.3345, theta_M=0.25, eps=20.0,
                         d_max=52.0, d_bar=52.5)
    curves, files = design_curves(b, tmp_path)
    for name in ("gamma", "d_bar", "k"):
        assert np.all(np.diff(curves[name]["residual_rad_s"]) < 0), name
    assert np.all(np.diff(curves["eps"]["residual_rad_s"]) > 0)
    assert files[0].exists()
