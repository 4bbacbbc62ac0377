"""The simulated robot process: command line, clean exit, timing, watchdog (real processes).

Also the helpers the ``shm`` and ``udp`` tests share: a robot process that is always stopped and
cleaned up, a controller process to kill, an observer of the shared memory, and the comparison of a
recorded session with a ``LocalRobot`` driven with ``delay_samples = 1``.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from pkmctl.hardware.interface import DriveConfig, Feedback, HardwareInfo
from pkmctl.hardware.protocol import ShmLayout, seqlock_read, shm_lock_path
from tests.cli_server import run_module

SCENARIO = "table4_dm"
PERIOD = 0.0005
DRIVES = [DriveConfig(8192, 21.0)] * 2
HOLD = np.array([3.49238773, -1.40761063])  # the torque that holds the Par2 at rest at its start
WATCHDOG = 20  # periods: 10 ms, so that a test controller on a loaded machine does not trip it early
READY_TIMEOUT = 120.0  # a robot process loads compiled kernels; after a source change it compiles them


@pytest.fixture(scope="session")
def compiled():
    """Compile the kernels the robot uses once in this process, so robot processes load them cached."""
    from pkmctl.hardware.local import LocalRobot
    from pkmctl.hardware.robot_sim import SimulatedRobot
    from pkmctl.scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    SimulatedRobot(scenario)
    local = LocalRobot(scenario)
    local.configure()
    local.activate()
    local.write(np.zeros(2))


def unique_name() -> str:
    """A shared-memory name no other test uses."""
    return f"pkmtest-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sampled_until(observer, holds, what: str, timeout: float = 60.0) -> tuple:
    """The first sample of ``observer`` (:class:`ShmObserver`) for which ``holds(sample)`` is true,
    polled every 10 ms; AssertionError naming ``what`` after ``timeout`` s (a loaded machine's robot
    process takes longer to get there, never another way)."""
    deadline = time.monotonic() + timeout
    while True:
        sample = observer.sample()
        if holds(sample):
            return sample
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:g} s; last sample {sample}")
        time.sleep(0.01)


def wait_line(proc: subprocess.Popen, timeout: float) -> str:
    """The next line on ``proc``'s stdout, or AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.1)
        if ready:
            return proc.stdout.readline().strip()
        if proc.poll() is not None:
            raise AssertionError(f"process exited {proc.returncode}: {proc.stderr.read()}")
    raise AssertionError(f"no line from the process within {timeout} s")


class RobotProcess:
    """``python -m pkmctl.hardware.robot_sim`` in a child process, stopped and cleaned up on exit.

    Parameters
    ----------
    args : str
        Command-line arguments after the scenario.
    shm : str, optional
        The shared-memory name it serves (removed at the end if the robot left it).
    scenario : str
        The scenario it simulates.
    cli : bool
        Start it as a user types it, ``pkmctl robot-sim``, instead of the module.
    """

    def __init__(self, *args: str, shm: str | None = None, scenario: str = SCENARIO, cli: bool = False):
        self.shm = shm
        command = ["pkmctl", "robot-sim"] if cli else ["pkmctl.hardware.robot_sim"]
        self.args = [sys.executable, "-m", *command, scenario, *args]
        self.proc: subprocess.Popen | None = None
        self.stats: dict | None = None
        self.stderr = ""

    def __enter__(self) -> RobotProcess:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = wait_line(self.proc, READY_TIMEOUT)
            assert line == "ready", line
        except BaseException:
            self.__exit__()
            raise
        return self

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> dict:
        """Send ``sig``, wait for the exit (128 + the signal: 130 after a Ctrl-C, 143 after SIGTERM; 0
        at the end of ``--duration``); the exit JSON line (also kept in :attr:`stats`)."""
        expected = 0
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            expected = 128 + sig
        try:
            _, self.stderr = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, self.stderr = self.proc.communicate()
            raise AssertionError("the robot did not exit on its signal") from None
        assert self.proc.returncode == expected, self.stderr
        self.stats = json.loads(self.stderr.strip().splitlines()[-1])
        return self.stats

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        if self.shm is not None:
            for path in (f"/dev/shm/{self.shm}", shm_lock_path(self.shm)):
                Path(path).unlink(missing_ok=True)


