"""Stress runs of the runtime against the simulated robot process: CPU hogs beside them, the robot
process or the controller SIGSTOPped for a few milliseconds at random moments, and the checks every
run's stop must pass (its torque within the stop law's bound, no speed growing after the trip, no
joint past its limit, a latched reason, the log complete, torque off at the end).

The controller is this process (a :class:`~pkmctl.runtime.session.Session` in the main thread); the
robot runs in its own process (``python -m pkmctl.hardware.robot_sim``) for a whole batch of runs and
writes its own log at exit, which gives the true motion of every run (matched by the robot's counter).
``python -m tests.runtime.stress --runs 40`` runs the whole matrix and prints its table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.hardware.robot_sim import read_robot_log
from pkmctl.runtime import connect
from pkmctl.runtime.options import RuntimeOptions
from pkmctl.runtime.session import Session
from pkmctl.scenario import load_scenario
from pkmctl.supervisor import SupervisorPacked, SupervisorState, stop_bound
from tests.hardware.test_robot_sim import RobotProcess, free_udp_port, unique_name

SCENARIO = "table4_dm"
SETS = ("trajectory.cycles=1",)
"""One pick-and-place cycle at 20 G (0.4 s): the run's motion, short, at the paper's speed."""
STALLS_MS = (2.0, 10.0, 100.0)
"""How long a SIGSTOP lasts, ms (one of these, at random)."""
GAP_S = (0.05, 0.6)
"""Time between two stalls, s (uniform)."""
ROBOT_WATCHDOG = 10
"""The robot's watchdog, periods (its default)."""
SPEED_MARGIN = 0.25
"""How much the speed may exceed its value at the trip during a stop, as a fraction of it (the
stop's own envelope, ``safety.stop_margin``)."""
CASES = ("hogs", "robot", "controller", "reflex")
"""What disturbs the runs: two CPU hogs beside them, SIGSTOPs of the robot process, of the controller,
or a reflex limit tightened (at random) so that it trips mid-motion on a punctual run."""
FIRST_STALL_S = (0.2, 1.4)
"""When the first stall of a run comes, s after it starts (uniform): across the soft start and the
experiment, so that stops at the experiment's speed are among them."""

HOG = "while True:\n    pass\n"
STALLER = textwrap.dedent("""
    import os, random, signal, sys, time
    pid, seed = int(sys.argv[1]), int(sys.argv[2])
    stalls = [float(v) / 1e3 for v in sys.argv[3].split(",")]
    lo, hi, first_lo, first_hi = (float(v) for v in sys.argv[4:8])
    rng = random.Random(seed)
    time.sleep(rng.uniform(first_lo, first_hi))
    try:
        while True:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(rng.choice(stalls))
            os.kill(pid, signal.SIGCONT)
            time.sleep(rng.uniform(lo, hi))
    except ProcessLookupError:  # the target has ended
        pass
""")


@contextmanager
def hogs(count: int = 2):
    """``count`` CPU-bound processes beside the block."""
    procs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(count)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


@contextmanager
def staller(pid: int, seed: int):
    """SIGSTOP ``pid`` for one of :data:`STALLS_MS` at random moments (seeded) during the block."""
    stalls = ",".join(f"{v:g}" for v in STALLS_MS)
    proc = subprocess.Popen([sys.executable, "-c", STALLER, str(pid), str(seed), stalls,
                             *map(str, GAP_S), *map(str, FIRST_STALL_S)])
    try:
        yield proc
    finally:
        proc.kill()  # between a SIGSTOP and its SIGCONT perhaps: the target is continued below
        proc.wait()
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass


@dataclass
class Stop:
    """What one run's stop did, against its limits."""

    outcome: str
    reason: str | None
    torque_off: str | None
    robot_code: int | None
    excess_torque: float = 0.0
    """Largest ``|τ − g| − bound`` during the controlled stop, N·m (≤ 0: within the bound)."""
    worst_torque: float = 0.0
    """Largest |τ| sent after the trip, N·m."""
    speed_ratio: float = 0.0
    """Largest true speed after the trip over the allowed ``(1 + margin)·v_trip + allowance``."""
    estimate_ratio: float = 0.0
    """The same for the stop's own speed estimate."""
    joint_margin: float = np.inf
    """Smallest distance of a true joint angle to its limits after the trip, rad (< 0: past one)."""
    stop_periods: int = -1
    """Periods from the trip to standstill or torque off."""
    brake_periods: int = 0
    """Longest braking of the robot's own drives, periods."""
    problems: list[str] = field(default_factory=list)

    @property
    def unsafe(self) -> bool:
        """A stop the issue calls unsafe: torque over the bound, speed growing, a joint past its limit,
        no latched reason."""
        return bool(self.problems)


