"""EtherCAT backend: EtherCATRobot's real code over simulated CiA 402 drives at the process-data level."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from pkmctl.hardware.cia402 import (
    CSP,
    INT32_MAX,
    DriveStateError,
    SdoAbortError,
    State,
    permille_to_torque,
    torque_to_permille,
)
from pkmctl.hardware.drive import SimulatedDrive
from pkmctl.hardware.ethercat import (
    PYSOEM_MISSING,
    EtherCATRobot,
    PysoemBus,
    SimulatedBus,
    esm_label,
    parse_url,
)
from pkmctl.hardware.interface import (
    DriveConfig,
    Feedback,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    Lifecycle,
)
from pkmctl.hardware.pdo import ERROR_CODE, PdoEntry, PdoMapping

OE, SOD = State.OPERATION_ENABLED, State.SWITCH_ON_DISABLED
DRIVES = [DriveConfig(), DriveConfig(direction=-1),
          DriveConfig(gear_ratio=10.0, rated_torque=1.0, counts_per_rev=4096)]


def sim_drives(**kwargs) -> list[SimulatedDrive]:
    """Simulated drives matching DRIVES (rated torque and encoder resolution)."""
    specs = [(2500, 8192), (2500, 8192), (1000, 4096)]
    return [SimulatedDrive(rated_torque_mNm=r, counts_per_rev=c, max_torque_permille=5000, **kwargs)
            for r, c in specs]


def robot(sims=None, drives=DRIVES, bus_kwargs=None, **kwargs) -> tuple[EtherCATRobot, SimulatedBus]:
    sims = sim_drives() if sims is None else sims
    bus = SimulatedBus(sims, **(bus_kwargs or {}))
    kwargs.setdefault("state_timeout", 0.5)
    return EtherCATRobot(HardwareInfo("sim0", drives, 0.0005), bus=bus, **kwargs), bus


def cycle(r: EtherCATRobot, fb: Feedback, torque=None) -> bool:
    fresh = r.read(fb)
    r.write(np.zeros(r.n_joints) if torque is None else np.asarray(torque, dtype=float))
    return fresh


# ------------------------------------------------------------------------------------- URL, pysoem


def test_url():
    assert parse_url("ethercat://eth0") == "eth0"
    assert parse_url("ethercat://\\Device\\NPF_{1D12}") == "\\Device\\NPF_{1D12}"
    for bad in ("eth0", "ethercat://", "udp://eth0"):
        with pytest.raises(HardwareError):
            parse_url(bad)


def test_missing_pysoem_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pysoem", None)  # what Python does when the package is absent
    r = EtherCATRobot(HardwareInfo("eth0", DRIVES, 0.0005))
    with pytest.raises(HardwareError) as info:
        r.configure()
    assert str(info.value) == PYSOEM_MISSING
    assert r.lifecycle is Lifecycle.UNCONFIGURED


def test_real_pysoem_on_a_missing_interface():
    pytest.importorskip("pysoem")
    r = EtherCATRobot(HardwareInfo("pkmctl-no-such-if0", DRIVES, 0.0005))
    with pytest.raises(HardwareError, match="cannot open the network interface 'pkmctl-no-such-if0'"):
        r.configure()
    r.close()
    r.close()
    assert isinstance(r._bus, PysoemBus)


def test_esm_labels():
    assert esm_label(8) == "OP" and esm_label(0x14) == "SAFE-OP+ERROR" and esm_label(2) == "PRE-OP"


# --------------------------------------------------------------------------------------- configure


def test_configure_writes_mapping_and_mode_and_reads_limits():
    tx = (*PdoMapping().tx, ERROR_CODE)
    mappings = [PdoMapping(), PdoMapping(tx=tx), PdoMapping()]
    r, bus = robot(mapping=mappings, max_permille=[3000, 8000, 5000])
    assert isinstance(r, HardwareInterface)
    r.configure()
    assert r.lifecycle is Lifecycle.INACTIVE
    for sim, m in zip(bus.drives, mappings, strict=True):
        assert sim.mapping.mapping_values() == m.mapping_values()  # set by SDO, as on a drive
        assert sim.mode_display == 10
    assert r.torque_limit == [3000, 5000, 5000]  # the smaller of max_permille and 0x6072
    assert r.statistics()["expected_wkc"] == 9
    r.close()
    assert not bus.is_open


def test_configure_checks_the_slave_count():
    r, bus = robot(sims=sim_drives()[:2])
    with pytest.raises(HardwareError, match="2 EtherCAT slaves on sim0, the robot has 3 drives"):
        r.configure()
    assert r.lifecycle is Lifecycle.UNCONFIGURED and not bus.is_open


def test_configure_checks_the_rated_torque():
    sims = sim_drives()
    sims[1] = SimulatedDrive(rated_torque_mNm=2600)
    r, _ = robot(sims=sims)
    with pytest.raises(HardwareError, match=r"drive 1: motor rated torque \(0x6076\) is 2.600 N·m"):
        r.configure()


def test_configure_checks_the_encoder_resolution():
    sims = sim_drives()
    sims[2] = SimulatedDrive(rated_torque_mNm=1000, counts_per_rev=8192)
    r, _ = robot(sims=sims)
    with pytest.raises(HardwareError, match=r"drive 2: position encoder resolution \(0x608F\) is 8192/1"):
        r.configure()


def test_configure_reports_a_refused_mapping():
    velocity = PdoEntry(0x60FF, 0, "i", "target velocity")  # the simulated drive cannot map it
    mapping = PdoMapping(rx=(*PdoMapping().rx, velocity))
    r, _ = robot(mapping=mapping)
    with pytest.raises(SdoAbortError) as info:
        r.configure()
    assert (info.value.slave, info.value.index, info.value.abort_code) == (0, 0x1600, 0x06040041)
    assert "drive 0: SDO 0x1600:00 aborted with 0x06040041 (object cannot be mapped to the PDO)" \
        in str(info.value)


def test_mapping_must_hold_the_objects_the_robot_uses():
    with pytest.raises(ValueError, match="0x6071"):
        EtherCATRobot(HardwareInfo("x", DRIVES, 0.0005), mapping=PdoMapping(rx=PdoMapping().rx[:1]),
                      bus=SimulatedBus([]))


def test_read_while_configured():
    sims = sim_drives()
    sims[0].motor_counts = 1234
    r, _ = robot(sims=sims, bus_kwargs={"latency": 0})
    r.configure()
    fb = Feedback(3)
    assert r.read(fb) and fb.counts[0] == 1234 and fb.counter == 2
    assert list(fb.statusword) == [s.statusword for s in sims]
    with pytest.raises(HardwareError, match="activate"):
        r.write(np.zeros(3))


# -------------------------------------------------------------------------------------- life cycle


def test_life_cycle():
    r, bus = robot()
    r.configure()
    r.activate()
    assert r.lifecycle is Lifecycle.ACTIVE and r.states == [OE] * 3
    assert all(s.history == [0, 1, 2, 3, 4] for s in bus.drives)
    fb = Feedback(3)
    torque = [30.0, 30.0, -2.0]
    counters = []
    for _ in range(6):
        assert cycle(r, fb, torque)
        counters.append(fb.counter)
    assert counters == sorted(set(counters))  # one new sample per cycle
    want = [torque_to_permille(t, d, 5000) for t, d in zip(torque, DRIVES, strict=True)]
    assert want == [571, -571, -200]
    assert [s.applied_torque for s in bus.drives] == want
    actual = [permille_to_torque(p, d) for p, d in zip(want, DRIVES, strict=True)]
    assert r.torque_actual == pytest.approx(actual)
    assert np.all(fb.statusword & 0x6F == 0x27)
    assert fb.timestamp_ns == fb.counter * 500_000 + 250_000  # the simulated DC time: frames × period + phase
    r.deactivate()
    assert r.lifecycle is Lifecycle.INACTIVE and r.states == [SOD] * 3
    assert all(s.history[-1] == 9 for s in bus.drives) and all(s.applied_torque == 0 for s in bus.drives)
    stats = r.statistics()
    assert stats["frames_stale"] == 0 and stats["frames_fresh"] == stats["cycles"]
    assert stats["distributed_clocks"]
    assert stats["dc_phase_ns"] == -250_000  # half a period after SYNC0, in [−period/2, period/2)
    r.activate()  # again, from switch on disabled
    assert r.states == [OE] * 3
    r.close()
    r.close()
    assert r.lifecycle is Lifecycle.FINALIZED and all(s.state is SOD for s in bus.drives)
    with pytest.raises(HardwareError):
        r.read(fb)


def test_saturation_is_counted():
    r, bus = robot()
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb, [500.0, -500.0, 0.0])  # 9524 ‰ on drives 0 and 1, limit 5000
    cycle(r, fb, [500.0, -500.0, 0.0])
    assert [s.applied_torque for s in bus.drives] == [5000, 5000, 0]  # drive 1 is reversed
    assert r.statistics()["saturated"] == 4
    with pytest.raises(HardwareError, match="non-finite"):
        r.write(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError):
        r.write(np.zeros(2))
    r.close()


def test_counts_unwrap_across_the_int32_limit():
    sims = sim_drives()
    start = [INT32_MAX - 1000, -(2**31) + 1000, 0]
    for s, c in zip(sims, start, strict=True):
        s.motor_counts = c
    r, _ = robot(sims=sims)
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    true = list(start)
    for _ in range(12):  # 12 × 2^29: three wraps each way
        true = [true[0] + 2**29, true[1] - 2**29, true[2] + 7]
        for s, c in zip(sims, true, strict=True):
            s.motor_counts = c
        cycle(r, fb)
    cycle(r, fb)
    cycle(r, fb)  # the frames' latency
    assert list(fb.counts) == true
    assert fb.counts.dtype == np.int64 and fb.counts[0] > 2**32
    r.close()


# ----------------------------------------------------------------------------------- stale samples


def test_lost_frames_and_missing_slaves_are_stale():
    r, bus = robot()
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    cycle(r, fb)
    before = (fb.counter, fb.timestamp_ns, fb.counts.copy())
    bus.image.lose_frames(2)
    r.write(np.zeros(3))  # replaces the frame in flight: that one is counted unread
    assert not cycle(r, fb) and not cycle(r, fb)
    assert (fb.counter, fb.timestamp_ns) == before[:2] and np.array_equal(fb.counts, before[2])
    assert cycle(r, fb)
    bus.image.miss(1)
    r.read(fb)
    r.write(np.zeros(3))
    assert not r.read(fb) and not fb.fresh
    assert r.statistics()["last_wkc"] == 6  # one slave of three did not process it
    r.write(np.zeros(3))
    assert r.read(fb)
    stats = r.statistics()
    figures = (stats["lost_frames"], stats["wkc_errors"], stats["frames_stale"], stats["unread_frames"])
    assert figures == (2, 1, 3, 1)
    assert r.read(fb) is False and r.statistics()["reads_without_frame"] == 1
    r.close()


def test_a_frame_lost_while_the_receive_was_off_the_cpu_is_counted_descheduled(monkeypatch):
    """A loss in a receive this thread spent off the CPU (here asleep 2 ms: as preempted) is told
    apart from one where it polled all along: the host was busy, not the network."""
    r, bus = robot()
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    receive = bus.image.receive

    def asleep() -> int:
        time.sleep(0.002)
        return receive()

    bus.image.lose_frames(2)
    assert cycle(r, fb)  # the frame in flight, sent before
    assert not cycle(r, fb)
    monkeypatch.setattr(bus.image, "receive", asleep)
    assert not cycle(r, fb)
    stats = r.statistics()
    # the first, instant, receive can have been preempted too (a busy host): at least the asleep one
    assert stats["lost_frames"] == 2 and 1 <= stats["lost_frames_descheduled"] <= 2
    assert cycle(r, fb) and r.statistics()["lost_frames_descheduled"] == stats["lost_frames_descheduled"]
    r.close()


def test_a_frame_that_passed_the_drives_just_after_a_sync0_is_stale_and_counted_ambiguous():
    """Sent late, it may carry the inputs of the SYNC0 before the one its DC time is after: read as
    fresh, its sample would be one period older than its counter says, and a speed from it twice
    the true one. A frame at the guard's end is fresh again."""
    r, bus = robot(input_guard_ns=40_000)
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    assert cycle(r, fb)
    before = fb.counter
    bus.image.phase_ns = 39_999
    assert not cycle(r, fb) and fb.counter == before
    bus.image.phase_ns = 40_000
    assert cycle(r, fb) and fb.counter == before + 2
    stats = r.statistics()
    assert stats["ambiguous_samples"] == 1 and stats["frames_stale"] == 1
    r.close()
    with pytest.raises(ValueError, match="input_guard_ns"):
        robot(input_guard_ns=250_000)


