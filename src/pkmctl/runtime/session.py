"""The real-time runtime: a scenario's controller on a robot, in phases, safely.

A session runs, against any :class:`~pkmctl.hardware.interface.HardwareInterface`:

0. **pre-flight** — before anything is enabled: the robot is the one the scenario describes (its
   identity, in the backend's handshake), every component is built and compiled, and the rate is
   checked against the machine (:mod:`pkmctl.runtime.preflight`: refused with the figures when it
   cannot be kept, unless ``force``);
1. **enable** — ``activate()``: every drive to CiA 402 *operation enabled*; the first period follows
   at once (nothing is prepared after the drives are enabled, so no watchdog fires for it);
2. **soft start** — from wherever the robot is to the reference's start, a slow quintic in joint
   space (peak speed ``soft_speed``) under a low-gain PD with the nominal arm gravity, torque
   limited to ``soft_tau_max`` (skipped when the robot is already at the start within
   ``start_tolerance`` counts);
3. **experiment** — the scenario's reference, observer, controller and ``[safety]`` supervisor: the
   very compiled kernels :func:`pkmctl.loop.simulate` runs (:func:`pkmctl.runtime.kernel.rt_period`);
4. **return** — back to where the robot was at connect (if a soft start ran), then a short hold;
5. **disable** — ``deactivate()``: torque off, the brakes hold the robot.

Every period is paced by an absolute deadline aligned on the robot's cycle (the robot samples at its
sync ``t_k``; the controller wakes at ``t_k + phase·T``, reads, computes, writes before ``t_{k+1}``,
where the robot applies it), the garbage collector is off and every log is preallocated. After a
stall of whole periods (the process was not scheduled) the loop goes on at the period the robot's
clock is in, rather than running the missed periods back to back on samples that are no longer new
(the reference, one row per period run, resumes where it was: it is delayed by the stall); that
period counts as one missed deadline, and the observer catches up with the robot's counter.

**Stops** (IEC 60204-1's categories; the supervisor's, :mod:`pkmctl.supervisor`). A trip of the
supervisor, Ctrl-C or SIGTERM gives the controlled stop (category 1), then torque off at standstill.
When the controlled stop cannot be trusted (stale samples, a speed outside its envelope, a joint at
its limit, no standstill in time), or the robot reports a fault, or anything fails in this process
after the drives were enabled (an exception, a refused command), the stop is **category 0**: the
torque off at once and the drives told to quick stop, so that they brake by themselves; the session
goes on reading and logging, without commanding torque, until the robot reports it is at rest or
``brake_time`` has passed. Whatever happened, the session returns its whole log, with the stop in it,
and the experiment's :class:`~pkmctl.run.Run` in the simulation's format plus its timing.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import threading
import time
import traceback
from dataclasses import dataclass

import numpy as np

from pkmctl.clock import (
    Pacer,
    now_ns,
    realtime_privileges,
    release_memory_lock,
    restore_scheduling,
    scheduling,
)
from pkmctl.context import BuildContext
from pkmctl.errors import ScenarioError
from pkmctl.hardware.interface import Feedback, HardwareError
from pkmctl.runtime.kernel import bind, rt_period, work_arrays
from pkmctl.runtime.options import RuntimeOptions
from pkmctl.runtime.records import (
    PHASES,
    RuntimeResult,
    describe_trip,
    experiment_run,
    finite_torques,
    session_run,
)
from pkmctl.runtime.timing import timing_summary
from pkmctl.signals import handled
from pkmctl.supervisor import (
    STOPPED,
    TORQUE_OFF,
    SupervisorState,
    Trip,
    latch_external,
    trip_report,
)
from pkmctl.telemetry.ring import off as ring_off

__all__ = ["RuntimeOptions", "RuntimeResult", "Session", "PHASES", "PlantFacts", "SOFT", "EXPERIMENT",
           "RETURN", "robot_plant"]

SOFT, EXPERIMENT, RETURN = 0, 1, 2

_HALTED = frozenset({"switch on disabled", "ready to switch on", "switched on", "fault",
                     "not ready to switch on"})
"""Drive states in which the drives neither apply torque nor brake: the robot is held by its brakes."""


@dataclass
class _Phase:
    kind: int
    rows: np.ndarray
    observer: object
    vhat0: np.ndarray
    controller: object
    supervisor: tuple
    observer_config: object = None


@dataclass
class _Work:
    """The loop's working arrays, shared by every phase (one robot, one link, one supervisor state)."""

    n: int
    m: int
    sst: np.ndarray
    qm: np.ndarray = None
    tau_prev: np.ndarray = None
    tau_cmd: np.ndarray = None
    tau_out: np.ndarray = None
    X: np.ndarray = None
    link: np.ndarray = None
    facts: np.ndarray = None

    def __post_init__(self) -> None:
        for name, array in work_arrays(self.n, self.m).items():
            setattr(self, name, array)

    def arrays(self) -> dict[str, np.ndarray]:
        """The working arrays a :class:`~pkmctl.bundles.Period` binds, by name."""
        return {name: getattr(self, name) for name in work_arrays(0, 0)}