def _gravity(robot, q: np.ndarray) -> np.ndarray:
    return robot.inverse_dynamics(q, np.zeros_like(q), np.zeros_like(q))


def _stop_speed(session) -> np.ndarray:
    """The supervisor's own estimate, rebuilt from the log: differences of fresh samples over the robot
    periods between them (rad/s, per row; held on stale rows)."""
    q, fresh, counter = session["q_m"], session["fresh"] > 0, session["counter"].astype(np.int64)
    Ts = session.meta["Ts"]
    v = np.zeros_like(q)
    last_q, last_c = None, None
    for r in range(q.shape[0]):
        if fresh[r] and last_q is not None and counter[r] > last_c:
            v[r] = (q[r] - last_q) / ((counter[r] - last_c) * Ts)
        elif r:
            v[r] = v[r - 1]
        if fresh[r]:
            last_q, last_c = q[r], counter[r]
    return v


def check_run(result, trace: dict, scenario, allowance: float) -> Stop:
    """Check one run's stop against its limits (module docstring); ``allowance`` (rad/s) is the speed
    the robot may gain after the trip before any stop acts (a held torque over the robot's watchdog)."""
    s = result.session
    trip = result.trip
    off = trip and (trip.get("torque_off") or {}).get("reason")
    stop = Stop(result.outcome, trip and trip["reason"], off,
                int(s.meta["hardware_statistics"].get("fault_code") or 0) or None)
    if trip is None:
        if result.outcome != "completed":
            stop.problems.append(f"ended {result.outcome} without a latched reason: {result.message}")
        return stop
    mode = s["supervisor_mode"]
    tripped = np.flatnonzero(mode > 0)
    if tripped.size == 0:
        stop.problems.append("a trip is reported but no period was stopping")
        return stop
    r0 = int(tripped[0])
    n = s["q_m"].shape[1]
    tau = s["tau_all"][:, n:]
    stop.worst_torque = float(np.abs(tau[r0:]).max())
    if mode[-1] not in (2, 3):
        stop.problems.append(f"the run ended in supervisor mode {mode[-1]:g}, not torque off")
    if np.any(tau[-1] != 0.0):
        stop.problems.append(f"the last torque sent is {tau[-1].tolist()}, not zero")
    phase_k = s["phase_k"]
    if np.any(np.diff(phase_k[r0:]) != 1):
        stop.problems.append("the log has a hole after the trip")
    _check_time(stop, s, scenario, r0)
    _check_torque(stop, s, scenario, r0, tau)
    _check_motion(stop, s, trace, r0, allowance)
    return stop


def _check_torque(stop: Stop, s, scenario, r0: int, tau: np.ndarray) -> None:
    sup = s.meta["supervisor"]
    sp, st = np.asarray(sup["parameters"]), np.asarray(sup["state"])
    stopping = np.flatnonzero(s["supervisor_mode"] == 1)
    if stopping.size == 0:
        return
    robot = scenario.robot.robot()
    g = _gravity(robot, s["q_m"][stopping])
    bound = stop_bound(sp, st, s["phase_k"][stopping])
    dmax = sp[SupervisorPacked.DTAU_MAX]
    before = tau[r0 - 1] if r0 > 0 else np.zeros(tau.shape[1])
    # from the torque before the trip the stop's torque is reached at the rate limit
    steps = (s["phase_k"][stopping] - st[SupervisorState.STOP_START] + 1)[:, None]
    transition = np.maximum(np.abs(before - g) - steps * dmax, 0.0)
    excess = np.abs(tau[stopping] - g) - np.maximum(bound, transition)
    stop.excess_torque = float(excess.max())
    if stop.excess_torque > 1e-6:
        stop.problems.append(f"the stop's torque exceeds its bound by {stop.excess_torque:.3g} N·m")


def _check_time(stop: Stop, s, scenario, r0: int) -> None:
    """The controlled stop ends, at standstill or torque off, by ``stop_time + 2·still_time``."""
    safety, Ts = scenario.safety, s.meta["Ts"]
    bound = round((safety.stop_time + 2 * safety.still_time) / Ts) + 2
    ended = np.flatnonzero(s["supervisor_mode"][r0:] >= 2)
    stop.stop_periods = int(ended[0]) if ended.size else -1
    if not ended.size or ended[0] > bound:
        stop.problems.append(f"the controlled stop did not end within {bound} periods "
                             f"({stop.stop_periods if ended.size else 'never'})")