def test_the_default_guard_is_a_tenth_of_a_short_period():
    """At 10 kHz (100 µs) the default guard is 10 µs, not the 50 µs of half of such a period."""
    bus = SimulatedBus(sim_drives())
    r = EtherCATRobot(HardwareInfo("sim0", DRIVES, 0.0001), bus=bus, state_timeout=0.5)
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    bus.image.phase_ns = 9_999
    assert not cycle(r, fb)
    bus.image.phase_ns = 10_000
    assert cycle(r, fb) and r.statistics()["ambiguous_samples"] == 1
    r.close()


def test_host_timestamps_without_dc():
    r, _ = robot(bus_kwargs={"dc": False})
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    t0 = fb.timestamp_ns
    cycle(r, fb)
    assert fb.timestamp_ns > t0 and not r.statistics()["distributed_clocks"]
    assert r.statistics()["dc_phase_ns"] is None
    r.close()


# ------------------------------------------------------------------------------------------ faults


def test_fault_in_operation_raises_with_drive_state_and_code():
    mappings = [PdoMapping(), PdoMapping(), PdoMapping(tx=(*PdoMapping().tx, ERROR_CODE))]
    r, bus = robot(mapping=mappings)
    r.configure()
    r.activate()
    fb = Feedback(3)
    cycle(r, fb)
    bus.drives[2].inject_fault(0x2310)
    with pytest.raises(DriveStateError) as info:
        for _ in range(5):
            cycle(r, fb)
    err = info.value
    assert (err.drive, err.state, err.error_code) == (2, State.FAULT_REACTION_ACTIVE, 0x2310)
    assert "drive 2 left operation enabled: drive 2 is fault reaction active, error code 0x2310" in str(err)
    assert fb.fresh and fb.statusword[2] & 0x4F == 0x0F  # the sample was delivered before the raise
    r.deactivate()  # torque off and the fault reset: every drive switch on disabled
    assert [s.state for s in bus.drives] == [SOD] * 3 and bus.drives[2].history[-3:] == [13, 14, 15]
    r.close()