def _joint_path(robot, q0: np.ndarray, q1: np.ndarray, Ts: float, speed: float, hold: float) -> np.ndarray:
    """Reference rows of a rest-to-rest quintic in joint space from ``q0`` to ``q1`` (peak speed
    ``speed`` rad/s, at least 0.5 s), then ``hold`` s at ``q1``; task columns from the DGM."""
    from pkmctl.run import task_positions

    dq = np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float)
    T = max(0.5, 1.875 * np.abs(dq).max() / speed)  # the quintic's peak speed is 15/8·Δq/T
    t = np.arange(int(math.ceil((T + hold) / Ts))) * Ts
    tau = np.clip(t / T, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    q = q0 + s[:, None] * dq
    qd, qdd = ds[:, None] * dq, dds[:, None] * dq
    X = task_positions(robot, np.ascontiguousarray(q))
    J = robot.jacobian(q)
    Xd = np.einsum("nij,nj->ni", J, qd)
    Xdd = np.einsum("nij,nj->ni", J, qdd) + robot.jdot_qdot(q, qd)
    return np.ascontiguousarray(np.hstack([q, qd, qdd, X, Xd, Xdd]))


@dataclass(frozen=True)
class PlantFacts:
    """What a session's Run says of the plant behind the robot (no kernel: the runtime builds none).

    Parameters
    ----------
    name : str
        The plant, for reports (``"robot"`` for a robot that simulates none in this process).
    state_names : tuple of str
        Names of the entries of the true state the robot reports (none without one).
    """

    name: str
    state_names: tuple[str, ...] = ()


def robot_plant(robot) -> PlantFacts:
    """The plant a backend declares it steps (:attr:`~pkmctl.hardware.interface.HardwareInterface.plant`),
    as a session's Run describes it; a robot's own when it simulates none here.

    Parameters
    ----------
    robot : HardwareInterface
        The backend.
    """
    plant = robot.plant
    if plant is None:
        return PlantFacts("robot")
    return PlantFacts(plant.name, tuple(plant.state_names))


class _Stop(Exception):  # noqa: N818 - not an error: the loop's way out
    """The loop's end: ``(outcome, message)``."""


class Session:
    """One run of a scenario on a robot.

    Parameters
    ----------
    scenario : Scenario
        What to run (its ``[safety]`` section sets the supervisor's limits).
    robot : HardwareInterface
        The robot.
    options : RuntimeOptions, optional
        Pacing, soft start and return, stops, pre-flight.
    progress : callable, optional
        ``progress(text)`` at each step of the session (enabling, each phase with its duration); called
        on the clock between periods, so it must be quick (a plain write).
    warn : callable, optional
        ``warn(text)`` for each warning as it arises (a privilege not granted, a rate the pre-flight
        doubts); every warning is in the result's ``warnings`` too.
    live : callable, optional
        ``live(record_words, description, layout)`` → a telemetry ring
        (:class:`~pkmctl.telemetry.ring.Ring`) that every period writes its record into, opened
        before the drives are enabled (:class:`~pkmctl.telemetry.live.LiveStream`'s ``open``); the
        ring's counters are in the result's timing (``telemetry``).
    """

    def __init__(self, scenario, robot, options: RuntimeOptions | None = None, progress=None, warn=None,
                 live=None):
        from pkmctl.loop import PreparedRun, SimulatedPart, prepare_model

        if scenario.vibration.kind != "none":
            raise ScenarioError(f"vibration.kind = {scenario.vibration.kind!r} needs the piezo amplifiers or "
                                "the platform accelerometer, which the robot interface does not carry: run "
                                'it with vibration.kind = "none"')
        self.progress = progress or (lambda text: None)
        self._warn_now = warn or (lambda text: None)
        self.scenario, self.robot = scenario, robot
        self.options = options or RuntimeOptions()
        self._scheduling = None  # this process's scheduling before the run's privileges, to give back
        self._work: _Work | None = None  # the loop's working arrays, once the loop starts
        # the model part only (the plant is the robot's), with the robot's delay; and what its Run says
        self.model = prepare_model(scenario, act=True, delay=int(robot.command_delay))
        self.prepared = PreparedRun.of(self.model, SimulatedPart(None, robot_plant(robot)))
        self.n = self.model.n
        self.Ts = scenario.simulation.Ts
        self.operator = False
        self._signal = None
        self._status = {"row": 0, "phase": "connect", "mode": 0}
        self.warnings: list[str] = []
        self.rate_check = None
        self.failure: str | None = None
        self._live, self._ring = live, None
        self._ring_array = ring_off()

    # -- the phases --------------------------------------------------------------------------------
    @property
    def command_delay(self) -> int:
        """The robot's command delay, periods (its own claim; a drive in CST mode: 1)."""
        return int(self.robot.command_delay)

    def _supervisor(self, safety, robot, q_path: np.ndarray) -> tuple:
        return safety.build(BuildContext(robot, self.Ts, q_path=q_path, resolution=self.model.delta, act=True,
                                         command_delay=self.command_delay))

    def _soft_components(self, rows: np.ndarray):
        from pkmctl.control import PD
        from pkmctl.observers import LeadLag

        robot, o = self.model.robot, self.options
        observer, vhat0 = LeadLag().build(BuildContext(robot, self.Ts, q0=rows[0, : self.n],
                                                       resolution=self.model.delta))
        controller = PD(K_p=o.soft_gains[0], K_d=o.soft_gains[1], gains_at="joint", gravity=True).build(
            BuildContext(robot, self.Ts, 1.0))
        safety = self.scenario.safety
        soft = dataclasses.replace(safety, tau_max=min(o.soft_tau_max, safety.tau_max))
        return observer, vhat0, controller, self._supervisor(soft, robot, rows[:, : self.n]), LeadLag()

    def _phases(self, q_rest: np.ndarray) -> list[_Phase]:
        prep, o = self.model, self.options
        start = prep.reference.q[0]
        phases = []
        at_start = np.abs(q_rest - start).max() <= o.start_tolerance * prep.delta
        if not at_start:
            rows = _joint_path(prep.robot, q_rest, start, self.Ts, o.soft_speed, o.hold_time)
            phases.append(_Phase(SOFT, rows, *self._soft_components(rows)))
        phases.append(_Phase(EXPERIMENT, prep.reference.rows(), prep.observer, prep.vhat0, prep.controller,
                             prep.supervisor))  # the model part's: built once, with the robot's delay
        end = prep.reference.q[-1]
        target = end if at_start else q_rest
        rows = _joint_path(prep.robot, end, target, self.Ts, o.soft_speed, o.hold_time)
        phases.append(_Phase(RETURN, rows, *self._soft_components(rows)))
        return phases

    # -- the loop ------------------------------------------------------------------------------------
    def _allocate(self, phases: list[_Phase]) -> dict:
        o = self.options
        rows = sum(p.rows.shape[0] for p in phases) + int((o.stop_budget + o.brake_time) / self.Ts) + 2
        n = self.n
        width = max(p.observer.logged for p in phases), max(p.controller.logged for p in phases)
        logs = {
            "q_m": np.zeros((rows, n)),
            "qdot_hat": np.zeros((rows, n)),
            "tau_all": np.zeros((rows, 2 * n)),
            "observer_state": np.zeros((rows, width[0])),
            "controller_state": np.zeros((rows, width[1])),
            "supervisor_mode": np.zeros(rows),
            "phase": np.full(rows, -1, dtype=np.int64),
            "phase_k": np.zeros(rows, dtype=np.int64),
            "fresh": np.zeros(rows, dtype=bool),
            "counter": np.zeros(rows, dtype=np.int64),
            "statusword": np.zeros((rows, n), dtype=np.int64),
            "lateness": np.zeros(rows),
            "compute": np.zeros(rows),
            "io": np.zeros(rows),
            "missed": np.zeros(rows, dtype=bool),
            "overrun": np.zeros(rows, dtype=bool),
        }
        if self.robot.capabilities.true_state:
            logs["x"] = np.zeros((rows, self.robot.true_state.size))
        return logs

    def _spin_ns(self) -> int:
        period = round(self.Ts * 1e9)
        return period if self.options.busy_wait else round(self.options.spin_us * 1e3)

    def _pacer(self) -> Pacer | None:
        capabilities = self.robot.capabilities
        if not capabilities.paced:
            return None
        period = round(self.Ts * 1e9)
        t0 = self.robot.robot_time() if capabilities.robot_time else None
        now = now_ns()
        if t0 is None:
            start = now + period
        else:  # the next robot sync after now, then the phase into its period
            start = t0 + (max(0, (now - t0) // period) + 1) * period
        return Pacer(period, start + round(self.options.phase * period), self._spin_ns())

    def _on_signal(self, signum, frame) -> None:
        self.operator = True
        self._signal = signum

    def run(self) -> RuntimeResult:
        """Pre-flight, enable, run every phase, disable; never raises once a drive is enabled.

        Raises
        ------
        HardwareError
            Before anything moved: the robot cannot be connected to, is not the scenario's robot, its
            rate cannot be kept (unless ``force``), or it cannot be enabled.
        """
        if threading.current_thread() is not threading.main_thread():
            raise HardwareError("a session runs in the main thread: only there can Ctrl-C and SIGTERM "
                                "stop the robot in a controlled way")
        robot = self.robot
        robot.configure()
        try:
            feedback, phases, logs = self._prepare_to_enable()
        except BaseException:
            self._disable()
            raise
        status = None
        outcome, message, rows_done = "failed", "the session did not start", 0
        with handled(self._on_signal):  # a stop request, from here until the drives are disabled
            gc.disable()
            try:
                status = self._start_status()
                self.progress(f"enabling {self.n} drives")
                robot.activate()
                outcome, message, rows_done = self._loop(phases, logs, feedback)
            finally:
                gc.enable()
                self._stop_status(status)
                unanswered = self._disable()  # first: unlocking a large process's memory takes ~50 ms
                if self.options.cpu is not None or self.options.rt_priority is not None:
                    release_memory_lock()
                if self._scheduling is not None:
                    restore_scheduling(self._scheduling)
        return self._result(outcome, message, phases, logs, rows_done, unanswered)

    def _prepare_to_enable(self) -> tuple[Feedback, list[_Phase], dict]:
        """Everything before the drives are enabled: the first sample, the phases, the logs, the warm-up
        and the rate check (the brakes hold the robot meanwhile)."""
        robot = self.robot
        if robot.n_joints != self.n:
            raise HardwareError(f"the robot has {robot.n_joints} motors, the scenario's robot {self.n} "
                                "joints")
        drives = robot.drives
        self._jpc = np.array([d.joint_per_count for d in drives])
        self._dir = np.array([float(d.direction) for d in drives])
        self._offset = np.array([d.offset for d in drives], dtype=np.int64)
        feedback = Feedback(self.n)
        q_rest = self._first_sample(feedback)
        phases = self._phases(q_rest)
        logs = self._allocate(phases)
        cost = self._warm_up(phases, feedback)
        self._check_rate(cost, phases)
        self._open_ring(phases)
        for text in self._privileges():
            self._warn(text)
        return feedback, phases, logs

    def _open_ring(self, phases: list[_Phase]) -> None:
        """The telemetry ring of a live stream (none: the off ring), with its record's description."""
        from pkmctl.run import run_meta
        from pkmctl.runtime.kernel import record_signals

        if self._live is None:
            return
        n, m = self.n, (phases[0].rows.shape[1] - 3 * self.n) // 3
        widths = max(p.observer.logged for p in phases), max(p.controller.logged for p in phases)
        where = record_signals(n, m, *widths)
        words = 1 + sum(1 if w is None else w for _, w in where.values())
        meta = run_meta(self.prepared)
        description = {"kind": "run", "Ts": self.Ts, "signals": where, "time": "row", "phases": list(PHASES),
                       "meta": {k: meta[k] for k in ("name", "robot", "axes", "controller", "observer",
                                                     "controller_state_names", "observer_state_names")}}
        self._ring = self._live(words, description, widths)
        self._ring_array = self._ring.array

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self._warn_now(text)

    def _disable(self) -> str | None:
        """Deactivate and close the robot; what went wrong if it did not answer (None: it did)."""
        try:
            self.robot.deactivate()
        except HardwareError as err:
            return str(err)
        finally:
            try:
                self.robot.close()
            except HardwareError:
                pass
        return None

    def _first_sample(self, feedback: Feedback) -> np.ndarray:
        deadline = time.monotonic() + max(1.0, 200 * self.Ts)
        while not self.robot.read(feedback):
            if time.monotonic() > deadline:
                raise HardwareError("the robot sends no fresh sample")
            time.sleep(self.Ts / 4)
        return self._dir * self._jpc * (feedback.counts - self._offset)

    def _privileges(self) -> list[str]:
        o = self.options
        if o.busy_wait and o.rt_priority is not None:
            raise HardwareError(
                "--busy-wait with --rt-priority would be throttled by the kernel's real-time "
                "budget (a SCHED_FIFO task that never sleeps is stopped 50 ms per second)"
            )
        if o.rt_priority is None and o.cpu is None:
            return []
        self._scheduling = scheduling()  # given back at the end of the run
        refused = realtime_privileges(o.rt_priority, o.cpu, lock_memory=True)
        return [f"not granted: {', '.join(refused)}"] if refused else []

    def _check_rate(self, cost: float, phases: list[_Phase]) -> None:
        """The pre-flight's rate check (:mod:`pkmctl.runtime.preflight`): refuse, or warn."""
        from pkmctl.runtime.preflight import check_rate, refusal

        o = self.options
        if self._pacer_free() or o.preflight <= 0:
            return
        periods = sum(p.rows.shape[0] for p in phases)
        check = check_rate(self.Ts, o.phase, self._spin_ns(), cost, periods, self.scenario.safety.late_budget,
                           o.preflight)
        self.rate_check = check
        if check.refused and not o.force:
            raise refusal(check)
        if check.refused:
            self._warn(f"--force: running at a rate this machine cannot keep now: {check.figures()}")
        elif check.expected_misses > check.late_budget:
            self._warn(f"about {check.expected_misses:.0f} missed deadlines are to be expected in "
                                 f"{periods} periods, more than safety.late_budget = {check.late_budget}: "
                                 f"{check.figures()}")

    def _pacer_free(self) -> bool:
        return not self.robot.capabilities.paced

    def _warm_up(self, phases: list[_Phase], feedback: Feedback) -> float:
        """Run every phase's period on scratch copies, so that nothing compiles on the clock; the median
        cost of a period as the session pays it (a read, the compiled period, a write taken as long as
        the read), s.

        The scratch logs have two rows, as the session's have many: a phase's columns of a one-row log
        would be a contiguous array, of another Numba type than the session's, compiled on the clock.
        """
        scratch = {k: np.zeros((2,) + v.shape[1:], dtype=v.dtype) for k, v in self._allocate(phases).items()}
        rp = self.model.robot.packed()
        compute, reads = [], []
        for phase in phases:
            work = _Work(self.n, (phase.rows.shape[1] - 3 * self.n) // 3, phase.supervisor[1].copy())
            period = self._bind(phase, scratch, work, rp)
            for k in range(12):
                t0 = time.perf_counter()
                self._call_period(k, k % 2, feedback, bool(k % 3), period, ring=ring_off())
                compute.append(time.perf_counter() - t0)
        for _ in range(12):
            t0 = time.perf_counter()
            self.robot.read(Feedback(self.n))
            reads.append(time.perf_counter() - t0)
        return float(np.median(compute[len(phases):]) + 2.0 * np.median(reads))

    def _bind(self, phase: _Phase, logs: dict, work: _Work, rp: np.ndarray):
        """``phase``'s :class:`~pkmctl.bundles.Period` on ``logs`` and ``work``, its observer and controller
        from their initial states."""
        return bind(phase.observer, phase.controller, (phase.supervisor[0], work.sst), phase.vhat0.copy(),
                    phase.rows, rp, (self._jpc, self._dir, self._offset), self.Ts, work.arrays(), logs)

    def _call_period(self, k, row, feedback, fresh, period, late=False, ring=None) -> int:
        """One compiled period (:func:`~pkmctl.runtime.kernel.rt_period`) of a phase's bundle; the
        supervisor's mode. Its record goes into the session's telemetry ring (``ring``: another one,
        the warm-up's off ring)."""
        return rt_period(k, row, feedback.counter, feedback.counts, fresh, late, self.operator, period,
                         self._ring_array if ring is None else ring)

    def _loop(self, phases: list[_Phase], logs: dict, feedback: Feedback) -> tuple[str, str, int]:
        """Every phase, period by period; a stop of either category ends it. Returns the outcome, the
        one-line message and the rows logged."""
        self._pacer_now = self._pacer()
        first = phases[0]
        self._work = _Work(self.n, (first.rows.shape[1] - 3 * self.n) // 3, first.supervisor[1].copy())
        self._row, self._k_global, self._phase_k = 0, 0, 0
        self._phase_now = phases[0]
        self._running = None
        try:
            for phase in phases:
                self._run_phase(phase, logs, feedback)
            if self._work.sst[SupervisorState.REASON] != 0:
                raise _Stop(self._stopped())
            return "completed", "completed", self._row
        except _Stop as stop:
            outcome, message = stop.args[0]
            return outcome, message, self._row
        except Exception as err:  # this process failed with the drives enabled: category 0, then the log
            self.failure = "".join(traceback.format_exception(err))
            latch_external(self._work.sst, Trip.SOFTWARE_FAULT, self._phase_k, 0.0)
            what = f"{type(err).__name__}: {err}"
            return self._torque_off(logs, feedback, f"an error in the controller's process ({what})")

    def _run_phase(self, phase: _Phase, logs: dict, feedback: Feedback) -> None:
        work, rp = self._work, self.model.robot.packed()
        self._phase_now = phase
        if phase.kind != EXPERIMENT and self._row > 0:  # start its observer at rest where the robot is
            phase.observer, phase.vhat0 = phase.observer_config.build(BuildContext(
                self.model.robot, self.Ts, q0=logs["q_m"][self._row - 1].copy(), resolution=self.model.delta))
        period = self._running = self._bind(phase, logs, work, rp)  # what a category 0 stop goes on with
        self.progress(f"phase: {PHASES[phase.kind]} ({phase.rows.shape[0] * self.Ts:.2f} s)")
        self._status["phase"] = PHASES[phase.kind]
        self._phase_k, limit = 0, phase.rows.shape[0]
        while self._phase_k < limit or work.sst[SupervisorState.MODE] != 0:
            mode = self._period(phase, logs, feedback, period)
            if mode == STOPPED:
                raise _Stop(self._stopped())
            if mode == TORQUE_OFF:
                raise _Stop(self._torque_off(logs, feedback, None)[:2])

    def _period(self, phase, logs, feedback, period, halting=False) -> int:
        """One paced period: wait, read, compute, write, log; the supervisor's mode after it."""
        pacer, period_ns, work = self._pacer_now, round(self.Ts * 1e9), self._work
        row, k = self._row, self._phase_k
        if row >= logs["q_m"].shape[0]:
            raise _Stop(("failed", "the stop did not end within the logs' reserve (stop_budget)"))
        late = False
        woke = lateness = pacer.wait(self._k_global) if pacer else 0  # woke: logged whole, stall or not
        if lateness >= period_ns and pacer is not None and self.robot.capabilities.robot_time:
            skipped = lateness // period_ns  # a stall: on to the period the robot's clock is in
            self._k_global, lateness = self._k_global + skipped, lateness - skipped * period_ns
            late = True
        t0 = now_ns()
        try:
            fresh = self.robot.read(feedback)
        except HardwareError as err:
            if halting:
                fresh = False
            else:
                self._robot_fault(err)
                raise _Stop(self._torque_off(logs, feedback, None)[:2]) from None
        t1 = now_ns()
        late = late or lateness > period_ns * (1 - self.options.phase)
        work.facts[0], work.facts[1] = phase.kind, woke * 1e-9
        mode = self._call_period(k, row, feedback, fresh, period, late)
        t2 = now_ns()
        if "x" in logs:
            logs["x"][row] = self.robot.true_state
        try:
            self.robot.write(work.tau_out)
        except HardwareError as err:
            if not halting:
                latch_external(work.sst, Trip.SOFTWARE_FAULT, k, 0.0)
                self.failure = f"the robot refused the command: {err}"
                raise _Stop(self._torque_off(logs, feedback, f"the robot refused the command ({err})")[:2]) \
                    from None
        t3 = now_ns()
        self._log(logs, row, phase.kind, k, feedback, fresh, woke, t0, t1, t2, t3, pacer)
        self._row, self._phase_k, self._k_global = row + 1, k + 1, self._k_global + 1
        return mode

    def _robot_fault(self, err: HardwareError) -> None:
        """The robot reported a fault (a drive left *operation enabled*): latched, with its code."""
        code = getattr(err, "error_code", None)  # a DriveStateError's
        if code is None:
            code = self.robot.fault_code
        latch_external(self._work.sst, Trip.ROBOT_FAULT, self._phase_k, float(code or 0))
        self._robot_error = str(err)

    def _torque_off(self, logs: dict, feedback: Feedback, failure: str | None) -> tuple[str, str, int]:
        """Category 0: the drives told to quick stop; read and log, commanding nothing, until the robot
        reports it is at rest or ``brake_time`` has passed."""
        try:
            self.robot.quick_stop()
        except Exception as err:  # the robot cannot even be told: its own watchdog must stop it
            self._warn(f"the quick stop could not be sent: {err}")
        phase, rp = self._phase_now, self.model.robot.packed()
        if self._running is None:
            self._running = self._bind(phase, logs, self._work, rp)
        period = self._running
        at_rest = False
        for _ in range(max(1, round(self.options.brake_time / self.Ts))):
            try:
                self._period(phase, logs, feedback, period, halting=True)
            except _Stop:
                break
            except Exception as err:  # keep nothing from stopping the log: the robot brakes by itself
                self._warn(f"logging the robot's braking stopped: {type(err).__name__}: {err}")
                break
            if feedback.fresh and self._at_rest(feedback):
                at_rest = True
                break
        outcome, message = self._stopped(failure)
        if not at_rest:
            message += f"; the robot did not report standstill within {self.options.brake_time:g} s"
        return outcome, message, self._row

    def _at_rest(self, feedback: Feedback) -> bool:
        from pkmctl.hardware.cia402 import decode_state

        states = [decode_state(int(s)) for s in feedback.statusword]
        return all(s is not None and s.label in _HALTED for s in states)

    def _log(self, logs, row, kind, k, feedback, fresh, lateness, t0, t1, t2, t3, pacer) -> None:
        """Row ``row`` of the session's logs; ``lateness`` is the wake-up's (ns), whole: a stall of this
        process logs its full length and counts as a missed deadline."""
        logs["phase"][row], logs["phase_k"][row], logs["fresh"][row] = kind, k, fresh
        logs["counter"][row] = feedback.counter
        logs["statusword"][row] = feedback.statusword
        logs["lateness"][row], logs["compute"][row] = lateness * 1e-9, (t2 - t1) * 1e-9
        logs["io"][row] = ((t1 - t0) + (t3 - t2)) * 1e-9
        self._work.facts[2], self._work.facts[3] = logs["compute"][row], logs["io"][row]  # the next record's
        if pacer is not None:  # a wake-up a whole period late lost the syncs it slept through
            sync_next = pacer.deadline(self._k_global + 1) - round(self.options.phase * pacer.period_ns)
            logs["missed"][row] = t3 > sync_next or lateness >= pacer.period_ns
            logs["overrun"][row] = t3 > pacer.deadline(self._k_global + 1)
        status = self._status
        status["row"], status["mode"] = row, int(logs["supervisor_mode"][row])

    def _stopped(self, failure: str | None = None) -> tuple[str, str]:
        """The outcome and the one line: the first reflex latched, the stop's category, the robot's code."""
        trip = trip_report(self._work.sst, self.Ts)
        if trip is None:
            return "completed", "completed"
        where = f"{PHASES[self._phase_now.kind]}"
        text = describe_trip(trip, where, self._robot_code(), failure)
        if trip["reason"] == "operator":
            return "interrupted", text
        text = f"robot stopped: {text}"
        failed = trip["reason"] in ("robot_fault", "software_fault") or failure is not None
        if failure is not None and trip["reason"] != "software_fault":
            text += f"; then {failure}"
        return ("failed" if failed else "stopped"), text

    def _robot_code(self) -> int | None:
        code = self.robot.fault_code
        return int(code) if code else None

    def supervisor_meta(self) -> dict | None:
        """The supervisor's last state and the parameters of the phase it ended in (the stop's bound)."""
        if self._work is None:
            return None
        return {"state": self._work.sst.tolist(), "phase": PHASES[self._phase_now.kind],
                "parameters": self._phase_now.supervisor[0].tolist()}

    # -- the status line -------------------------------------------------------------------------------
    def _start_status(self):
        if not self.options.status:
            return None
        import sys

        stop = threading.Event()

        def show():
            while not stop.wait(0.25):
                s = self._status
                sys.stderr.write(f"\r{s['phase']:>10s}  period {s['row']:7d}  supervisor {s['mode']}   ")
                sys.stderr.flush()
            sys.stderr.write("\n")

        thread = threading.Thread(target=show, name="pkmctl-status", daemon=True)
        thread.start()
        return stop, thread

    @staticmethod
    def _stop_status(status) -> None:
        if status:
            status[0].set()
            status[1].join()

    # -- the results ---------------------------------------------------------------------------------
    @staticmethod
    def _ending(outcome: str, message: str, unanswered: str | None) -> str:
        """The session's one line: what happened, then how the robot was left."""
        if unanswered is not None:
            return (f"{message}; the robot no longer answers ({unanswered}): its drives' own watchdog "
                    "must stop it")
        if outcome == "interrupted":
            return f"interrupted: the robot was brought to rest and its torque is off ({message})"
        return message

    def _result(self, outcome, message, phases, logs, rows, unanswered=None) -> RuntimeResult:
        message = self._ending(outcome, message, unanswered)
        if unanswered is not None and outcome == "completed":
            outcome = "failed"
        logs = {name: value[:rows] for name, value in logs.items()}
        exp = logs["phase"] == EXPERIMENT
        timing = timing_summary(
            logs["lateness"][exp],
            logs["compute"][exp],
            logs["io"][exp],
            logs["missed"][exp],
            logs["overrun"][exp],
            self.Ts,
            paced=self.robot.capabilities.paced,
        )
        if self._ring is not None:  # what the live stream got, and what a full ring dropped
            timing["telemetry"] = self._ring.counts()
        trip = trip_report(self._work.sst, self.Ts) if self._work is not None else None
        logs = finite_torques(logs, self.n)
        session = session_run(self, logs, timing, outcome, message, trip)
        try:
            experiment = experiment_run(self, logs, exp, timing, outcome, trip) if exp.any() else None
        except Exception as err:  # the session's log is kept whatever the experiment's Run makes of it
            self._warn(f"the experiment's Run could not be assembled ({type(err).__name__}: {err}); "
                                 "the session's log has every period")
            experiment = None
        return RuntimeResult(outcome, message, experiment, session, trip, timing, list(self.warnings),
                             self._signal)
