"""The kernels' compiler: copy propagation removes the reference counting of inlined arguments."""

import re

import numpy as np
from numba import njit

from pkmctl import compiler
from pkmctl.compiler import kernel


@njit(inline="always")
def _first_out_of_range(a, x, y):
    for i in range(x.shape[0]):
        if x[i] > a:
            return i + 1
        if y[i] < -a:
            return -(i + 1)
    return 0


@njit(inline="always")
def _step(a, x, y, out):
    code = _first_out_of_range(a, x, y)
    if code != 0:
        for i in range(out.shape[0]):
            out[i] = 0.0
        return code
    for i in range(x.shape[0]):
        out[i] = 0.5 * x[i] + y[i]
    return 0


def _periods(a, x, y, out, steps):
    """The shape of the loop's period: inlined helpers with arrays in, early returns, a loop around."""
    s = 0
    for _ in range(steps):
        s += _step(a, x, y, out)
        s += _step(a, out, x, y)
    return s


def _increfs(dispatcher) -> int:
    llvm = next(iter(dispatcher.inspect_llvm().values()))
    return len(re.findall(r"call \w+ @NRT_incref", llvm))


def test_this_numba_runs_the_copy_propagation_passes():
    assert compiler.PROPAGATES_COPIES


def test_inlined_array_arguments_cost_no_reference_counting_in_the_period():
    plain, fast = njit(_periods), kernel(cache=False)(_periods)  # cached code cannot be inspected
    for f in (plain, fast):
        f(1.0, np.ones(3), np.ones(3), np.zeros(3), 1)
    assert _increfs(plain) > 0  # what the passes are for (if a Numba stops doing this, they are dead)
    assert _increfs(fast) == 0


def test_the_passes_change_no_result():
    plain, fast = njit(_periods), kernel(cache=False)(_periods)
    rng = np.random.default_rng(3)
    for a in (10.0, 1.5, 0.2):  # no branch taken, some, most
        x, y = rng.normal(size=4), rng.normal(size=4)
        runs = [(f(a, x.copy(), y.copy(), out := np.zeros(4), 50), out) for f in (plain, fast)]
        assert runs[0][0] == runs[1][0]
        np.testing.assert_array_equal(runs[0][1], runs[1][1])


@njit
def _tail(a):
    return a[1:]  # a view, made by a call the caller's IR does not see into


def _write_through_a_view(a, i):
    b = _tail(a)
    b[i] = 5.0  # b is not read again: a dead-code removal that does not know b aliases a drops this
    return 0


def test_a_write_through_a_view_from_a_call_is_kept():
    a = np.zeros(3)
    kernel(cache=False)(_write_through_a_view)(a, 1)
    np.testing.assert_array_equal(a, [0.0, 0.0, 5.0])


def test_a_generator_compiles_as_with_numba():
    def gen(x, c):
        y = x
        if c:
            y = x + 1.0
        for k in range(3):
            yield y + k

    assert list(kernel(cache=False)(gen)(1.0, True)) == list(njit(gen)(1.0, True)) == [2.0, 3.0, 4.0]