def test_fault_code_read_by_sdo_when_not_mapped():
    r, bus = robot()
    r.configure()
    r.activate()
    fb = Feedback(3)
    bus.drives[0].inject_fault(0x7305)
    with pytest.raises(DriveStateError) as info:
        for _ in range(5):
            cycle(r, fb)
    assert info.value.drive == 0 and info.value.error_code == 0x7305
    r.close()


def test_a_fault_whose_code_cannot_be_read_says_why_and_is_counted(monkeypatch):
    r, bus = robot()
    r.configure()
    r.activate()
    fb = Feedback(3)

    def no_answer(slave, index, subindex):
        raise HardwareError(f"drive {slave}: SDO 0x{index:04X}:{subindex:02X} failed: WkcError(wkc=0)")

    monkeypatch.setattr(bus, "sdo_read", no_answer)
    bus.drives[0].inject_fault(0x7305)
    with pytest.raises(DriveStateError) as info:
        for _ in range(5):
            cycle(r, fb)
    assert info.value.drive == 0 and info.value.error_code is None
    assert "its error code (0x603F) unread: drive 0: SDO 0x603F:00 failed: WkcError" in str(info.value)
    assert r.statistics()["error_code_reads_failed"] >= 1
    monkeypatch.undo()
    r.close()


def test_activate_resets_a_fault_present_at_start():
    sims = sim_drives()
    r, _ = robot(sims=sims)
    r.configure()
    sims[1].inject_fault(0x3130)
    r.activate()
    assert r.states == [OE] * 3 and sims[1].history[-6:] == [13, 14, 15, 2, 3, 4]
    r.close()