CONTROLLER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from pkmctl.hardware.interface import DriveConfig, Feedback, HardwareInfo
    kind, where = sys.argv[1], sys.argv[2]
    drives = [DriveConfig(8192, 21.0)] * 2
    if kind == "shm":
        from pkmctl.hardware.shm import ShmRobot
        robot = ShmRobot(HardwareInfo(where, drives, 0.0005))
    else:
        from pkmctl.hardware.udp import UdpRobot
        robot = UdpRobot(HardwareInfo(f"127.0.0.1:{where}", drives, 0.0005))
    robot.configure()
    robot.activate()
    print("active", robot.robot_time(), flush=True)
    fb = Feedback(2)
    torque = np.array([float(v) for v in sys.argv[3].split(",")])
    try:
        while True:
            if robot.read(fb):
                robot.write(torque)
            time.sleep(5e-5)
    finally:
        robot.close()
""")


class ControllerProcess:
    """A controller in a child process that enables the robot and writes a constant torque until killed.

    Parameters
    ----------
    kind : str
        ``"shm"`` or ``"udp"``.
    where : str
        The shared-memory name or the UDP port.
    torque : sequence of float
        Joint torques it writes each period, N·m.
    """

    def __init__(self, kind: str, where, torque):
        self.args = [sys.executable, "-c", CONTROLLER, kind, str(where), ",".join(str(t) for t in torque)]
        self.proc: subprocess.Popen | None = None
        self.robot_time = 0

    def __enter__(self) -> ControllerProcess:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = wait_line(self.proc, 60)
            assert line.startswith("active"), line
            self.robot_time = int(line.split()[1])
        except BaseException:
            self.__exit__()
            raise
        return self

    def kill(self) -> int:
        """SIGKILL it; the time of the kill, ns on CLOCK_MONOTONIC."""
        t = time.monotonic_ns()
        self.proc.kill()
        self.proc.communicate()
        return t

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


class ShmObserver:
    """Reads the robot's feedback block without claiming the robot (a test's privilege)."""

    def __init__(self, name: str):
        from multiprocessing import resource_tracker, shared_memory

        self._shm = shared_memory.SharedMemory(name)
        resource_tracker.unregister(self._shm._name, "shared_memory")
        self._fb = ShmLayout(2).feedback_arrays(self._shm.buf)

    def sample(self) -> tuple:
        """``(counter, timestamp_ns, counts, statuswords, torque applied, fault code)``."""
        fb = self._fb
        while True:
            value = seqlock_read(fb["head"], lambda: (int(fb["head"][1]), int(fb["head"][2]),
                                                      fb["counts"].copy(), fb["status"].copy(),
                                                      fb["torque"].copy(), int(fb["fault"][0])))
            if value is not None:
                return value

    def close(self) -> None:
        """Release the mapping."""
        self._fb = None
        self._shm.close()


# -- recording a session and replaying it on the local backend ----------------------------------------


def block_torque(j: int) -> np.ndarray:
    """Torque of block ``j`` of periods: distinct per block, moving the robot slowly (a test process
    slowed down by a loaded machine records for longer: the robot must stay in its workspace)."""
    return HOLD + np.array([0.4 + 0.02 * j, -0.25 - 0.01 * j])


def hold_torque(counts: np.ndarray, start: np.ndarray, previous: np.ndarray, periods: int = 1) -> np.ndarray:
    """A PD holding the robot at the encoder counts ``start`` (gravity compensated at the start), N·m;
    ``previous`` are the counts ``periods`` robot periods earlier (the rate's difference quotient)."""
    q, q_prev = (counts - start) * DRIVES[0].joint_per_count, (previous - start) * DRIVES[0].joint_per_count
    return HOLD - 100.0 * q - 5.0 * (q - q_prev) / (max(periods, 1) * PERIOD)


def record_session(robot, periods: int, block: int = 40, hold: bool = False) -> dict:
    """Activate ``robot``, then answer ``periods`` fresh samples with piecewise-constant torques.

    Parameters
    ----------
    robot : CyclicClient
        A configured robot.
    periods : int
        Fresh samples to answer.
    block : int
        Samples per block of constant torque (:func:`block_torque`).
    hold : bool
        Hold the robot at its start with a PD instead (for long sessions).

    Returns
    -------
    dict
        ``samples``: counter → (counts, torque applied, timestamp); ``writes``: list of (counter
        answered, block); ``elapsed``: s from the first to the last sample.
    """
    robot.activate()
    fb = Feedback(2)
    samples, writes = {}, []
    t0 = start = previous = None
    last = 0
    while len(samples) < periods:
        if robot.read(fb):
            samples[fb.counter] = (fb.counts.copy(), robot.torque_applied.copy(), fb.timestamp_ns)
            j = len(samples) // block
            if hold:
                start = fb.counts.copy() if start is None else start
                robot.write(hold_torque(fb.counts, start, fb.counts if previous is None else previous,
                                        fb.counter - last))
                previous, last = fb.counts.copy(), fb.counter
            else:
                robot.write(block_torque(j))
            writes.append((fb.counter, j))
            t0 = t0 if t0 is not None else time.monotonic()
        time.sleep(2e-5)
    elapsed = time.monotonic() - t0
    robot.deactivate()
    return {"samples": samples, "writes": writes, "elapsed": elapsed}


def applied_torques(samples: dict, first: int, last: int) -> dict:
    """The torque applied at every sync in ``[first, last]``, where the samples tell it unambiguously.

    A sync whose sample was not read applied the torque of the samples around it when both agree
    (the applied block can only move forward); where they differ the sync is left out.
    """
    known = {k: samples[k][1] for k in samples}
    out, k = {}, first
    while k <= last:
        if k in known:
            out[k] = known[k]
            k += 1
            continue
        after = next(j for j in range(k, last + 2) if j in known or j == last + 1)
        before = known.get(k - 1)
        if before is not None and after in known and np.array_equal(before, known[after]):
            out.update({j: before for j in range(k, after)})
        k = after
    return out


def check_against_local(record: dict, enabled_at: int) -> int:
    """Replay the robot's applied torques on a ``LocalRobot`` with one period of delay; counts must agree.

    Returns
    -------
    int
        Samples compared (the replay stops where the applied torque cannot be told).
    """
    from pkmctl.hardware.local import LocalRobot
    from pkmctl.scenario import load_scenario

    samples = record["samples"]
    first_read = min(samples)
    last = max(samples)
    applied = applied_torques(samples, first_read, last)
    for k in range(enabled_at, first_read):
        applied[k] = np.zeros(2)  # activation: zero torque until the first write is applied
    local = LocalRobot(load_scenario(SCENARIO, ["plant.delay_samples=1"]))
    local.configure()
    local.activate()
    fb = Feedback(2)
    compared = 0
    for k in range(enabled_at, last):
        local.read(fb)
        if k in samples:
            assert np.array_equal(fb.counts, samples[k][0]), (k, fb.counts, samples[k][0])
            compared += 1
        if k + 1 not in applied:
            break
        local.write(applied[k + 1])  # applied at the next write, over the period of sync k + 1
    return compared


def check_one_period_delay(record: dict) -> float:
    """Each block's torque shows first in the sample after the one its first write answered.

    Returns
    -------
    float
        Fraction of the blocks applied exactly one period later (the rest: the controller was late).
    """
    samples, writes = record["samples"], record["writes"]
    on_time = blocks = 0
    for i, (counter, j) in enumerate(writes):
        if i == 0 or writes[i - 1][1] == j or counter + 10 > max(samples):
            continue  # not the first write of a block, or the session ended before it could show
        blocks += 1
        torque = block_torque(j)
        shown = [k for k in sorted(samples) if np.array_equal(samples[k][1], torque)]
        assert shown and shown[0] > counter, f"block {j} applied before the sample {counter} it answers"
        on_time += shown[0] == counter + 1
    return on_time / blocks


def check_by_counts(record: dict, robot_stats: dict, compared: int) -> None:
    """What a late machine may change, bounded by the counts the robot reports, not by the clock:

    * the replay compared at least two blocks of torque, so that a step of torque was seen acting one
      period later (every sample compared agreed) — unless the controller, this test, missed more
      than 5 % of the robot's samples, or the replay stopped at a sample it missed (seen: sample 9
      missed, the replay stopped after 1), in every attempt: then the machine is overloaded, and
      the test is skipped with those counts;
    * every sample the controller did not read is a sync at which the robot had no fresh command
      (its ``stale_periods``) or one it skipped itself (``missed_syncs``);
    * every block of torque not applied exactly one period after its first write answered a
      command the robot counted late (``commands_late``), or came after a stale sync.
    """
    samples = record["samples"]
    span = max(samples) - min(samples) + 1
    robot = robot_stats["robot"]
    unread = span - len(samples)
    if compared < 2 * 40:
        first = min(samples)
        gap = next((k for k in range(first, max(samples)) if k not in samples), None)
        if unread > 0.05 * span or (gap is not None and gap <= first + compared + 1):
            pytest.skip(f"machine overloaded: the test's controller missed {unread} of the robot's {span} "
                        f"samples (the first at sample {gap}, where the replay stopped), so only {compared} "
                        "could be compared")
        raise AssertionError(f"only {compared} samples could be compared, {unread} of {span} unread")
    assert unread <= robot["stale_periods"] + robot_stats["missed_syncs"] + 2, (unread, robot)
    late = round((1.0 - check_one_period_delay(record)) * _blocks(record))
    assert late <= robot["commands_late"] + robot["stale_periods"] + 1, (late, robot)


def _blocks(record: dict) -> int:
    samples, writes = record["samples"], record["writes"]
    return sum(1 for i, (counter, j) in enumerate(writes)
               if not (i == 0 or writes[i - 1][1] == j or counter + 10 > max(samples)))


def comparable_session(robot_args, connect, periods: int = 400, attempts: int = 4) -> tuple:
    """Record a session on a new robot until at least 200 samples can be replayed on a ``LocalRobot``.

    The test process itself may stall for a few periods; when such a gap straddles a change of
    torque the replay stops there, and the session is recorded again (every sample compared must
    agree, whatever the attempt).

    Parameters
    ----------
    robot_args : callable
        Returns ``(args, shm name or None)`` of a new robot process.
    connect : callable
        Returns a controller for a robot process (not configured).
    periods : int
        Fresh samples per session.
    attempts : int
        Sessions at most.

    Returns
    -------
    tuple
        ``(record, client statistics, robot statistics, robot time, samples compared)``.
    """
    for _ in range(attempts):
        args, shm = robot_args()
        with RobotProcess(*args, shm=shm) as process:
            robot = connect()
            try:
                robot.configure()
                t0 = robot.robot_time()
                record = record_session(robot, periods)
                client = robot.statistics()
            finally:
                robot.close()
                robot.close()
            time.sleep(0.02)  # the robot reads the controller's last packets at its next syncs
            stats = process.stop()
        compared = check_against_local(record, enabled_period(stats))
        if compared >= 200:
            break
    return record, client, stats, t0, compared


def enabled_period(stats: dict) -> int:
    """The sync at which the robot's drives were first all enabled (from its exit statistics)."""
    return next(e["period"] for e in stats["robot"]["events"] if e["event"] == "enabled")


# -- the command line -------------------------------------------------------------------------------


def run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_module("pkmctl.hardware.robot_sim", *args, timeout=timeout)


@pytest.mark.parametrize(("args", "message"), [
    (("no_such_scenario", "--shm", "x"), "neither a file nor a shipped scenario"),
    ((SCENARIO,), "one of the arguments --shm --udp --ethercat is required"),
    ((SCENARIO, "--shm", "a/b"), "shared-memory name"),
    ((SCENARIO, "--udp", "70000"), "port must be in [0, 65535]"),
    ((SCENARIO, "--udp", "5000", "--drop", "1.5"), "probability in [0, 1]"),
    ((SCENARIO, "--shm", "x", "--drop", "0.1"), "act on UDP"),
    ((SCENARIO, "--shm", "x", "--busy-wait", "--rt-priority", "50"), "busy_wait with a SCHED_FIFO"),
    ((SCENARIO, "--shm", "x", "--start", "1,a"), "--start takes joint angles"),
    ((SCENARIO, "--shm", "x", "--watchdog", "0"), "watchdog_periods must be"),
    ((SCENARIO, "--shm", "x", "--set", "plant.nope=1"), "nope"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = run_cli(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert result.stdout == ""


def test_wrong_start_length_is_refused(compiled):
    name = unique_name()
    result = run_cli(SCENARIO, "--shm", name, "--start", "1,2,3")
    assert result.returncode == 2
    assert "2 finite joint angles" in result.stderr
    assert not Path(f"/dev/shm/{name}").exists()


def test_existing_name_is_refused_and_left_alone(compiled):
    name = unique_name()
    with RobotProcess("--shm", name, shm=name) as first:
        result = run_cli(SCENARIO, "--shm", name)
        assert result.returncode == 2
        assert f"shared memory {name} already exists" in result.stderr
        assert Path(f"/dev/shm/{name}").exists()
        first.stop()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_it_cleanly_with_128_plus_its_number_and_removes_the_memory(compiled, sig):
    name = unique_name()
    with RobotProcess("--shm", name, shm=name) as robot:
        assert Path(f"/dev/shm/{name}").exists() and Path(shm_lock_path(name)).exists()
        stats = robot.stop(sig)
    assert stats["stopped_by"] == signal.Signals(sig).name
    assert not Path(f"/dev/shm/{name}").exists() and not Path(shm_lock_path(name)).exists()


def test_pkmctl_robot_sim_exits_130_on_ctrl_c_with_its_statistics_not_nothing_was_written(compiled):
    """The command a user types, in a terminal: Ctrl-C stops the robot cleanly (its statistics, and
    its log when asked, are written), so it exits 130 without the "nothing was written" line."""
    name = unique_name()
    with RobotProcess("--shm", name, shm=name, cli=True) as robot:
        stats = robot.stop(signal.SIGINT)  # asserts exit code 130
    assert stats["stopped_by"] == "SIGINT" and "nothing was written" not in robot.stderr


def test_robot_timing_over_2_s(compiled):
    """2 s at 2 kHz: the exit line reports the robot's own lateness (not asserted tight: shared CPUs)."""
    name = unique_name()
    with RobotProcess("--shm", name, "--duration", "2", shm=name) as robot:
        robot.proc.wait(timeout=30)
        stats = robot.stop()
    assert stats["periods"] == 4000 and stats["stopped_by"] is None
    lateness = stats["lateness_us"]
    assert set(lateness) == {"p50", "p90", "p99", "p99.9", "max"}
    assert 0 <= lateness["p50"] <= lateness["p90"] <= lateness["p99"] <= lateness["p99.9"] <= lateness["max"]
    assert stats["wakeups"] + stats["missed_syncs"] == 4000
    print(f"\nrobot lateness over 2 s (µs): {lateness}, missed syncs {stats['missed_syncs']}")


def test_udp_on_a_network_address_warns(compiled):
    port = free_udp_port()
    with RobotProcess("--udp", f"0.0.0.0:{port}", "--duration", "0.05") as robot:
        robot.proc.wait(timeout=30)
        robot.stop()
    warning = robot.stderr.strip().splitlines()[0]
    assert "warning" in warning and "reachable from the network" in warning


# -- the watchdog -----------------------------------------------------------------------------------


def test_shm_watchdog_stops_the_robot_when_its_controller_is_killed(compiled):
    from pkmctl.hardware.cia402 import State, decode_state
    from pkmctl.hardware.robot_sim import WATCHDOG_FAULT
    from pkmctl.hardware.shm import ShmRobot

    name, push = unique_name(), HOLD + [1.0, 0.0]
    with RobotProcess("--shm", name, "--watchdog", str(WATCHDOG), shm=name) as robot:
        observer = ShmObserver(name)
        try:
            with ControllerProcess("shm", name, push) as controller:
                sampled_until(observer, lambda s: np.allclose(s[4], push), "the push applied")
                time.sleep(0.2)  # the robot speeds up under the constant torque
                t_kill = controller.kill()
                k_kill = -(-(t_kill - controller.robot_time) // round(PERIOD * 1e9))
            faulted = lambda s: all(decode_state(int(w)) == State.FAULT for w in s[3])  # noqa: E731
            _, _, counts, _, torque, fault = sampled_until(observer, faulted, "both drives in FAULT")
            assert fault == WATCHDOG_FAULT and np.all(torque == 0)
            time.sleep(0.05)
            assert np.array_equal(observer.sample()[2], counts), "the robot must be held still"
            # a new controller resets the fault and enables the drives again (the lock died with the first)
            with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as second:
                second.configure()
                second.activate()
                assert second.fault_code == 0
        finally:
            observer.close()
        stats = robot.stop()
    events = stats["robot"]["events"]
    trip = next(e for e in events if e["event"] == "watchdog")
    still = next(e for e in events if e["event"] == "standstill")
    assert stats["robot"]["watchdog_trips"] == 1 and trip["stale_periods"] == WATCHDOG
    assert trip["period"] <= k_kill + WATCHDOG + 1 + stats["missed_syncs"], (trip, k_kill)
    assert 0 < still["period"] - trip["period"] <= 2 * 0.05 / PERIOD
    assert stats["robot"]["qdot"] == [0.0, 0.0]


def test_udp_watchdog_stops_the_robot_and_frees_the_session(compiled):
    from pkmctl.hardware.udp import UdpRobot

    port = free_udp_port()
    with RobotProcess("--udp", str(port), "--watchdog", str(WATCHDOG)) as robot:
        with ControllerProcess("udp", port, HOLD + [1.0, 0.0]) as controller:
            time.sleep(0.2)
            t_kill = controller.kill()
            k_kill = -(-(t_kill - controller.robot_time) // round(PERIOD * 1e9))
        time.sleep(0.3)
        # the dead one no longer holds it
        with UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD)) as second:
            second.configure()
            second.activate()
            fb = Feedback(2)
            while not second.read(fb):
                time.sleep(1e-4)
        stats = robot.stop()
    r = stats["robot"]
    trip = next(e for e in r["events"] if e["event"] == "watchdog")
    still = next(e for e in r["events"] if e["event"] == "standstill")
    assert r["watchdog_trips"] == 1 and trip["period"] <= k_kill + WATCHDOG + 1 + stats["missed_syncs"]
    assert 0 < still["period"] - trip["period"] <= 2 * 0.05 / PERIOD
    assert stats["sessions"] == 2 and stats["refused"].get("busy", 0) == 0
    assert [e["event"] for e in r["events"]].count("enabled") == 2
