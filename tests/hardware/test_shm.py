"""The ``shm`` backend against a robot process: attach, claim, enable, fresh samples, one period of delay."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pkmctl.hardware.interface import (
    DriveConfig,
    Feedback,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    Lifecycle,
)
from pkmctl.hardware.protocol import VERSION, ShmLayout, shm_lock_path
from pkmctl.hardware.shm import ShmRobot
from tests.hardware.test_robot_sim import (
    DRIVES,
    PERIOD,
    RobotProcess,
    check_by_counts,
    comparable_session,
    compiled,  # noqa: F401  (fixture)
    unique_name,
)


def test_missing_robot_says_how_to_start_it():
    name = unique_name()
    robot = ShmRobot(HardwareInfo(name, DRIVES, PERIOD))
    message = f"no simulated robot named {name}: start pkmctl robot-sim --shm {name}"
    with pytest.raises(HardwareError, match=message):
        robot.configure()
    robot.close()
    robot.close()


@pytest.fixture
def shm_robot(compiled):  # noqa: F811
    name = unique_name()
    with RobotProcess("--shm", name, shm=name) as robot:
        yield name, robot


def test_session_reads_at_the_robot_rate_and_torque_acts_one_period_later(compiled):  # noqa: F811
    names = []

    def robot_args():
        names.append(unique_name())
        return ("--shm", names[-1], "--watchdog", "200"), names[-1]  # the watchdog is tested apart

    def connect():
        robot = ShmRobot(HardwareInfo(names[-1], DRIVES, PERIOD))
        assert isinstance(robot, HardwareInterface) and robot.capabilities.paced
        return robot

    record, stats, robot_stats, t0, compared = comparable_session(robot_args, connect)
    check_by_counts(record, robot_stats, compared)
    samples = record["samples"]
    assert all(t == t0 + k * round(PERIOD * 1e9) for k, (_, _, t) in samples.items()), "robot time"
    assert stats["fresh"] == 400 and stats["stale"] == stats["reads"] - 400
    # The command slot holds the latest command, as a drive's output PDO does: when the test process
    # stalls, an answer misses its sync (a stale period for the robot), lands beside the next one and
    # only the newer is taken. Activation and deactivation add a few commands.
    applied, stale = robot_stats["robot"]["commands_applied"], robot_stats["robot"]["stale_periods"]
    assert 400 - stale <= applied <= 400 + 20, f"the robot applied {applied} of 400 answers ({stale} stale)"
    counts = [c for c, _, _ in samples.values()]
    assert np.abs(counts[-1] - counts[0]).max() > 100, "the torque moves the robot"
    assert not Path(f"/dev/shm/{names[-1]}").exists()


def test_the_memory_survives_a_controller_that_exits(shm_robot):
    """Attaching must not hand the robot's block to the controller's resource tracker."""
    name, process = shm_robot
    script = textwrap.dedent(f"""
        from pkmctl.hardware.interface import DriveConfig, HardwareInfo
        from pkmctl.hardware.shm import ShmRobot
        robot = ShmRobot(HardwareInfo({name!r}, [DriveConfig(8192, 21.0)] * 2, 0.0005))
        robot.configure()
        robot.activate()
        robot.close()
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "leaked" not in result.stderr
    time.sleep(0.2)
    assert Path(f"/dev/shm/{name}").exists()
    with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as robot:
        robot.configure()


def test_a_second_controller_is_refused(shm_robot):
    name, _ = shm_robot
    script = textwrap.dedent(f"""
        import sys
        from pkmctl.hardware.interface import DriveConfig, HardwareError, HardwareInfo
        from pkmctl.hardware.shm import ShmRobot
        robot = ShmRobot(HardwareInfo({name!r}, [DriveConfig(8192, 21.0)] * 2, 0.0005))
        try:
            robot.configure()
        except HardwareError as err:
            print(err)
            sys.exit(3)
    """)
    with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as first:
        first.configure()
        result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
        assert result.returncode == 3, result.stderr
        assert result.stdout.strip() == f"robot {name} is already driven by another controller"
        first.activate()
    with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as after:  # released by close()
        after.configure()


@pytest.mark.parametrize(("drives", "period", "message"), [
    ([DriveConfig(8192, 21.0)] * 3, PERIOD, "has 2 joints, the controller 3"),
    (DRIVES, 0.001, "runs at a period of 0.5 ms, the controller at 1 ms"),
    ([DriveConfig(4096, 21.0)] * 2, PERIOD, "drive 0: robot .* has 8192 counts/rev and gear 21"),
    ([DriveConfig(8192, 21.0, direction=-1)] * 2, PERIOD, "direction 1 and offset 0"),
])
def test_a_robot_that_does_not_match_is_refused(shm_robot, drives, period, message):
    name, _ = shm_robot
    robot = ShmRobot(HardwareInfo(name, drives, period))
    with pytest.raises(HardwareError, match=message):
        robot.configure()
    with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as ok:  # the refused one released everything
        ok.configure()


