"""The real-time runtime: a scenario's controller on a robot, in phases, safely.

A session runs, against any :class:`~pkmctl.hardware.interface.HardwareInterface`:

1. **connect** — ``configure()``: the robot is the one the scenario describes;
2. **enable** — ``activate()``: every drive to CiA 402 *operation enabled*;
3. **soft start** — from wherever the robot is to the reference's start, a slow quintic in joint
   space (peak speed ``soft_speed``) under a low-gain PD with the nominal arm gravity, torque
   limited to ``soft_tau_max`` (skipped when the robot is already at the start within
   ``start_tolerance`` counts);
4. **experiment** — the scenario's reference, observer, controller and ``[safety]`` supervisor: the
   very compiled kernels :func:`pkmctl.loop.simulate` runs (:func:`pkmctl.runtime.kernel.rt_period`);
5. **return** — back to where the robot was at connect (if a soft start ran), then a short hold;
6. **disable** — ``deactivate()``: torque off, the brakes hold the robot.

Every period is paced by an absolute deadline aligned on the robot's cycle (the robot samples at its
sync ``t_k``; the controller wakes at ``t_k + phase·T``, reads, computes, writes before ``t_{k+1}``,
where the robot applies it), the garbage collector is off and every log is preallocated. After a
stall of whole periods (the process was not scheduled) the loop goes on at the period the robot's
clock is in, rather than running the missed periods back to back on samples that are no longer new
(the reference, one row per period run, resumes where it was: it is delayed by the stall); that
period counts as one missed deadline. A trip of
the supervisor, Ctrl-C or SIGTERM at any moment gives the supervisor's controlled stop (damping to
standstill, then torque off), never an abrupt torque cut at speed. A robot that stops answering is
a trip too (stale samples). The session returns the experiment's :class:`~pkmctl.run.Run`, in the
simulation's format plus its timing, and the whole session's log.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from pkmctl.errors import ScenarioError
from pkmctl.hardware.interface import Feedback, HardwareError
from pkmctl.runtime.kernel import bind, rt_period
from pkmctl.runtime.pacing import Pacer, now_ns, realtime_privileges, release_memory_lock
from pkmctl.runtime.timing import timing_summary
from pkmctl.signals import handled
from pkmctl.supervisor import STOPPED, SupervisorState, trip_report

SOFT, EXPERIMENT, RETURN = 0, 1, 2
PHASES = ("soft start", "experiment", "return")


@dataclass(frozen=True)
class RuntimeOptions:
    """How the session paces itself and moves the robot outside the experiment.

    Parameters
    ----------
    rt_priority : int, optional
        ``SCHED_FIFO`` priority; None keeps the normal scheduler.
    cpu : int, optional
        The CPU to run on.
    busy_wait : bool
        Spin for the whole wait instead of sleeping (on virtual machines whose idle CPUs wake up late).
    spin_us : float
        The last part of each wait spent spinning, µs.
    phase : float
        When in the robot's period the controller wakes, as a fraction after the robot's sync: late
        enough for the robot's sample to have arrived (a simulated robot in another process
        publishes it tens to hundreds of microseconds after its sync), early enough for the torque
        to reach the robot before its next sync (the period's work takes tens of microseconds).
    soft_speed : float
        Peak joint speed of the soft start and the return, rad/s.
    soft_gains : tuple of float
        ``(K_p, K_d)`` of their PD, joint side, N·m/rad and N·m·s/rad.
    soft_tau_max : float
        Their torque limit, N·m.
    hold_time : float
        Holding time at the end of the return, s.
    start_tolerance : int
        Encoder counts within which the robot is at the reference's start (no soft start).
    status : bool
        Print a live one-line status (a few times a second, from another thread).
    stop_budget : float
        Time allowed for a controlled stop after a trip, s.
    """

    rt_priority: int | None = None
    cpu: int | None = None
    busy_wait: bool = False
    spin_us: float = 300.0
    phase: float = 0.5
    soft_speed: float = 0.5
    soft_gains: tuple[float, float] = (2000.0, 60.0)
    soft_tau_max: float = 150.0
    hold_time: float = 0.2
    start_tolerance: int = 2
    status: bool = False
    stop_budget: float = 2.0


@dataclass
class RuntimeResult:
    """What a session did.

    Attributes
    ----------
    outcome : str
        ``"completed"``, ``"stopped"`` (the supervisor tripped), ``"interrupted"`` (Ctrl-C, SIGTERM)
        or ``"failed"`` (the robot reported a fault, refused a command, or did not answer the
        disable).
    message : str
        One line saying what happened.
    experiment : Run or None
        The experiment's Run (truncated where it stopped).
    session : Run
        Every period of the session, with its phase.
    trip : dict or None
        The supervisor's latched trip.
    timing : dict
        The experiment's timing summary (:func:`pkmctl.runtime.timing.timing_summary`).
    warnings : list of str
        What was not granted (real-time privileges) and other things the user should know.
    signal : int or None
        The signal that interrupted the session (SIGINT, SIGTERM), if any.
    """

    outcome: str
    message: str
    experiment: object
    session: object
    trip: dict | None
    timing: dict
    warnings: list[str] = field(default_factory=list)
    signal: int | None = None


@dataclass
class _Phase:
    kind: int
    rows: np.ndarray
    observer: object
    vhat0: np.ndarray
    controller: object
    supervisor: tuple
    observer_config: object = None
    steps: object = None

    def __post_init__(self) -> None:
        self.steps = bind(self.observer, self.controller)


def _joint_path(robot, q0: np.ndarray, q1: np.ndarray, Ts: float, speed: float, hold: float) -> np.ndarray:
    """Reference rows of a rest-to-rest quintic in joint space from ``q0`` to ``q1`` (peak speed
    ``speed`` rad/s, at least 0.5 s), then ``hold`` s at ``q1``; task columns from the DGM."""
    from pkmctl.loop import task_positions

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


class Session:
    """One run of a scenario on a robot.

    Parameters
    ----------
    scenario : Scenario
        What to run (its ``[safety]`` section sets the supervisor's limits).
    robot : HardwareInterface
        The robot.
    options : RuntimeOptions, optional
    progress : callable, optional
        ``progress(text)`` at each step of the session (connected, each phase with its duration).
    """

    def __init__(self, scenario, robot, options: RuntimeOptions | None = None, progress=None):
        from pkmctl.loop import prepare

        if scenario.vibration.kind != "none":
            raise ScenarioError(f"vibration.kind = {scenario.vibration.kind!r} needs the piezo amplifiers or "
                                "the platform accelerometer, which the robot interface does not carry: run "
                                'it with vibration.kind = "none"')
        self.progress = progress or (lambda text: None)
        self.scenario, self.robot = scenario, robot
        self.options = options or RuntimeOptions()
        self.prepared = prepare(scenario)
        self.n = self.prepared.n
        self.Ts = scenario.simulation.Ts
        self.operator = False
        self._status = {"row": 0, "phase": "connect", "mode": 0, "lateness": np.zeros(1), "error": 0.0}
        self.warnings: list[str] = []

    # -- the phases --------------------------------------------------------------------------------
    def _soft_components(self, rows: np.ndarray):
        from pkmctl.control import PD
        from pkmctl.observers import LeadLag

        robot, o = self.prepared.robot, self.options
        observer, vhat0 = LeadLag().build(robot, self.Ts, rows[0, : self.n], self.prepared.delta)
        self._soft_observer = LeadLag()
        controller = PD(K_p=o.soft_gains[0], K_d=o.soft_gains[1], gains_at="joint", gravity=True).build(
            robot, self.Ts, 1.0
        )
        safety = self.scenario.safety
        soft = dataclasses.replace(safety, tau_max=min(o.soft_tau_max, safety.tau_max))
        return observer, vhat0, controller, soft.build(robot, rows[:, : self.n], self.Ts, act=True)

    def _phases(self, q_rest: np.ndarray) -> list[_Phase]:
        prep, o = self.prepared, self.options
        start = prep.reference.q[0]
        phases = []
        at_start = np.abs(q_rest - start).max() <= o.start_tolerance * prep.delta
        if not at_start:
            rows = _joint_path(prep.robot, q_rest, start, self.Ts, o.soft_speed, o.hold_time)
            phases.append(_Phase(SOFT, rows, *self._soft_components(rows), self._soft_observer))
        exp_obs, exp_v0 = self.scenario.observer.build(prep.robot, self.Ts, start, prep.delta)
        supervisor = self.scenario.safety.build(prep.robot, prep.reference.q, self.Ts, act=True)
        phases.append(
            _Phase(
                EXPERIMENT,
                prep.reference.rows(),
                exp_obs,
                exp_v0,
                self.scenario.controller.build(prep.robot, self.Ts, self.scenario.robot.gear_ratio),
                supervisor,
            )
        )
        end = prep.reference.q[-1]
        target = end if at_start else q_rest
        rows = _joint_path(prep.robot, end, target, self.Ts, o.soft_speed, o.hold_time)
        phases.append(_Phase(RETURN, rows, *self._soft_components(rows), self._soft_observer))
        return phases

    # -- the loop ------------------------------------------------------------------------------------
    def _allocate(self, phases: list[_Phase]) -> dict:
        rows = sum(p.rows.shape[0] for p in phases) + int(self.options.stop_budget / self.Ts) + 1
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
            "lateness": np.zeros(rows),
            "compute": np.zeros(rows),
            "io": np.zeros(rows),
            "missed": np.zeros(rows, dtype=bool),
            "overrun": np.zeros(rows, dtype=bool),
        }
        if hasattr(self.robot, "true_state"):
            logs["x"] = np.zeros((rows, self.prepared.plant.state0.size))
        return logs

    def _pacer(self) -> Pacer | None:
        if not getattr(self.robot, "paced", True):
            return None
        period = round(self.Ts * 1e9)
        spin = period if self.options.busy_wait else round(self.options.spin_us * 1e3)
        origin = getattr(self.robot, "robot_time", None)
        t0 = origin() if callable(origin) else None
        now = now_ns()
        if t0 is None:
            start = now + period
        else:  # the next robot sync after now, then the phase into its period
            start = t0 + (max(0, (now - t0) // period) + 1) * period
        return Pacer(period, start + round(self.options.phase * period), spin)

    def _on_signal(self, signum, frame) -> None:
        self.operator = True
        self._signal = signum

    def run(self) -> RuntimeResult:
        """Connect, enable, run every phase, disable; never raises for what the robot does.

        Raises
        ------
        HardwareError
            If the robot cannot be connected to or enabled (nothing moved).
        """
        if threading.current_thread() is not threading.main_thread():
            raise HardwareError("a session runs in the main thread: only there can Ctrl-C and SIGTERM "
                                "stop the robot in a controlled way")
        robot = self.robot
        robot.configure()
        if robot.n_joints != self.n:
            raise HardwareError(
                f"the robot has {robot.n_joints} motors, the scenario's robot {self.n} joints"
            )
        drives = robot.drives
        self._jpc = np.array([d.joint_per_count for d in drives])
        self._dir = np.array([float(d.direction) for d in drives])
        self._offset = np.array([d.offset for d in drives], dtype=np.int64)
        # Everything is prepared while the drives are disabled and the brakes hold the robot: once
        # enabled with zero torque, gravity moves it until the first period's torque arrives.
        feedback = Feedback(self.n)
        q_rest = self._first_sample(feedback)
        phases = self._phases(q_rest)
        logs = self._allocate(phases)
        self._warm_up(phases, feedback)
        self.warnings += self._privileges()
        status = None
        with handled(self._on_signal):  # a stop request, from here until the drives are disabled
            gc.disable()
            try:
                robot.activate()
                self.progress(f"connected: {self.n} motors, drives enabled")
                status = self._start_status()
                outcome, message, rows_done = self._loop(phases, logs, feedback)
            finally:
                gc.enable()
                self._stop_status(status)
                if self.options.cpu is not None or self.options.rt_priority is not None:
                    release_memory_lock()
                unanswered = self._disable()
        return self._result(outcome, message, phases, logs, rows_done, unanswered)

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
        refused = realtime_privileges(o.rt_priority, o.cpu, lock_memory=True)
        return [f"not granted: {', '.join(refused)}"] if refused else []

    def _warm_up(self, phases: list[_Phase], feedback: Feedback) -> None:
        """Run every phase's period once on scratch copies, so that nothing compiles on the clock.

        The scratch logs have two rows, as the session's have many: a phase's columns of a one-row log
        would be a contiguous array, of another Numba type than the session's, compiled on the clock.
        """
        n = self.n
        scratch = {
            k: np.zeros((2,) + v.shape[1:], dtype=v.dtype) for k, v in self._allocate(phases).items()
        }
        rp = self.prepared.robot.packed()
        for phase in phases:
            sst = phase.supervisor[1].copy()
            rt_period(
                0,
                0,
                feedback.counts.copy(),
                self._jpc,
                self._dir,
                self._offset,
                self.Ts,
                True,
                False,
                False,
                phase.rows,
                phase.steps,
                rp,
                phase.observer.params,
                phase.observer.state0.copy(),
                phase.vhat0.copy(),
                phase.controller.params,
                phase.controller.state0.copy(),
                phase.supervisor[0],
                sst,
                np.zeros((phase.rows.shape[1] - 3 * n) // 3),
                np.zeros(n),
                np.zeros(n),
                np.zeros(n),
                np.zeros(n),
                scratch["q_m"],
                scratch["qdot_hat"],
                scratch["tau_all"],
                *_state_logs(phase, scratch),
                scratch["supervisor_mode"],
            )

    def _loop(self, phases: list[_Phase], logs: dict, feedback: Feedback) -> tuple[str, str, int]:
        pacer = self._pacer()
        period_ns = round(self.Ts * 1e9)
        realign = pacer is not None and hasattr(self.robot, "robot_time")  # the robot keeps its own time
        n = self.n
        qm, tau_prev, tau_cmd, tau_out = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        sst = phases[0].supervisor[1].copy()
        self._sst = sst
        X = np.zeros((phases[0].rows.shape[1] - 3 * n) // 3)
        row, k_global = 0, 0
        rp = self.prepared.robot.packed()
        truth = "x" in logs
        for phase in phases:
            sp = phase.supervisor[0]
            if phase.kind != EXPERIMENT and row > 0:  # start its observer at rest where the robot is
                phase.observer, phase.vhat0 = phase.observer_config.build(
                    self.prepared.robot, self.Ts, logs["q_m"][row - 1].copy(), self.prepared.delta
                )
            ostate, cstate = phase.observer.state0.copy(), phase.controller.state0.copy()
            vhat = phase.vhat0.copy()
            state_logs = _state_logs(phase, logs)
            self.progress(f"phase: {PHASES[phase.kind]} ({phase.rows.shape[0] * self.Ts:.2f} s)")
            self._status["phase"] = PHASES[phase.kind]
            k, limit = 0, phase.rows.shape[0]
            while k < limit or sst[SupervisorState.MODE] != 0:
                late = False
                if row >= logs["q_m"].shape[0]:
                    return "failed", "the controlled stop did not reach standstill in its time budget", row
                lateness = pacer.wait(k_global) if pacer else 0
                if lateness >= period_ns and realign:  # a stall: on to the period the clock is in
                    skipped = lateness // period_ns
                    k_global, lateness = k_global + skipped, lateness - skipped * period_ns
                    late = True
                t0 = now_ns()
                try:
                    fresh = self.robot.read(feedback)
                except HardwareError as err:
                    return "failed", f"the robot reported a fault: {err}", row
                t1 = now_ns()
                late = late or lateness > period_ns * (1 - self.options.phase)
                mode = rt_period(
                    k,
                    row,
                    feedback.counts,
                    self._jpc,
                    self._dir,
                    self._offset,
                    self.Ts,
                    fresh,
                    late,
                    self.operator,
                    phase.rows,
                    phase.steps,
                    rp,
                    phase.observer.params,
                    ostate,
                    vhat,
                    phase.controller.params,
                    cstate,
                    sp,
                    sst,
                    X,
                    qm,
                    tau_prev,
                    tau_cmd,
                    tau_out,
                    logs["q_m"],
                    logs["qdot_hat"],
                    logs["tau_all"],
                    *state_logs,
                    logs["supervisor_mode"],
                )
                t2 = now_ns()
                if truth:
                    logs["x"][row] = self.robot.true_state
                try:
                    self.robot.write(tau_out)
                except HardwareError as err:
                    return "failed", f"the robot refused the command: {err}", row
                t3 = now_ns()
                self._log(
                    logs, row, phase.kind, k, feedback, fresh, lateness, t0, t1, t2, t3, pacer, k_global
                )
                row, k, k_global = row + 1, k + 1, k_global + 1
                if mode == STOPPED:
                    return self._stopped(sst, row)
            if sst[SupervisorState.REASON] != 0:
                return self._stopped(sst, row)
        return "completed", "completed", row

    def _log(self, logs, row, kind, k, feedback, fresh, lateness, t0, t1, t2, t3, pacer, k_global) -> None:
        logs["phase"][row], logs["phase_k"][row], logs["fresh"][row] = kind, k, fresh
        logs["counter"][row] = feedback.counter
        logs["lateness"][row], logs["compute"][row] = lateness * 1e-9, (t2 - t1) * 1e-9
        logs["io"][row] = ((t1 - t0) + (t3 - t2)) * 1e-9
        if pacer is not None:
            sync_next = pacer.deadline(k_global + 1) - round(self.options.phase * pacer.period_ns)
            logs["missed"][row] = t3 > sync_next
            logs["overrun"][row] = t3 > pacer.deadline(k_global + 1)
        status = self._status
        status["row"], status["mode"] = row, int(logs["supervisor_mode"][row])

    def _stopped(self, sst: np.ndarray, row: int) -> tuple[str, str, int]:
        trip = trip_report(sst, self.Ts)
        if trip is None:
            return "completed", "completed", row
        if trip["reason"] == "operator":
            return "interrupted", "interrupted", row
        where = f", joint {trip['joint']}" if trip["joint"] else ""
        return (
            "stopped",
            (
                f"robot stopped: {trip['text']}{where} (value {trip['value']:.4g}, limit "
                f"{trip['limit']:.4g}) at period {trip['period']} of its phase"
            ),
            row,
        )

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
            return "interrupted: the robot was brought to rest and its torque is off"
        if outcome == "stopped":
            return f"{message}; brought to rest, torque off"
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
            paced=getattr(self.robot, "paced", True),
        )
        trip = trip_report(self._sst, self.Ts)
        experiment = self._experiment_run(logs, exp, timing, outcome, trip) if exp.any() else None
        session = self._session_run(logs, timing, outcome, message, trip)
        return RuntimeResult(
            outcome,
            message,
            experiment,
            session,
            trip,
            timing,
            list(self.warnings),
            getattr(self, "_signal", None),
        )

    def _experiment_run(self, logs, exp, timing, outcome, trip):
        from pkmctl.loop import run_meta, task_positions
        from pkmctl.run import Run

        prep = self.prepared
        k = int(exp.sum())
        ref = prep.reference.head(k)
        n = self.n
        q_m = np.ascontiguousarray(logs["q_m"][exp])
        X_m = task_positions(prep.robot, q_m)
        signals = {
            "t": ref.t[:k],
            "X_d": ref.X,
            "Xdot_d": ref.Xd,
            "Xddot_d": ref.Xdd,
            "q_d": ref.q,
            "qdot_d": ref.qd,
            "qddot_d": ref.qdd,
            "q_m": q_m,
            "qdot_hat": logs["qdot_hat"][exp],
            "tau_cmd": logs["tau_all"][exp][:, :n],
            "tau": logs["tau_all"][exp][:, n:],
            "controller_state": logs["controller_state"][exp][:, : prep.controller.logged],
            "observer_state": logs["observer_state"][exp][:, : prep.observer.logged],
            "supervisor_mode": logs["supervisor_mode"][exp],
            "X_measured": X_m,
            "e_X_measured": ref.X - X_m,
            "timing_lateness_s": logs["lateness"][exp],
            "timing_compute_s": logs["compute"][exp],
            "timing_io_s": logs["io"][exp],
        }
        if "x" in logs:  # a simulated robot: its truth, as a simulation has it
            x = logs["x"][exp]
            X_t = task_positions(prep.robot, np.ascontiguousarray(x[:, :n]))
            signals.update(
                {
                    "x": x,
                    "q": x[:, :n].copy(),
                    "qdot": x[:, n : 2 * n].copy(),
                    "X_true": X_t,
                    "e_X_true": ref.X - X_t,
                }
            )
        meta = run_meta(prep, ref)
        meta.update(
            {
                "source": "robot",
                "hardware": type(self.robot).__name__,
                "outcome": outcome,
                "timing": timing,
                "hardware_statistics": self.robot.statistics(),
                "safety": {"mode": "act", "trip": trip},
            }
        )
        return Run(signals, meta)

    def _session_run(self, logs, timing, outcome, message, trip):
        from pkmctl.run import Run

        signals = {k: np.asarray(v, dtype=float) for k, v in logs.items()}
        signals["t"] = np.arange(signals["q_m"].shape[0]) * self.Ts
        meta = {
            "name": f"{self.scenario.name}_session",
            "phases": list(PHASES),
            "outcome": outcome,
            "message": message,
            "timing": timing,
            "Ts": self.Ts,
            "trip": trip,
            "scenario": self.scenario.to_dict(),
            "hardware": type(self.robot).__name__,
        }
        return Run(signals, meta)


def _state_logs(phase: _Phase, logs: dict) -> tuple[np.ndarray, np.ndarray]:
    """The columns of the session's observer and controller state logs that ``phase`` fills.

    The logs are as wide as the widest phase; a phase logs its own states only (the period kernel
    copies as many as the log it is given has columns).
    """
    return (logs["observer_state"][:, : phase.observer.logged],
            logs["controller_state"][:, : phase.controller.logged])
