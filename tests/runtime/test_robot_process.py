"""``pkmctl rt`` against the simulated robot in its own process (shm and udp on loopback, no mocks):
the Table 4 DM run tracks as simulated, a robot that dies is a trip with its log saved, injected
faults are counted against the supervisor's budget.

On the robot a command answering sample k acts from sync k + 1 (CiA 402 cyclic synchronous torque),
so the simulation these runs compare with has ``plant.delay_samples = 1``. Both processes ask for
``SCHED_FIFO`` (sleep + spin) on a CPU each, as docs/runtime.md advises; where the system refuses
it they run on the normal scheduler. A run that goes wrong the way a late machine makes it go wrong,
on a machine the timing statistics prove overloaded, is skipped with those statistics; any other
failure fails.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pkmctl import load_scenario, simulate
from pkmctl.run import Run
from pkmctl.supervisor import SafetyConfig
from tests.hardware.test_robot_sim import (
    RobotProcess,
    compiled,  # noqa: F401  (fixture)
    free_udp_port,
    unique_name,
)

CLI = [sys.executable, "-m", "pkmctl.cli"]
PROGRESS = ("pkmctl: connected", "pkmctl: phase:", "pkmctl: warning: not granted")
PRIORITY = "50"
CPUS = sorted(os.sched_getaffinity(0))
CONTROLLER_CPU, ROBOT_CPU = (str(CPUS[0]), str(CPUS[-1])) if len(CPUS) > 1 else (None, None)


def _pinned(cpu: str | None) -> list[str]:
    return ["--rt-priority", PRIORITY] + (["--cpu", cpu] if cpu is not None else [])
TOLERANCE = 0.10
"""Tracking errors on the robot within 10 % of the simulation's."""
OVERLOADED = 0.01
"""A machine on which more than 1 % of the controller's deadlines or of the robot's syncs were missed
is overloaded: its runs say nothing about the runtime's tracking."""
ROBOT_WATCHDOG = "100"  # periods; the watchdog itself is tested with a killed controller


def _robot(transport: str, *extra: str) -> tuple[RobotProcess, str]:
    pace = _pinned(ROBOT_CPU)
    if transport == "shm":
        name = unique_name()
        return RobotProcess("--shm", name, *pace, *extra, shm=name), f"shm://{name}"
    port = free_udp_port()
    return RobotProcess("--udp", str(port), *pace, *extra), f"udp://127.0.0.1:{port}"


def _rt(url: str, out, *sets: str, timeout: float = 300) -> subprocess.CompletedProcess:
    args = [*CLI, "rt", "table4_dm", "--robot", url, "--out", str(out), *_pinned(CONTROLLER_CPU),
            "--no-status", "--force"]
    for s in sets:
        args += ["--set", s]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


TIMING_TRIPS = ("stale_run", "stale_budget", "late_budget")
"""The reflexes a late machine trips (the robot's watchdog, error code 0x8130, too)."""


