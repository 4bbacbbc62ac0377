"""The real pysoem master (SOEM) against the virtual drives of the simulated robot, over a veth pair in a
network namespace: the scan, the EtherCAT states, SDO, the PDO mapping, the CiA 402 state machine,
and pkmctl's EtherCAT backend end to end with its wire captured and checked.

The drives are the command a user runs (``python -m pkmctl.hardware.robot_sim table4_dm --ethercat
vB``); this process is the master, inside the namespace. Their robot watchdog is widened: a test
loop in Python does not keep 2 kHz (the watchdog is the runtime tests' to exercise)."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time

import pytest

from pkmctl.clock import Pacer, realtime_privileges, restore_scheduling, scheduling
from pkmctl.hardware.cia402 import DriveStateError, State
from pkmctl.hardware.ethercat import EtherCATRobot, PysoemBus
from pkmctl.hardware.ethercat_slave import capture
from pkmctl.hardware.ethercat_slave.frames import datagrams, ecat_payload
from pkmctl.hardware.ethercat_slave.port import PRODUCT_CODE, REVISION, VENDOR_ID, drive_name
from pkmctl.hardware.interface import DriveConfig, Feedback, HardwareInfo
from pkmctl.hardware.pdo import PdoMapping
from tests.hardware.ethercat_slave.conftest import MASTER_CPU, PRIORITY, SlaveProcess, own_link
from tests.hardware.test_robot_sim import HOLD, hold_torque

pysoem = pytest.importorskip("pysoem")

DRIVES = [DriveConfig(8192, 21.0)] * 2
PERIOD = 0.0005
WIDE_WATCHDOG = ("--watchdog", "1000000")


@pytest.fixture(scope="module")
def drives(link, compiled):  # noqa: F811
    with SlaveProcess(link, *WIDE_WATCHDOG) as slave:
        yield slave


class Master:
    """A pysoem master on the link's ``vA``, this thread inside the namespace, closed on exit."""

    def __init__(self, link):
        self.link = link

    def __enter__(self):
        self._ns = self.link.entered()
        self._ns.__enter__()
        self.m = pysoem.Master()
        self.m.open(self.link.master)
        return self.m

    def __exit__(self, *exc):
        try:
            self.m.state = pysoem.INIT_STATE
            self.m.write_state()
            self.m.close()
        finally:
            self._ns.__exit__(*exc)


def cycle(m, n: int = 1) -> int:
    wkc = 0
    for _ in range(n):
        m.send_processdata()
        wkc = m.receive_processdata(2000)
        time.sleep(PERIOD)
    return wkc


def operational(m, cycle_ns: int = 500_000) -> None:
    assert m.config_init() == 2
    assert m.config_dc()
    for s in m.slaves:
        s.dc_sync(True, cycle_ns)
    m.config_map()
    assert m.state_check(pysoem.SAFEOP_STATE, 500_000) == pysoem.SAFEOP_STATE
    cycle(m)
    m.state = pysoem.OP_STATE
    m.write_state()
    for _ in range(200):
        cycle(m)
        if m.state_check(pysoem.OP_STATE, 1000) == pysoem.OP_STATE:
            return
    raise AssertionError("not OP")


def test_a_scan_finds_every_drive_with_its_identity_and_its_own_name(link, drives):
    """SOEM gives a slave whose vendor, product and revision an earlier one has that one's SII data,
    name included; the backend reads each drive's own name from its EEPROM."""
    from pkmctl.hardware.pysoem_bus import _own_names

    with Master(link) as m:
        assert m.config_init() == 2
        assert [(s.man, s.id, s.rev) for s in m.slaves] == [(VENDOR_ID, PRODUCT_CODE, REVISION)] * 2
        assert [s.name for s in m.slaves] == [drive_name("par2", 0)] * 2
        assert _own_names(m.slaves) == [drive_name("par2", 0), drive_name("par2", 1)]
        assert [struct.unpack("<I", s.eeprom_read(0x0E))[0] for s in m.slaves] == [1, 2]  # serials
        assert m.state_check(pysoem.PREOP_STATE, 500_000) == pysoem.PREOP_STATE


def test_the_states_up_to_op_a_refused_one_and_the_watchdog(link, drives):
    with Master(link) as m:
        assert m.config_init() == 2
        first = m.slaves[0]
        first.state = pysoem.OP_STATE  # PRE-OP → OP skips SAFE-OP: refused
        first.write_state()
        m.read_state()
        assert first.state == pysoem.PREOP_STATE | pysoem.STATE_ERROR and first.al_status == 0x0011
        first.state = pysoem.PREOP_STATE | pysoem.STATE_ACK
        first.write_state()
        assert m.config_dc()
        first.dc_sync(True, 1_000_000)  # the drives run at the robot's 500 µs only
        m.slaves[1].dc_sync(True, 500_000)
        m.config_map()
        m.state_check(pysoem.SAFEOP_STATE, 200_000)
        m.read_state()
        assert (first.state, first.al_status) == (pysoem.PREOP_STATE | pysoem.STATE_ERROR, 0x0035)
        assert m.slaves[1].state == pysoem.SAFEOP_STATE
        operational(m)  # from the start, at the right cycle
        assert m.expected_wkc == 6 and cycle(m) == 6
        time.sleep(0.15)  # no outputs for longer than the SM watchdog (100 ms)
        m.read_state()
        assert [(s.state, s.al_status) for s in m.slaves] == [(pysoem.SAFEOP_STATE | pysoem.STATE_ERROR,
                                                               0x001B)] * 2
        assert cycle(m) == 2  # the outputs stopped: each drive's inputs only


