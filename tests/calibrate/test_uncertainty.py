"""The intervals' quantile and the combination of the estimate's deviations
(:mod:`pkmctl.calibrate.uncertainty`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import t

from pkmctl.calibrate.uncertainty import Z95, combined_std, quantile95


def test_a_deviation_known_from_the_model_takes_the_normal_quantile():
    assert quantile95([(np.array([4.0]), math.inf)])[0] == pytest.approx(Z95)


def test_one_estimated_part_takes_students_quantile_at_its_degrees_of_freedom():
    assert quantile95([(np.array([4.0]), 4.0)])[0] == pytest.approx(t.ppf(0.975, 4))


def test_two_equal_parts_add_their_degrees_of_freedom():
    """Welch–Satterthwaite: ``(v + v)² / (v²/ν + v²/ν) = 2ν``."""
    v = np.array([0.3])
    assert quantile95([(v, 4.0), (v, 4.0)])[0] == pytest.approx(t.ppf(0.975, 8))


def test_a_known_part_that_dominates_brings_the_quantile_back_towards_the_normal():
    q = quantile95([(np.array([100.0]), math.inf), (np.array([1.0]), 4.0)])[0]
    assert Z95 < q < 1.001 * Z95


def test_the_replicates_rule_where_their_interval_is_widest_with_their_degrees_of_freedom():
    """The replicates redraw the log's noise and the model's: their spread is the whole deviation,
    not a part added to the others; the sandwich and the jackknife stay as floors."""
    std, q = combined_std(np.array([0.01, 0.3]), np.array([0.02, 0.01]), np.array([0.1, 0.2]),
                          blocks=4, seeds=4)
    assert std.tolist() == pytest.approx([0.1, 0.3])
    assert q[0] == pytest.approx(t.ppf(0.975, 4)) and q[1] == pytest.approx(Z95)


def test_a_part_that_grows_never_narrows_the_interval():
    """A sandwich deviation just above the replicates' must not swap their t quantile (4 degrees of
    freedom: 2.78) for the normal one (1.96): the half-width is the widest part's."""
    rep = np.array([1.0])
    widths = []
    for sandwich in (0.5, 0.99, 1.0, 1.01, 1.2, 1.5):
        std, q = combined_std(np.array([sandwich]), np.zeros(1), rep, blocks=4, seeds=4)
        assert std[0] == pytest.approx(max(sandwich, 1.0))
        widths.append(float(q[0] * std[0]))
    assert widths == sorted(widths)
    assert widths[3] == pytest.approx(t.ppf(0.975, 4) * 1.0)  # 1.01 × 1.96 < 2.78


def test_without_refits_the_larger_of_the_sandwich_and_the_jackknife_rules():
    std, q = combined_std(np.array([0.03, 0.01]), np.array([0.01, 0.02]), np.zeros(2), blocks=4, seeds=0)
    assert std.tolist() == pytest.approx([0.03, 0.02])
    assert q[0] == pytest.approx(Z95) and q[1] == pytest.approx(t.ppf(0.975, 3))  # the jackknife: 3 dof
