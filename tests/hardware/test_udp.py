"""The ``udp`` backend against a robot process on loopback: session, refusals, one period of delay, faults."""

from __future__ import annotations

import signal
import socket
import struct
import time
import zlib

import numpy as np
import pytest

from pkmctl.hardware.interface import DriveConfig, HardwareError, HardwareInfo, HardwareInterface, Lifecycle
from pkmctl.hardware.protocol import VERSION, Packet, PacketType, pack, unpack
from pkmctl.hardware.udp import SequenceTracker, UdpRobot, parse_address
from tests.hardware.test_robot_sim import (
    DRIVES,
    HOLD,
    PERIOD,
    ControllerProcess,
    RobotProcess,
    check_by_counts,
    comparable_session,
    compiled,  # noqa: F401  (fixture)
    free_udp_port,
    record_session,
)


def test_sequence_tracker_counts_losses_duplicates_and_reordering():
    t = SequenceTracker()
    verdicts = [t.classify(k) for k in (1, 2, 4, 4, 3, 7, 6, 2)]
    assert verdicts == ["new", "new", "new", "duplicate", "reordered", "new", "reordered", "duplicate"]
    assert (t.lost, t.duplicates, t.reordered) == (1, 2, 2)  # 5 is missing
    wrapping = SequenceTracker(modulus=2**32)
    assert [wrapping.classify(k) for k in (2**32 - 1, 0, 1)] == ["new", "new", "new"]


@pytest.mark.parametrize(("text", "address"), [("5000", ("127.0.0.1", 5000)), ("h:1", ("h", 1)),
                                               ("[::1]:7", ("::1", 7)), (9, ("127.0.0.1", 9))])
def test_parse_address(text, address):
    assert parse_address(text) == address


@pytest.mark.parametrize(("text", "least", "message"), [
    ("[::1]:9000:1", 0, "numeric port"),
    ("[::1]9000", 0, "[HOST]:PORT"),
    ("[::1", 0, "[HOST]:PORT"),
    ("[]:9000", 0, "[HOST]:PORT"),
    ("h:70000", 0, "UDP port must be in [0, 65535], got 70000"),
    ("h:0", 1, "must be in [1, 65535], got 0"),
])
def test_a_bad_address_names_what_is_wrong_with_it(text, least, message):
    with pytest.raises(HardwareError) as err:
        parse_address(text, least_port=least)
    assert message in str(err.value)


def test_rt_names_the_range_of_the_robots_port(tmp_path):
    """``--robot udp://HOST:PORT`` needs a port to send to: 0 (pick a free one) and 70000 are refused,
    with the range the robot's port has."""
    from pkmctl import load_scenario
    from pkmctl.runtime import connect

    for port in (0, 70000):
        with pytest.raises(HardwareError, match=r"the robot's UDP port \(udp://HOST:PORT\) must be in \[1, "
                                                r"65535\], got " + str(port)):
            connect(f"udp://127.0.0.1:{port}", load_scenario("table4_dm"))


def test_no_robot_answers():
    port = free_udp_port()
    robot = UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD), timeout=0.3)
    t = time.monotonic()
    with pytest.raises(HardwareError, match=f"no simulated robot answered at udp://127.0.0.1:{port}"):
        robot.configure()
    assert time.monotonic() - t < 10.0  # it gives up after its timeout, not never
    robot.close()
    robot.close()


@pytest.fixture
def udp_robot(compiled):  # noqa: F811
    port = free_udp_port()
    with RobotProcess("--udp", str(port), "--watchdog", "200") as robot:
        yield port, robot


def test_session_reads_at_the_robot_rate_and_torque_acts_one_period_later(compiled):  # noqa: F811
    ports = []

    def robot_args():
        ports.append(free_udp_port())
        return ("--udp", str(ports[-1]), "--watchdog", "200"), None  # the watchdog is tested apart

    def connect():
        robot = UdpRobot(HardwareInfo(f"127.0.0.1:{ports[-1]}", DRIVES, PERIOD))
        assert isinstance(robot, HardwareInterface) and robot.capabilities.paced
        return robot

    record, stats, robot_stats, t0, compared = comparable_session(robot_args, connect)
    check_by_counts(record, robot_stats, compared)
    samples = record["samples"]
    assert all(t == t0 + k * round(PERIOD * 1e9) for k, (_, _, t) in samples.items()), "robot time"
    assert stats["invalid"] == stats["duplicates"] == stats["reordered"] == 0
    assert robot_stats["sessions"] == 1 and robot_stats["command_lost"] == 0
    assert any(e["event"] == "bye" for e in robot_stats["robot"]["events"])


def _exchange(port: int, data: bytes) -> Packet:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(2.0)
        s.sendto(data, ("127.0.0.1", port))
        return unpack(s.recv(4096))