def test_sdo_transfers_and_aborts(link, drives):
    with Master(link) as m:
        assert m.config_init() == 2
        s = m.slaves[1]
        assert struct.unpack("<I", s.sdo_read(0x1018, 4))[0] == 2  # expedited
        assert s.sdo_read(0x1008, 0).decode() == drive_name("par2", 1)  # normal
        about = s.sdo_read(0x2000, 0)  # segmented (longer than a mailbox)
        assert len(about) > 112 and json.loads(about)["robot"]["kind"] == "par2"
        data = bytes((11 * k) & 0xFF for k in range(512))
        s.sdo_write(0x2001, 0, data)  # segmented download
        assert s.sdo_read(0x2001, 0, 600) == data
        assert s.sdo_read(0x1C00, 0, ca=True) == bytes([4, 0, 1, 2, 3, 4])  # complete access
        assert struct.unpack("<I", s.sdo_read(0x6076, 0))[0] == 2500
        for call, code in ((lambda: s.sdo_read(0x7777, 0), 0x06020000),
                           (lambda: s.sdo_write(0x6041, 0, b"\0\0"), 0x06010002),
                           (lambda: s.sdo_write(0x6040, 0, b"\0\0\0\0"), 0x06070010),
                           (lambda: s.sdo_write(0x6060, 0, b"\x08"), 0x06090030)):  # CSP: not this drive's
            with pytest.raises(pysoem.SdoError) as err:
                call()
            assert err.value.abort_code == code