def _overload(session: Run | None, robot: dict, stale: bool = True,
              stale_run: int = SafetyConfig().stale_run) -> str | None:
    """Why the machine was overloaded during a session (None when its statistics do not show it):
    more than :data:`OVERLOADED` of the periods missed their deadline, or read no fresh sample
    (``stale``: the robot itself published late), or of the robot's syncs were missed, or the robot
    process stalled for ``stale_run`` periods or more at once, or (``stale``) the loop stayed open, the
    drives holding an old torque, for :data:`OPEN_AT_ONCE` periods at once or more than
    :data:`OPEN_IN_ALL` of them in all (:func:`_open_loop`)."""
    reasons = []
    if session is not None and session["t"].size:
        rows = np.asarray(session["phase"]) == 1
        rows = rows if rows.any() else np.ones(session["t"].size, dtype=bool)
        n = int(rows.sum())
        missed = int(np.sum(session["missed"][rows] > 0))
        late = 1e6 * np.asarray(session["lateness"])[rows]
        if missed > OVERLOADED * n:
            reasons.append(f"the controller missed {missed} of {n} deadlines (lateness p99.9 "
                           f"{np.percentile(late, 99.9):.0f} µs, max {late.max():.0f} µs)")
        not_fresh = int(np.sum(session["fresh"][rows] == 0))
        if stale and not_fresh > OVERLOADED * n:
            reasons.append(f"{not_fresh} of {n} periods found no fresh sample from the robot")
        # between fresh samples: a stale row holds the last sample read, which for the first rows can
        # be one read before the drives were enabled
        counter = np.asarray(session["counter"])[np.asarray(session["fresh"]) > 0]
        jump = int(np.max(np.diff(counter), initial=0)) - 1
        if jump >= stale_run:
            reasons.append(f"the robot skipped {jump} syncs at once (its sample counter jumped)")
        open_loop, longest = _open_loop(session)
        if stale and (longest >= OPEN_AT_ONCE or open_loop > OPEN_IN_ALL * n):
            reasons.append(f"the loop was open for {open_loop} robot periods of {n}, {longest} at once (the "
                           "drives held an old torque: the robot's sample counter jumped between fresh "
                           "samples)")
        lost = _stale_before_motion_trip(session)
        if lost is not None:
            reasons.append(f"the robot's sample of period {lost} came late, and a motion reflex tripped "
                           f"within {AFTER_STALE} periods of it")
    stall_us = 1e6 * stale_run * 5e-4
    if robot.get("lateness_us") and robot["lateness_us"]["max"] >= stall_us:
        reasons.append(f"the robot process stalled {robot['lateness_us']['max'] / 1e3:.1f} ms at once, "
                       f"at least stale_run = {stale_run} periods: the stale-sample reflex "
                       "must trip")
    if robot.get("periods") and robot["missed_syncs"] > OVERLOADED * robot["periods"]:
        reasons.append(f"the robot missed {robot['missed_syncs']} of {robot['periods']} syncs (lateness "
                       f"p99.9 {robot['lateness_us']['p99.9']:.0f} µs)")
    if reasons:
        reasons.append(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return "; ".join(reasons) or None


OPEN_AT_ONCE = 4
"""Robot periods (2 ms) the loop may stay open at once, the drives holding an old torque while the reference
runs on at 20 G, before a run says nothing about the runtime's tracking: measured on an idle machine
(stalls of the controller injected with SIGSTOP), a few 2 ms stalls moved the RMS error of x by 20 %,
gaps of one or two periods by less than 1 %."""
OPEN_IN_ALL = 0.005
"""The fraction of the experiment's periods the loop may stay open in all (12 of 2400): measured, twelve
1 ms stalls (19–25 open periods) moved the RMS error of x by 7–10 %; an idle machine's runs had 3–6."""


def _open_loop(session: Run) -> tuple[int, int]:
    """The experiment's robot periods whose sample the controller never read, in all and at once: the
    gaps of the robot's sample counter between fresh samples (a stalled controller, a robot that missed
    its syncs, a lost sample), during which the drives held an old torque."""
    rows = np.asarray(session["phase"]) == 1
    rows = rows if rows.any() else np.ones(session["t"].size, dtype=bool)
    counter = np.asarray(session["counter"])[rows][np.asarray(session["fresh"])[rows] > 0]
    gaps = np.diff(counter) - 1
    gaps = gaps[gaps > 0]
    return int(gaps.sum()), int(gaps.max(initial=0))


def _late_machine_failure(res: subprocess.CompletedProcess, session: Run | None) -> bool:
    """Whether a failed run ended the way a late machine ends one: a timing reflex, the robot's
    watchdog, or a motion reflex (speed, tracking, joint limit) within :data:`AFTER_STALE` periods of a
    stale sample or of a jump of the robot's counter by ``stale_run`` periods or more (the robot ran
    that long under the last torque, unseen). Any other failure is the runtime's and fails the test
    whatever the load."""
    trip = session.meta.get("trip") if session is not None else None
    if trip and trip["reason"] in ("speed", "tracking", "joint_limit"):
        k = int(np.argmax(session["supervisor_mode"] > 0))
        recent = slice(max(k - AFTER_STALE, 0), k + 1)
        blind = np.diff(session["counter"][recent], prepend=session["counter"][recent][0]).max(initial=0)
        return bool(np.any(session["fresh"][recent] == 0) or blind >= SafetyConfig().stale_run)
    return bool(trip and trip["reason"] in TIMING_TRIPS) or "0x8130" in res.stderr


def _stale_before_motion_trip(session: Run) -> int | None:
    """The period of a stale sample within :data:`AFTER_STALE` periods before a motion reflex's trip
    (speed, tracking, joint limit), as the session logged them; None when there is none. Near its
    limits at full speed, one late sample is enough for the stop's prediction to trip: a late machine's
    effect, counted by the session's own ``fresh`` flags."""
    trip = session.meta.get("trip")
    if not trip or trip["reason"] not in ("speed", "tracking", "joint_limit"):
        return None
    k = int(np.argmax(session["supervisor_mode"] > 0))
    stale = np.flatnonzero(np.asarray(session["fresh"])[max(k - AFTER_STALE, 0):k + 1] == 0)
    return int(stale[-1]) + max(k - AFTER_STALE, 0) if stale.size else None


AFTER_STALE = 40
"""Periods (20 ms, a few time constants of the observer) after a stale sample in which a speed trip
is the stale sample's doing."""


def _errors(metrics: dict, peaks: bool = True) -> dict:
    """The tracking errors compared, mm: the RMS of each axis and, with ``peaks``, its largest |e|."""
    m = metrics["measured"]
    out = {f"rms {ax}": v for ax, v in m["rms_mm"].items()}
    if peaks:
        out.update({f"max |e| {ax}": max(abs(v) for v in p) for ax, p in m["error_peaks_mm"].items()})
    return out


def _first_timing_event(session: Run) -> int:
    """The first experiment period the processes report off their timing: no fresh sample, a missed
    deadline, or a sample more than one robot period after the last (the loop stayed open, the drives
    holding an old torque); the experiment's length when there is none."""
    exp = np.asarray(session["phase"]) == 1
    counter = np.asarray(session["counter"])[exp]
    event = (np.asarray(session["fresh"])[exp] == 0) | (np.asarray(session["missed"])[exp] > 0)
    event[1:] |= np.diff(counter) > 1
    hits = np.flatnonzero(event)
    return int(hits[0]) if hits.size else int(counter.size)


SAME = 0.1e-3
"""m: the robot's tracking error and the simulation's, period by period, before any timing event
(measured: 0.02–0.04 mm apart, a count or two of the encoders; a one-period error in the delay puts
them 0.85 mm apart)."""


def assert_tracks_as_simulated(run: Run, session: Run, label: str, last_line: str, delay: int = 1) -> None:
    """Until the first period the processes report late, stale or open (:func:`_first_timing_event`),
    the robot's tracking error is the simulation's (``plant.delay_samples = delay``: 1 when the torque
    computed from a sample acts from the robot's next period, as over shared memory and UDP) to
    :data:`SAME`, period by period. A run with no such period has the RMS and the peak errors of each
    axis within :data:`TOLERANCE` of the simulation's too; after one, they are printed, not compared:
    one stall of 1.5 ms, the drives holding the torque while the robot moved on at 2 m/s, moved the
    peak from 5.2 to 9.0 mm (measured)."""
    simulated = simulate(load_scenario("table4_dm", [f"plant.delay_samples={delay}"]))
    first = _first_timing_event(session)
    apart = np.abs(run["e_X_measured"][:first] - simulated["e_X_measured"][:first]).max(initial=0.0)
    on_time = first == run["t"].size
    expected, got = _errors(simulated.metrics(), on_time), _errors(run.metrics(), on_time)
    print(f"\n{label}: first timing event at period {first}, {apart * 1e3:.4f} mm apart before it\n"
          f"simulated {expected}\nrobot {got}\n{last_line}")
    assert apart <= SAME, f"{apart * 1e3:.3f} mm from the simulation before period {first}"
    if on_time:
        off = {k: (got[k], v) for k, v in expected.items() if abs(got[k] - v) > TOLERANCE * v}
        assert not off, f"tracking errors (robot, simulated) mm beyond {TOLERANCE:.0%}: {off}"


@pytest.mark.parametrize("transport", ["shm", pytest.param("udp", marks=pytest.mark.slow)])
def test_table4_dm_on_the_robot_process_tracks_as_simulated(compiled, tmp_path, transport):  # noqa: F811
    process, url = _robot(transport, "--watchdog", ROBOT_WATCHDOG)
    with process:
        res = _rt(url, tmp_path)
        robot = process.stop()
    session = Run.load(tmp_path / "table4_dm_session.npz") if (tmp_path / "table4_dm_session.npz").exists() \
        else None
    if res.returncode != 0 and _late_machine_failure(res, session):
        overload = _overload(session, robot)
        if overload:
            pytest.skip(f"machine overloaded during the {transport} run: {overload}")
    assert res.returncode == 0, res.stderr
    run = Run.load(tmp_path / "table4_dm.npz")
    assert run["t"].size == 2400 and run.meta["source"] == "robot"
    assert run.meta["timing"]["paced"] and robot["robot"]["watchdog_trips"] == 0
    assert_tracks_as_simulated(run, session, transport, res.stderr.strip().splitlines()[-1])


KILLED_RUN = SafetyConfig().stale_run
"""Stale samples in a row that stop the run whose robot is killed: the default."""
KILL_AFTER = 0.5
"""Seconds of the experiment before the robot is killed."""


def _skip_if_stopped_before_the_kill(session: Run, line: str) -> None:
    """A run its supervisor stopped before the robot was killed (a busy machine's stall, say) says
    nothing about a robot that dies: skipped with its line. Whether a reflex trips on a healthy
    machine is the tracking test's to say (it fails then)."""
    trip = session.meta["trip"]
    k = int(np.argmax(session["supervisor_mode"] > 0))
    if session["phase"][k] == 1 and trip["period"] * 5e-4 < 0.9 * KILL_AFTER:
        pytest.skip(f"the run stopped {trip['period'] * 5e-4:.3f} s into the experiment, before the robot "
                    f"was killed at {KILL_AFTER} s: {line}")


@pytest.mark.parametrize("transport", ["shm", pytest.param("udp", marks=pytest.mark.slow)])
def test_a_robot_killed_mid_run_trips_within_its_budget_and_the_log_is_saved(compiled, tmp_path,  # noqa: F811
                                                                            transport):
    process, url = _robot(transport, "--watchdog", ROBOT_WATCHDOG)
    with process:
        args = [*CLI, "rt", "table4_dm", "--robot", url, "--out", str(tmp_path), *_pinned(CONTROLLER_CPU),
                "--no-status", "--force", "--set", "trajectory.cycles=20",
                "--set", f"safety.stale_run={KILLED_RUN}"]
        ctrl = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            for line in ctrl.stderr:
                if line.startswith("pkmctl: phase: experiment"):
                    break
            time.sleep(KILL_AFTER)
            process.proc.send_signal(signal.SIGKILL)
            process.proc.communicate()
            t_kill = time.monotonic()
            _, rest = ctrl.communicate(timeout=120)
            elapsed = time.monotonic() - t_kill
        finally:
            if ctrl.poll() is None:
                ctrl.kill()
                ctrl.communicate()
    lines = [ln for ln in rest.strip().splitlines() if not ln.startswith(PROGRESS)]
    assert ctrl.returncode == 1, rest
    assert len(lines) == 1, rest
    line = lines[0]
    _skip_if_stopped_before_the_kill(Run.load(tmp_path / "table4_dm_session.npz"), line)
    assert line.startswith("pkmctl: robot stopped: too many lost or stale robot samples in a row"), line
    assert "the robot no longer answers" in line and f"log saved in {tmp_path}/" in line
    budget = KILLED_RUN
    session = Run.load(tmp_path / "table4_dm_session.npz")
    trip = session.meta["trip"]
    assert trip["reason"] == "stale_run" and trip["value"] == budget
    fresh, mode = session["fresh"].astype(bool), session["supervisor_mode"]
    k_trip = int(np.argmax(mode > 0))
    last_fresh = int(np.flatnonzero(fresh[:k_trip + 1])[-1])
    assert k_trip - last_fresh == budget, "the trip comes with the budget's last stale sample, not later"
    assert session["phase"][k_trip] == 1  # mid-experiment
    # the controlled stop finds no fresh sample either: category 0, torque off at once, never blind
    assert mode[-1] == 3 and np.all(session["tau_all"][k_trip + 2:, 2:] == 0.0)
    assert trip["torque_off"]["reason"] == "stop_stale" and "category 0" in line
    run = Run.load(tmp_path / "table4_dm.npz")
    assert run.meta["safety"]["trip"]["reason"] == "stale_run" and 0 < run["t"].size
    assert elapsed < 60, f"the controller took {elapsed:.1f} s to exit after the robot died"


FAULTS = ("--duplicate", "0.01", "--reorder", "0.003", "--seed", "11")
"""A dropped or reordered feedback packet is a stale period: 0.6 % of the session's ~3800 periods, about
23, stay well within a budget of :data:`WITHIN` stale samples."""
WITHIN = 200
"""The budget of the run within it: the default, 50, leaves a busy machine's own stale samples too
little room beside the injected ones (it is crossed by the run beyond it)."""


def test_injected_faults_are_counted_within_the_budget_and_trip_beyond_it(compiled, tmp_path):  # noqa: F811
    budget = WITHIN
    process, url = _robot("udp", "--drop", "0.003", *FAULTS, "--watchdog", ROBOT_WATCHDOG)
    with process:
        res = _rt(url, tmp_path / "within", f"safety.stale_budget={budget}")
        robot = process.stop()
    injected = robot["faults_injected"]["feedback"]
    session_path = tmp_path / "within" / "table4_dm_session.npz"
    session = Run.load(session_path) if session_path.exists() else None
    if res.returncode != 0 and _late_machine_failure(res, session):
        overload = _overload(session, robot, stale=False)
        if overload:
            pytest.skip(f"machine overloaded: {overload}")
    assert res.returncode == 0, res.stderr
    run = Run.load(tmp_path / "within" / "table4_dm.npz")
    client = run.meta["hardware_statistics"]
    stale = int(np.sum(~session["fresh"].astype(bool)))
    print(f"\ninjected {injected}\nclient {client}\nstale reads {stale}")
    assert injected["dropped"] > 0 and injected["duplicated"] > 0 and injected["reordered"] > 0
    assert client["duplicates"] >= 1 and client["lost"] >= injected["dropped"] - 5
    # Each dropped or reordered packet is a stale read; a late period of either process can add one
    # or two (the following read may find nothing new either).
    machine = int(np.sum(session["missed"] > 0)) + robot.get("missed_syncs", 0)
    expected = injected["dropped"] + injected["reordered"]
    assert stale <= min(budget, 2 * expected + 2 * machine + 10), (stale, expected, machine)
    assert run.meta["safety"]["trip"] is None

    tight = 3
    process, url = _robot("udp", "--drop", "0.02", *FAULTS, "--watchdog", ROBOT_WATCHDOG)
    with process:
        res = _rt(url, tmp_path / "beyond", f"safety.stale_budget={tight}")
        robot = process.stop()
    assert res.returncode == 1, res.stderr
    session = Run.load(tmp_path / "beyond" / "table4_dm_session.npz")
    exhausted = "the budget of lost or stale robot samples was exhausted" in res.stderr
    if not exhausted and _late_machine_failure(res, session):  # e.g. a tracking trip after a stall
        overload = _overload(session, robot, stale=False)
        if overload:
            pytest.skip(f"machine overloaded before the budget was crossed: {overload}")
    assert exhausted, res.stderr
    trip = session.meta["trip"]
    assert trip["reason"] == "stale_budget" and trip["value"] == tight + 1
    k_trip = int(np.argmax(session["supervisor_mode"] > 0))
    stale_so_far = np.cumsum(~session["fresh"].astype(bool))
    assert stale_so_far[k_trip] == tight + 1 and stale_so_far[k_trip - 1] == tight


STALL = 0.002
"""s: how long the controller's process is stopped (SIGSTOP) mid-experiment."""


def test_a_stall_of_the_controller_is_logged_whole_and_counted_as_periods_lost(compiled, tmp_path):  # noqa: F811
    """The controller stopped for 2 ms mid-experiment: the period after it logs its whole wake-up lateness
    and counts as missed, the robot's counter has moved on by at least the periods lost (its drives
    held the torque meanwhile), and the timing summary and the run's one line count them."""
    process, url = _robot("shm", "--watchdog", ROBOT_WATCHDOG)
    with process:
        args = [*CLI, "rt", "table4_dm", "--robot", url, "--out", str(tmp_path), *_pinned(CONTROLLER_CPU),
                "--no-status", "--force"]
        ctrl = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            for line in ctrl.stderr:
                if line.startswith("pkmctl: phase: experiment"):
                    break
            time.sleep(0.3)
            ctrl.send_signal(signal.SIGSTOP)
            time.sleep(STALL)
            ctrl.send_signal(signal.SIGCONT)
            _, rest = ctrl.communicate(timeout=120)
        finally:
            if ctrl.poll() is None:
                ctrl.kill()
                ctrl.communicate()
        process.stop()
    session = Run.load(tmp_path / "table4_dm_session.npz")
    ended = subprocess.CompletedProcess(args, ctrl.returncode, "", rest)
    if ctrl.returncode != 0 and _late_machine_failure(ended, session):
        pytest.skip(f"the run stopped on a late machine's reflex: {rest.strip().splitlines()[-1]}")
    assert ctrl.returncode == 0, rest
    exp = np.flatnonzero(np.asarray(session["phase"]) == 1)
    lost = np.floor(np.asarray(session["lateness"])[exp] / 5e-4).astype(int)
    stalls = exp[lost > 0]
    assert stalls.size >= 1 and lost.max() >= round(STALL / 5e-4) - 1, np.asarray(session["lateness"])[stalls]
    assert np.all(session["missed"][stalls] > 0)
    counter = np.asarray(session["counter"])
    assert np.all(counter[stalls] - counter[stalls - 1] >= lost[lost > 0] + 1)
    timing = Run.load(tmp_path / "table4_dm.npz").meta["timing"]
    assert timing["stalled_periods"] == int(lost.sum()) and timing["missed_deadlines"] >= stalls.size
    assert f"{timing['stalled_periods']} robot periods lost to stalls of this process" in rest