def _check_brakes(stop: Stop, trace: dict, rows: np.ndarray, Ts: float) -> None:
    """The robot's own brake reaches standstill within twice its STOP_TIME of starting."""
    from pkmctl.hardware.brake import STOP_TIME

    braking = np.flatnonzero(trace["braking"][rows])
    if braking.size == 0:
        return
    runs = np.split(braking, np.flatnonzero(np.diff(braking) > 1) + 1)
    longest = max(r.size for r in runs)
    stop.brake_periods = max(stop.brake_periods, longest)
    if longest > round(2 * STOP_TIME / Ts) + 1:
        stop.problems.append(f"the robot braked for {longest} periods, more than 2·STOP_TIME")


def _check_motion(stop: Stop, s, trace: dict, r0: int, allowance: float) -> None:
    sup = s.meta["supervisor"]
    sp = np.asarray(sup["parameters"])
    n = s["q_m"].shape[1]
    lo = sp[SupervisorPacked.Q_LIMITS:SupervisorPacked.Q_LIMITS + n]
    hi = sp[SupervisorPacked.Q_LIMITS + n:SupervisorPacked.Q_LIMITS + 2 * n]
    v_est = np.abs(_stop_speed(s)).max(axis=1)
    v0 = float(sup["state"][SupervisorState.SPEED_AT_TRIP])
    quantum = sp[SupervisorPacked.V_QUANTUM] + sp[SupervisorPacked.V_STILL]
    controlled = s["supervisor_mode"] == 1  # the controlled stop acts on its estimate; after it, nothing does
    if controlled.any():
        stop.estimate_ratio = float(v_est[controlled].max() / ((1 + SPEED_MARGIN) * v0 + quantum + allowance))
    counters = s["counter"][r0:]
    first, last = int(counters.min()), int(counters.max())
    rows = (trace["counter"] >= first) & (trace["counter"] <= last + 400)
    if not rows.any():
        stop.problems.append("the robot's log has none of the run's syncs")
        return
    at_trip = trace["counter"] == first
    v_true = np.abs(trace["qdot"][rows]).max(axis=1)
    v_true_trip = float(np.abs(trace["qdot"][at_trip]).max()) if at_trip.any() else v0
    stop.speed_ratio = float(v_true.max() / ((1 + SPEED_MARGIN) * v_true_trip + quantum + allowance))
    q = trace["q"][rows]
    stop.joint_margin = float(min((q - lo).min(), (hi - q).min()))
    _check_brakes(stop, trace, rows, s.meta["Ts"])
    if stop.speed_ratio > 1.0:
        stop.problems.append(f"the true speed grew after the trip to {v_true.max():.3g} rad/s "
                             f"(at the trip {v_true_trip:.3g})")
    if stop.estimate_ratio > 1.0:
        stop.problems.append(f"the stop's speed estimate grew during the controlled stop to "
                             f"{v_est[controlled].max():.3g} rad/s (at the trip {v0:.3g})")
    if stop.joint_margin < 0:
        stop.problems.append(f"a joint passed its limit by {-stop.joint_margin:.3g} rad")


def held_torque_allowance(scenario, watchdog: int = ROBOT_WATCHDOG) -> float:
    """The speed a robot can gain after a trip before any stop acts, rad/s: the experiment's largest
    torque, held over the robot's watchdog (a link that stalls), at the smallest inertia."""
    from pkmctl import simulate
    from pkmctl.supervisor import path_inertia

    sc = load_scenario(SCENARIO, [*SETS, "plant.delay_samples=1"])
    run = simulate(sc)
    smallest, _ = path_inertia(sc.robot.robot(), run["q_d"])
    return float(np.abs(run["tau"]).max() * 1.2 * (watchdog + 2) * sc.simulation.Ts / smallest)