def _with_version(data: bytes, version: int) -> bytes:
    body = data[:4] + struct.pack("<H", version) + data[6:-4]
    return body + struct.pack("<I", zlib.crc32(body))


def test_garbage_wrong_version_and_wrong_joints_are_refused_and_counted(udp_robot):
    port, process = udp_robot
    hello = pack(Packet(PacketType.HELLO, 2, 1, 0, 0, 0))
    reject = _exchange(port, bytes(range(40)))
    assert reject.kind == PacketType.REJECT and "CRC mismatch" in reject.values[0]
    reject = _exchange(port, b"xy")
    assert "too short" in reject.values[0]
    reject = _exchange(port, _with_version(hello, VERSION + 1))
    assert reject.values[0] == f"protocol version {VERSION + 1} is not the robot's (version {VERSION})"
    refused = r"refused the session: the robot \(a par2\) has 2 joints, the packet is for"
    with pytest.raises(HardwareError, match=refused):
        UdpRobot(HardwareInfo(f"127.0.0.1:{port}", [DriveConfig()] * 3, PERIOD)).configure()
    with pytest.raises(HardwareError, match="runs at a period of 0.5 ms, the controller at 2 ms"):
        UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, 0.002)).configure()
    stats = process.stop()
    assert stats["refused"] == {"crc": 1, "short": 1, "version": 1, "joints": 1}
    assert stats["invalid"] == 4 and stats["rejected"] == 4


def test_a_second_controller_is_refused_while_the_first_is_active(udp_robot):
    port, process = udp_robot
    with ControllerProcess("udp", port, HOLD) as first:
        with pytest.raises(HardwareError, match="refused the session: another controller is connected"):
            UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD)).configure()
        first.proc.send_signal(signal.SIGINT)  # a clean exit: deactivate and BYE
        first.proc.communicate(timeout=10)
    with UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD)) as second:
        second.configure()
        second.activate()
    time.sleep(0.02)  # the robot reads the BYE at its next sync
    stats = process.stop()
    assert stats["refused"]["busy"] == 1 and stats["sessions"] == 2
    assert [e["event"] for e in stats["robot"]["events"]].count("bye") == 2
    assert stats["robot"]["watchdog_trips"] == 0


def test_injected_faults_match_the_client_counters(compiled):  # noqa: F811
    port = free_udp_port()
    faults = ["--drop", "0.03", "--duplicate", "0.03", "--reorder", "0.03", "--garbage", "0.03",
              "--delay-ms", "1", "--seed", "7", "--watchdog", "200"]
    with RobotProcess("--udp", str(port), *faults) as process:
        robot = UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD))
        try:
            robot.configure()
            record_session(robot, periods=3000, hold=True)
            client = robot.statistics()
        finally:
            robot.close()
        stats = process.stop()
    fb, cmd = stats["faults_injected"]["feedback"], stats["faults_injected"]["commands"]
    print(f"\ninjected on feedback {fb}\nclient {client}\ninjected on commands {cmd}\nrobot {stats}")
    assert min(fb["dropped"], fb["duplicated"], fb["reordered"], fb["garbage"]) > 30
    tail = 5  # packets in flight when the client stops reading
    assert abs(client["invalid"] - fb["garbage"]) <= tail
    assert abs(client["duplicates"] - fb["duplicated"]) <= tail
    assert abs(client["reordered"] - fb["reordered"]) <= tail
    lost = fb["dropped"] + fb["garbage"]
    assert lost - tail <= client["lost"] <= lost + stats["missed_syncs"] + tail
    assert fb["delayed"] == fb["packets"] - fb["dropped"]
    assert abs(stats["command_duplicates"] - cmd["duplicated"]) <= tail
    assert abs(stats["command_reordered"] - cmd["reordered"]) <= tail
    assert abs(stats["refused"].get("crc", 0) + stats["refused"].get("short", 0)
               + stats["refused"].get("magic", 0) - cmd["garbage"]) <= tail
    assert abs(stats["command_lost"] - (cmd["dropped"] + cmd["garbage"])) <= tail
    assert stats["robot"]["watchdog_trips"] == 0


def test_udp_robot_life_cycle(udp_robot):
    port, _ = udp_robot
    with UdpRobot(HardwareInfo(f"127.0.0.1:{port}", DRIVES, PERIOD)) as robot:
        with pytest.raises(HardwareError, match="read\\(\\) on the robot at udp://.*, which is unconfigured"):
            robot.read(None)
        robot.configure()
        robot.activate()
        robot.write(np.zeros(2))
        assert robot.lifecycle is Lifecycle.ACTIVE
    assert robot.lifecycle is Lifecycle.FINALIZED
    assert np.isfinite(robot.robot_time())