def test_activate_times_out_on_a_latched_fault():
    sims = sim_drives()
    r, _ = robot(sims=sims, state_timeout=0.05)
    r.configure()
    sims[0].inject_fault(0x4310, latched=True)
    with pytest.raises(DriveStateError) as info:
        r.activate()
    err = info.value
    assert (err.drive, err.state, err.error_code) == (0, State.FAULT, 0x4310)
    assert "drives not operation enabled after 0.05 s: drive 0 is fault, error code 0x4310" in str(err)
    assert r.lifecycle is Lifecycle.INACTIVE
    assert [s.state for s in sims[1:]] == [SOD, SOD]  # the others disabled again
    sims[0].clear_fault()
    r.activate()
    assert r.lifecycle is Lifecycle.ACTIVE
    r.close()


def test_fault_during_activation_raises():
    sims = sim_drives()
    sims[2].fault_when(4, error_code=0x2220)  # the power stage faults when enabled
    r, _ = robot(sims=sims)
    r.configure()
    with pytest.raises(DriveStateError) as info:
        r.activate()
    assert info.value.drive == 2 and info.value.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert "faulted while being brought to operation enabled" in str(info.value)
    assert [s.state for s in sims] == [SOD] * 3  # the fault reset and every drive disabled
    r.close()