def run_case(transport: str, case: str, runs: int, seed: int, out: Path | None = None) -> list[Stop]:
    """``runs`` seeded sessions of one case against one robot process; the checks of each."""
    scenario = load_scenario(SCENARIO, list(SETS))
    allowance = held_torque_allowance(scenario)
    log = Path(out or Path.cwd()) / f"robot-{transport}-{case}-{seed}.npz"
    if transport == "shm":
        name = unique_name()
        process, url = RobotProcess("--shm", name, "--watchdog", str(ROBOT_WATCHDOG), "--log", str(log),
                                    *_sets(), shm=name), f"shm://{name}"
    else:
        port = free_udp_port()
        process, url = RobotProcess("--udp", str(port), "--watchdog", str(ROBOT_WATCHDOG), "--log", str(log),
                                    *_sets()), f"udp://127.0.0.1:{port}"
    results, scenarios = [], []
    rng = np.random.default_rng(seed)
    with process, ExitStack() as stack:
        if case == "hogs":
            stack.enter_context(hogs(2))
        for i in range(runs):
            run_scenario = load_scenario(SCENARIO, [*SETS, *tightened(rng)]) if case == "reflex" else scenario
            with ExitStack() as each:
                target = {"robot": process.proc.pid, "controller": os.getpid()}.get(case)
                if target is not None:
                    each.enter_context(staller(target, seed * 1000 + i))
                results.append(_one_session(run_scenario, url))
                scenarios.append(run_scenario)
        process.stop()
    trace = read_robot_log(log)
    return [check_run(r, trace, sc, allowance) for r, sc in zip(results, scenarios, strict=True)]


def tightened(rng: np.random.Generator) -> list[str]:
    """A reflex limit tightened so that it trips mid-motion: the tracking error (2–6 mm), the speed
    (4–10 rad/s) or the joint range (0–0.05 rad beyond the reference's)."""
    which = rng.integers(3)
    if which == 0:
        return [f"safety.e_max={rng.uniform(0.002, 0.006):.4f}"]
    if which == 1:
        return [f"safety.v_max={rng.uniform(4.0, 10.0):.2f}"]
    return [f"safety.q_margin={rng.uniform(0.0, 0.05):.4f}"]


def _sets() -> list[str]:
    return [a for s in SETS for a in ("--set", s)]


def _one_session(scenario, url: str):
    options = RuntimeOptions(force=True, preflight=0.0, hold_time=0.05, soft_speed=1.0)
    for attempt in range(3):  # a robot whose watchdog braked it is reset by the next session
        try:
            return Session(scenario, connect(url, scenario), options).run()
        except Exception:  # noqa: BLE001 - enabling refused (the robot still braking): try again
            if attempt == 2:
                raise
            time.sleep(0.3)
    raise AssertionError("unreachable")


def table(stops: dict[str, list[Stop]]) -> str:
    """The stress matrix as Markdown: runs, trips by reason, worst torque, speed ratio, joint margin."""
    lines = ["| case | runs | completed | trips by reason | category 0 | worst torque [N·m] | worst speed "
             "ratio (true / estimate) | worst joint margin [rad] | longest stop / robot brake [ms] "
             "| unsafe |",
             "|---" * 10 + "|"]
    for name, runs in stops.items():
        reasons: dict[str, int] = {}
        for s in runs:
            if s.reason:
                reasons[s.reason] = reasons.get(s.reason, 0) + 1
        stopped = [s for s in runs if s.reason]
        worst = max((s.worst_torque for s in stopped), default=0.0)
        ratio = max((s.speed_ratio for s in stopped), default=0.0)
        est = max((s.estimate_ratio for s in stopped), default=0.0)
        margin = min((s.joint_margin for s in stopped), default=np.inf)
        longest = max((s.stop_periods for s in stopped), default=0) * 0.5
        braked = max((s.brake_periods for s in runs), default=0) * 0.5
        lines.append(f"| {name} | {len(runs)} | {sum(s.outcome == 'completed' for s in runs)} | "
                     f"{', '.join(f'{k} {v}' for k, v in sorted(reasons.items())) or '–'} | "
                     f"{sum(bool(s.torque_off) for s in runs)} | {worst:.0f} | {ratio:.2f} / {est:.2f} | "
                     f"{margin:.3f} | {longest:.1f} / {braked:.1f} | {sum(s.unsafe for s in runs)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the stress matrix (every transport and case) and print its table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=40)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--transports", default="shm,udp")
    p.add_argument("--cases", default=",".join(CASES))
    p.add_argument("--out", type=Path, default=Path("stress"))
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    stops: dict[str, list[Stop]] = {}
    for transport in args.transports.split(","):
        for case in args.cases.split(","):
            t0 = time.monotonic()
            stops[f"{transport}, {case}"] = run_case(transport, case, args.runs, args.seed, args.out)
            print(f"{transport}, {case}: {args.runs} runs in {time.monotonic() - t0:.0f} s", file=sys.stderr)
            for s in stops[f"{transport}, {case}"]:
                for problem in s.problems:
                    print(f"  UNSAFE: {problem}", file=sys.stderr)
    print(table(stops))
    if args.json:
        args.json.write_text(json.dumps({k: [vars(s) for s in v] for k, v in stops.items()}, default=float,
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