def test_life_cycle_is_enforced(shm_robot):
    name, _ = shm_robot
    with ShmRobot(HardwareInfo(name, DRIVES, PERIOD)) as robot:
        with pytest.raises(HardwareError, match="configure\\(\\) it first"):
            robot.activate()
        robot.configure()
        refused = "write\\(\\) on robot shm://.*, which is inactive; activate\\(\\) it first"
        with pytest.raises(HardwareError, match=refused):
            robot.write(np.zeros(2))
        robot.activate()
        with pytest.raises(HardwareError, match="non-finite torque"):
            robot.write(np.array([np.nan, 0.0]))
        fb = Feedback(2)
        while not robot.read(fb):
            time.sleep(1e-4)
        assert robot.enabled_at is not None and fb.counter >= robot.enabled_at
        robot.deactivate()
        assert not robot.read(fb) or fb.fresh


@pytest.mark.parametrize(("version", "magic", "message"), [
    (VERSION + 1, None, f"the robot speaks protocol version {VERSION + 1}, this controller {VERSION}"),
    (None, 0x12345678, "is not a pkmctl robot \\(wrong magic\\)"),
])
def test_a_block_of_another_version_or_garbage_is_refused(version, magic, message):
    """A block written by another protocol version, or not by a robot at all, is refused by name."""
    import struct
    from multiprocessing import shared_memory

    from pkmctl.hardware.protocol import MAGIC_SHM

    name = unique_name()
    layout = ShmLayout(2)
    block = shared_memory.SharedMemory(name, create=True, size=layout.size)
    try:
        struct.pack_into("<IHHQQd", block.buf, 0, magic or MAGIC_SHM, version or VERSION, 2,
                         round(PERIOD * 1e9), 8192, 21.0)
        robot = ShmRobot(HardwareInfo(name, DRIVES, PERIOD))
        with pytest.raises(HardwareError, match=f"shared memory {name}: .*{message}"):
            robot.configure()
        assert robot.lifecycle is Lifecycle.UNCONFIGURED
        robot.close()
    finally:
        block.close()
        block.unlink()
        Path(shm_lock_path(name)).unlink(missing_ok=True)


def test_the_clients_freshness_a_repeated_or_older_counter_or_a_torn_block_is_stale():
    """The controller's side alone, on a block this test writes: a sample is fresh only when its counter
    is newer than the last one delivered; a repeated counter, an older one, or a block caught mid-write
    (odd sequence) is stale, and counted so."""
    import threading
    from multiprocessing import shared_memory

    from pkmctl.hardware.protocol import robot_identity, seqlock_write
    from pkmctl.scenario import load_scenario

    name = unique_name()
    layout = ShmLayout(2)
    block = shared_memory.SharedMemory(name, create=True, size=layout.size)
    identity = robot_identity(load_scenario("table4_dm"))
    layout.write_header(block.buf, round(PERIOD * 1e9), 8192, 21.0, identity["kind"], identity["robot_hash"])
    fb = layout.feedback_arrays(block.buf)

    def publish(counter, counts=(1, 2)):
        def write():
            fb["head"][1], fb["head"][2] = counter, counter * round(PERIOD * 1e9)
            fb["counts"][:] = counts
        seqlock_write(fb["head"], write)

    stop = threading.Event()

    def running():  # the robot's counter advances while the client configures
        c = 1
        while not stop.is_set():
            publish(c)
            c += 1
            time.sleep(PERIOD)
    thread = threading.Thread(target=running)
    thread.start()
    robot = ShmRobot(HardwareInfo(name, DRIVES, PERIOD, identity))
    try:
        robot.configure()
        stop.set()
        thread.join()
        feedback = Feedback(2)
        last = int(fb["head"][1])
        publish(last + 1, (10, 20))
        assert robot.read(feedback) and feedback.counter == last + 1 and list(feedback.counts) == [10, 20]
        assert not robot.read(feedback), "the same counter again is stale"
        publish(last + 1, (11, 21))
        assert not robot.read(feedback) and list(feedback.counts) == [10, 20], "a repeated counter is stale"
        publish(last - 3, (12, 22))
        assert not robot.read(feedback), "an older counter is stale"
        fb["head"][0] += 1  # the writer mid-write: the sequence odd
        assert not robot.read(feedback)
        fb["head"][0] += 1
        publish(last + 2, (13, 23))
        assert robot.read(feedback) and feedback.counter == last + 2
        stats = robot.statistics()
        assert stats["stale"] == 4 and stats["torn"] == 1 and stats["fresh"] == 2
    finally:
        from multiprocessing import resource_tracker

        stop.set()
        thread.join()
        robot.close()
        resource_tracker.register(block._name, "shared_memory")  # the client took it off the tracker
        block.close()
        block.unlink()
        Path(shm_lock_path(name)).unlink(missing_ok=True)
