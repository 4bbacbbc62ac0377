"""The kernels' bundles: a kernel advances and writes the very arrays its bundle was made of (what the
loop's and the session's Python side read afterwards), a batch's bundle has the run axis on every array
and on nothing else, and each constructor takes every field once."""

import inspect
import pickle

import numpy as np
from numba import types

from pkmctl.bundles import LOOP, LOOPS, PERIOD, STEPS, flat, new_loop, new_period, steps_of
from pkmctl.closed_loop import closed_loop
from pkmctl.context import BuildContext
from pkmctl.loop import loop_bundle, prepare
from pkmctl.runtime.kernel import bind, rt_period, work_arrays
from pkmctl.scenario import load_scenario
from pkmctl.supervisor import SupervisorState
from pkmctl.telemetry.ring import off as ring_off


def test_the_loop_advances_the_states_and_fills_the_logs_it_was_given():
    prepared = prepare(load_scenario("table4_dm"))
    arrays, logs = prepared.arrays(), prepared.logs()
    before = {name: arrays[name].copy() for name in ("observer_state", "controller_state")}
    status, k, _ = closed_loop(loop_bundle(prepared.kernels(), arrays, prepared.settings(), logs))
    assert k == prepared.periods
    for name in ("observer_state", "controller_state"):
        assert not np.array_equal(arrays[name], before[name]), f"{name} was not advanced in place"
        width = logs[name].shape[1]
        np.testing.assert_array_equal(logs[name][-1], arrays[name][:width])  # the last row logged is it
    assert np.abs(logs["q_m"][-1]).max() > 0.0 and np.isfinite(logs["x"]).all()


def test_a_batch_bundle_stacks_every_array_and_shares_the_steps_and_settings():
    for (name, one), many in zip(_leaves(LOOP), (t for _, t in _leaves(LOOPS)), strict=True):
        if isinstance(one, types.Array):
            assert many.ndim == one.ndim + 1 and many.dtype == one.dtype and many.layout == "C", name
        else:
            assert many == one, f"{name} is shared by a batch's runs"


def test_each_constructor_takes_every_field_once():
    loop = [STEPS, *flat(LOOP, functions=False)]
    for constructor, fields in ((new_loop, loop), (new_period, flat(PERIOD))):
        names = list(inspect.signature(constructor.py_func).parameters)
        assert len(names) == len(set(names)) == len(fields)
        assert constructor.signatures[0] == tuple(fields)
    assert len(flat(LOOP)) == len(flat(LOOP, functions=False)) + len(STEPS.field_dict)


def test_a_combination_of_steps_is_bound_once():
    prepared = prepare(load_scenario("table4_dm"))
    assert steps_of(prepared.kernels()) is steps_of(prepare(load_scenario("table4_dm")).kernels())
    other = prepare(load_scenario("table4_pd")).kernels()
    assert steps_of(other) is not steps_of(prepared.kernels())


def test_a_runtime_period_writes_the_session_arrays_it_was_bound_to():
    sc = load_scenario("table4_dm")
    prepared = prepare(sc)
    n, m, rows = prepared.n, len(prepared.robot.axes), 3
    sp, sst = sc.safety.build(BuildContext(prepared.robot, sc.simulation.Ts, reference=prepared.reference,
                                           act=True))
    work = work_arrays(n, m)
    logs = {name: np.zeros((rows,) + log.shape[1:]) for name, log in prepared.logs().items()}
    drives = (np.full(n, prepared.delta), np.ones(n), np.zeros(n, dtype=np.int64))
    period = bind(prepared.observer, prepared.controller, (sp, sst), prepared.vhat0.copy(),
                  prepared.reference.rows(), prepared.robot.packed(), drives, sc.simulation.Ts, work, logs)
    counts = np.round(prepared.reference.q[0] / prepared.delta).astype(np.int64)
    for k in range(rows):
        mode = rt_period(k, k, k, counts, True, False, False, period, ring_off())
        np.testing.assert_array_equal(logs["tau_all"][k, n:], work["tau_out"])  # what the session sends
        np.testing.assert_array_equal(work["tau_prev"], work["tau_out"])
        assert mode == int(sst[SupervisorState.MODE])
    np.testing.assert_allclose(work["qm"], counts * prepared.delta)
    assert np.abs(work["tau_out"]).max() > 0.0  # the DM holds the robot against gravity


def test_the_bundles_types_pickle_so_their_kernels_load_from_the_cache():
    """Numba's on-disk cache keys a kernel by its signature, pickled: a bundle's type that does not
    pickle (a class Python cannot find by its name) recompiles its kernels in every process."""
    for typ in (LOOP, LOOPS, PERIOD):
        assert pickle.loads(pickle.dumps(typ)) == typ


def _leaves(typ, prefix=""):
    """(name, type) of every field of a bundle's type, nested bundles' by their own, in order."""
    out = []
    for name, t in typ.field_dict.items():
        if hasattr(t, "field_dict"):
            out.extend(_leaves(t, f"{prefix}{name}."))
        else:
            out.append((prefix + name, t))
    return out