def test_a_drive_without_cst_is_not_enabled():
    sims = sim_drives()
    sims[1] = SimulatedDrive(modes=(CSP,))
    r, _ = robot(sims=sims, drives=[DRIVES[0], DRIVES[0], DRIVES[2]], state_timeout=0.05)
    r.configure()  # 0x6060 = 10 refused by SDO: tolerated, the RxPDO carries it
    assert r.statistics()["mode_sdo_refused"] == 1
    with pytest.raises(DriveStateError, match=r"drive 1 is switched on, mode of operation display 0 \(not"):
        r.activate()
    assert 4 not in sims[1].history and sims[1].state is SOD  # prepared, never enabled, then disabled
    r.close()


def test_phases_are_enforced():
    r, _ = robot()
    with pytest.raises(HardwareError, match="configure"):
        r.activate()
    r.configure()
    with pytest.raises(HardwareError):
        r.configure()
    r.deactivate()  # not active: nothing to do
    r.close()


def test_a_quick_stop_tells_the_drives_to_brake_by_themselves_then_disable():
    """Category 0: the stop options are written at configure (0x605A = 2, 0x605C = 1), then every cycle
    carries the quick-stop controlword with zero torque; the drives leave *operation enabled* through
    *quick stop active* to *switch on disabled* without the reads raising."""
    from pkmctl.hardware.cia402 import Index

    sims = sim_drives(quick_stop_cycles=4)
    r, _ = robot(sims)
    r.configure()
    assert all(s.sdo_read(Index.QUICK_STOP_OPTION_CODE, 0) == (2).to_bytes(2, "little") for s in sims)
    r.activate()
    fb = Feedback(r.n_joints)
    for _ in range(5):
        cycle(r, fb, [1.0, -1.0, 0.5])
    r.quick_stop()
    seen = set()
    for _ in range(12):
        cycle(r, fb)
        seen |= {s for s in r.states}
    assert State.QUICK_STOP_ACTIVE in seen and all(s is SOD for s in r.states)
    assert all(s.applied_torque == 0 for s in sims)
    r.deactivate()
    r.close()