def _run(robot: EtherCATRobot, periods: int) -> int:
    """``periods`` cycles paced at SYNC0 + half a period, on past the periods a stall of this process
    missed (as the runtime does), holding the robot where its first sample found it (the Par2 falls
    under gravity with no torque: its plant leaves the workspace after about 0.6 s); the fresh
    samples."""
    fb = Feedback(robot.n_joints)
    t0, period = robot.robot_time(), round(PERIOD * 1e9)
    pacer = Pacer(period, t0 + ((time.monotonic_ns() - t0) // period + 1) * period + period // 2)
    fresh, k, torque, start = 0, 0, HOLD.copy(), None
    for _ in range(periods):
        k += 1 + pacer.wait(k) // period
        if robot.read(fb):
            fresh += 1
            if start is None:
                start, previous, counter = fb.counts.copy(), fb.counts.copy(), fb.counter
            torque = hold_torque(fb.counts, start, previous, fb.counter - counter)
            previous, counter = fb.counts.copy(), fb.counter
        robot.write(torque)
    return fresh


def _as_master(loop, *args):
    """``loop(*args)`` with this thread at ``SCHED_FIFO`` on the master's CPU, as ``pkmctl rt`` runs its
    master beside the drives on theirs (where the system grants it), then back as it was: at nice −10
    the other test worker's processes still stretched this loop's median period to 913 µs (a CI run),
    which the wire's check refuses."""
    saved = scheduling()
    realtime_privileges(int(PRIORITY), None if MASTER_CPU is None else int(MASTER_CPU), lock_memory=False)
    try:
        return loop(*args)
    finally:
        restore_scheduling(saved)


def test_the_backend_end_to_end_its_wire_captured_and_checked(link, drives, tmp_path):
    """``EtherCATRobot`` through pysoem: configure (the mapping read back), activate, 1000 cycles,
    deactivate; the capture of it all passes the check of what the backend sends."""
    pcap = tmp_path / "backend.pcap"
    recorder = subprocess.Popen(link.command(sys.executable, "-m", "pkmctl.hardware.ethercat_slave.capture",
                                             "record", link.master, str(pcap)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert recorder.stdout.readline().strip() == "recording"
        with link.entered():
            bus = PysoemBus(link.master)
            robot = EtherCATRobot(HardwareInfo(link.master, DRIVES, PERIOD), bus=bus)
            robot.configure()
            try:
                default = PdoMapping()
                rx, tx = default.mapping_values()
                for i in range(2):
                    def entries(index, count, i=i):
                        return tuple(struct.unpack("<I", bus.sdo_read(i, index, k))[0]
                                     for k in range(1, count + 1))

                    assert entries(0x1600, 3) == rx and entries(0x1A00, 4) == tx
                    assert bus.sdo_read(i, 0x1C12, 0) == b"\x01" and bus.sdo_read(i, 0x1C32, 1) == b"\x02\x00"
                robot.activate()
                fresh = _as_master(_run, robot, 1000)
                robot.deactivate()
                stats = robot.statistics()
            finally:
                robot.close()
    finally:
        recorder.terminate()
        recorder.communicate(timeout=20)
    assert stats["bus"]["nonblocking_receive"] and stats["bus"]["sync_mode_refused"] == 0
    assert stats["drives"] == [drive_name("par2", 0), drive_name("par2", 1)]
    # no fault injected: a reply that comes back has every drive's working counter; a reply later than
    # the receive timeout (a busy machine) is a lost frame, counted, and so is the capture's
    assert stats["wkc_errors"] == 0
    stale = stats["lost_frames"] + stats["repeated_samples"] + stats["ambiguous_samples"]
    assert stats["frames_stale"] == stale
    assert stats["frames_fresh"] + stats["frames_stale"] == stats["cycles"] and fresh <= 1000
    frames = capture.read_capture(pcap)
    result = capture.check(frames)
    failed = [c for c in result["checks"] if not c["ok"]]
    assert not failed, json.dumps(result["checks"], indent=1)
    cyc = result["summary"]["cyclic"]
    assert cyc["frames"] >= 1000
    # the master lost every frame the wire shows unanswered, or answered after the next cycle's frame
    # had left (its receive had ended); it can have lost no frame answered within its receive timeout
    # (200 µs) but in a receive this thread was off the CPU in (a busy machine's: the backend counts
    # those by the thread's CPU time against the wall clock)
    slow = sum(ex.reply is not None and ex.t_reply_ns - ex.t_ns > 200_000
               for ex in capture.exchanges(frames) if ex.cyclic)
    descheduled = stats["lost_frames_descheduled"]
    assert cyc["lost"] + cyc["late"] <= stats["lost_frames"] <= cyc["lost"] + slow + descheduled, stats
    _the_check_fails_a_capture_the_backend_did_not_make(frames, tmp_path)


def _the_check_fails_a_capture_the_backend_did_not_make(frames, tmp_path) -> None:
    """The shipped command on the good capture, a tampered one (the SDO of the rated torque and the
    SYNC0 activation removed: a drive configured otherwise) and the comparison of the two."""
    good = tmp_path / "good.pcap"
    writer = capture.PcapWriter(good)
    for t, frame in frames:
        writer.write(frame, t)
    writer.close()
    assert capture.main(["check", str(good)]) == 0

    def tampered(frame: bytes) -> bool:
        items = datagrams(ecat_payload(frame) or b"")
        sdo_6076 = any(d.ado >= 0x1000 and b"\x76\x60\x00" in d.data[:16] for d in items)
        return sdo_6076 or any(d.ado == 0x0981 for d in items)

    kept = [(t, f) for t, f in frames if not tampered(f)]
    assert len(kept) < len(frames)
    bad = tmp_path / "bad.pcap"
    writer = capture.PcapWriter(bad)
    for t, frame in kept:
        writer.write(frame, t)
    writer.close()
    result = capture.check(capture.read_capture(bad))
    failed = {c["name"] for c in result["checks"] if not c["ok"]}
    assert {"configuration SDOs, drive 0", "distributed clocks"} <= failed
    assert capture.main(["check", str(bad)]) == 1
    assert capture.compare(frames, kept)["first_difference"] is not None
    assert capture.compare(frames, frames)["first_difference"] is None


def test_a_drive_fault_its_code_its_emergency_and_the_fault_reset(compiled):  # noqa: F811
    """The virtual drive of joint 1 faults (0x2310) 50 ms after it was enabled: the backend sees it
    leave operation enabled, reads its error code (0x603F, by SDO in OP) and takes the emergency it
    sent; deactivating resets the fault, and the drives can be enabled again. A link of its own: two
    slave processes on one wire would both answer every frame."""
    fault = ("--drive-fault-after", "0.05", "--drive-fault-code", "0x2310", "--fault-drive", "1")
    with own_link() as link, SlaveProcess(link, *WIDE_WATCHDOG, *fault), link.entered():
        bus = PysoemBus(link.master)
        robot = EtherCATRobot(HardwareInfo(link.master, DRIVES, PERIOD), bus=bus)
        robot.configure()
        try:
            robot.activate()
            assert robot.states == [State.OPERATION_ENABLED] * 2
            with pytest.raises(DriveStateError) as err:
                _run(robot, 4000)
            assert err.value.drive == 1 and err.value.error_code == 0x2310, (str(err.value), bus.report)
            assert err.value.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
            assert any(e["drive"] == 1 and e["error_code"] == 0x2310 for e in bus.emergencies)
            assert robot.fault_code == 0x2310
            robot.deactivate()  # a fault reset on the way to switch on disabled
            assert robot.states == [State.SWITCH_ON_DISABLED] * 2
            robot.activate()
            assert robot.states == [State.OPERATION_ENABLED] * 2 and _run(robot, 50) > 0
            robot.deactivate()
        finally:
            robot.close()
