"""The runtime's period kernel: a period without a fresh sample extrapolates the measurement and leaves
the observer alone; a fresh sample after a gap of robot periods steps the observer once per period."""

import numpy as np

from pkmctl.bundles import new_period
from pkmctl.context import BuildContext
from pkmctl.loop import prepare
from pkmctl.runtime.kernel import rt_period
from pkmctl.scenario import load_scenario
from pkmctl.telemetry.ring import off as ring_off

K = 100
"""Fresh periods before the stale one: 0.05 s into the Table 4 motion, near its peak speed."""


def _state(sc, prepared):
    n, Ts = prepared.n, sc.simulation.Ts
    return {"ostate": prepared.observer.state0.copy(), "vhat": prepared.vhat0.copy(),
            "cstate": prepared.controller.state0.copy(),
            "supervisor": sc.safety.build(BuildContext(prepared.robot, Ts, reference=prepared.reference,
                                                       act=True)),
            "qm": np.zeros(n), "tau_prev": np.zeros(n), "link": np.zeros(2 + 2 * n)}


def _logs(prepared, rows):
    n, obs, ctrl = prepared.n, prepared.observer.logged, prepared.controller.logged
    return {"q_m": np.zeros((rows, n)), "qdot_hat": np.zeros((rows, n)), "tau_all": np.zeros((rows, 2 * n)),
            "observer_state": np.zeros((rows, obs)), "controller_state": np.zeros((rows, ctrl)),
            "supervisor_mode": np.zeros(rows)}


def _bundle(prepared, state, logs):
    """The period's bundle on ``state``'s and ``logs``' own arrays (so a test reads and sets them)."""
    n, obs, ctrl = prepared.n, prepared.observer, prepared.controller
    sp, sst = state["supervisor"]
    return new_period(
        observer_step=obs.step, observer_params=obs.params, observer_state=state["ostate"],
        controller_step=ctrl.step, controller_params=ctrl.params, controller_state=state["cstate"],
        supervisor_params=sp, supervisor_state=sst, **{f"log_{name}": log for name, log in logs.items()},
        reference=prepared.reference.rows(), robot=prepared.robot.packed(), vhat=state["vhat"],
        joint_per_count=np.full(n, prepared.delta), direction=np.ones(n), offset=np.zeros(n, dtype=np.int64),
        Ts=prepared.scenario.simulation.Ts, qm=state["qm"], X=np.zeros(len(prepared.robot.axes)),
        tau_prev=state["tau_prev"], tau_cmd=np.zeros(n), tau_out=np.zeros(n), link=state["link"],
        facts=np.zeros(4))


def _period(prepared, k, counter, counts, fresh, state, logs, row=None):
    """One period of the runtime's kernel on ``counts``; the joint angles and estimate after it."""
    period = state.setdefault(("period", id(logs)), _bundle(prepared, state, logs))
    rt_period(k, k if row is None else row, counter, counts, fresh, False, False, period, ring_off())
    return state["qm"].copy(), state["vhat"].copy()


def _counts(prepared, k):
    return np.round(prepared.reference.q[k] / prepared.delta).astype(np.int64)


def test_a_stale_period_extrapolates_the_joint_angles_along_the_estimate():
    sc = load_scenario("table4_dm")
    prepared = prepare(sc)
    state, logs = _state(sc, prepared), _logs(prepared, K + 1)
    for k in range(K):  # fresh samples along the reference: the robot is moving
        qm, vhat = _period(prepared, k, k, _counts(prepared, k), True, state, logs)
    counts = _counts(prepared, K - 1)
    assert np.allclose(qm, counts * prepared.delta)
    before, v_before, observer = qm.copy(), vhat.copy(), state["ostate"].copy()
    assert np.abs(v_before).max() > 1.0  # rad/s
    qm, vhat = _period(prepared, K, K - 1, counts, False, state, logs)  # the same sample again: stale
    Ts = sc.simulation.Ts
    assert np.array_equal(qm, before + v_before * Ts), "the measurement goes on along the estimate"
    assert np.array_equal(logs["q_m"][K], qm)  # and logged so
    assert np.array_equal(state["ostate"], observer) and np.array_equal(vhat, v_before), "the observer waits"


def test_a_fresh_sample_after_a_gap_steps_the_observer_once_per_robot_period():
    """A sample ``g`` robot periods after the previous one gives the observer the state it has after ``g``
    steps on the samples between them (interpolated), as if no period had been missed; treated as one
    period instead, the high-gain observer's estimate jumps."""
    sc = load_scenario("table4_dm")
    prepared = prepare(sc)
    gap = 40  # 20 ms: the robot process stalled, then caught up
    caught, one_step, direct = _state(sc, prepared), _state(sc, prepared), _state(sc, prepared)
    logs = _logs(prepared, K + gap + 2)
    for k in range(K):
        for s in (caught, one_step, direct):
            _period(prepared, k, k, _counts(prepared, k), True, s, logs)
    q0, q1 = _counts(prepared, K - 1) * prepared.delta, _counts(prepared, K - 1 + gap) * prepared.delta
    for j in range(1, gap):  # what the observer would have done, stepped on each interpolated sample
        q = q0 + j / gap * (q1 - q0)
        prepared.observer.step(prepared.robot.packed(), prepared.observer.params, direct["ostate"], q,
                                 direct["tau_prev"], prepared.reference.rows()[K], direct["vhat"])
    direct["link"][0] = K - 2 + gap  # stepped already: its last period is the period's own step
    _, v_direct = _period(prepared, K, K - 1 + gap, _counts(prepared, K - 1 + gap), True, direct, logs)
    _, v_caught = _period(prepared, K, K - 1 + gap, _counts(prepared, K - 1 + gap), True, caught, logs)
    np.testing.assert_allclose(v_caught, v_direct, rtol=1e-12, atol=1e-12)
    one_step["link"][0] = K - 2 + gap  # the counter says one period: the gap looks like one
    _, v_jump = _period(prepared, K, K - 1 + gap, _counts(prepared, K - 1 + gap), True, one_step, logs)
    mean_speed = (q1 - q0) / (gap * sc.simulation.Ts)  # what the samples tell of the gap
    assert np.abs(v_caught - mean_speed).max() < 0.3 * np.abs(mean_speed).max()
    wild = np.abs(v_jump).max()  # a gap taken for one period: beyond the speed reflex's 25 rad/s
    assert wild > 2 * np.abs(mean_speed).max() and wild > sc.safety.v_max
