"""The fit's helpers (:mod:`pkmctl.calibrate.fit`): the cost's flattest direction, the starts refitted."""

from __future__ import annotations

import numpy as np
import pytest

from pkmctl.calibrate.fit import flattest_direction


def test_two_parameters_that_act_alike_have_their_difference_as_the_flattest_direction():
    """Two columns that differ by 1 % (a delay and a current loop's lag): the cost rises least along
    their difference, unit length, its largest component positive."""
    rng = np.random.default_rng(0)
    a, c = rng.standard_normal(500), rng.standard_normal(500)
    J = np.column_stack([a, a + 0.01 * rng.standard_normal(500), c])
    d = flattest_direction(J)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    assert abs(d[0] + d[1]) < 0.02 and abs(d[2]) < 0.02 and d.max() == np.abs(d).max()


def test_no_free_parameter_has_no_direction():
    assert flattest_direction(np.zeros((10, 0))).size == 0


def test_a_start_that_ended_in_another_basin_is_not_refitted_on_the_replicates():
    """Ends costing 7 times the lowest lay in another basin; the continued fit's start always stays."""
    from pkmctl.calibrate.fit import OTHER_BASIN, in_the_basin

    starts = [np.full(2, k / 10) for k in range(4)]
    kept = in_the_basin(starts, [1.2e5, 7.0 * 1.5e5, OTHER_BASIN * 1.2e5, 9e9])
    assert [s[0] for s in kept] == [0.0, 0.2, 0.3]
