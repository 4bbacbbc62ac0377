"""The one life cycle of every backend (HardwareInterface): each call checked once against the state,
a callback's error routed to on_error, the reads and writes counted in one place, the capabilities
declared by each backend and used by the session. Run on the real EtherCAT backend over simulated
drives (no process, no socket) and on the local robot."""

from __future__ import annotations

import numpy as np
import pytest

from pkmctl import load_scenario
from pkmctl.hardware.cia402 import DriveStateError, State
from pkmctl.hardware.drive import SimulatedDrive
from pkmctl.hardware.ethercat import EtherCATRobot, SimulatedBus
from pkmctl.hardware.interface import (
    TRANSITIONS,
    Capabilities,
    DriveConfig,
    Feedback,
    HardwareError,
    HardwareInfo,
    Lifecycle,
)
from pkmctl.hardware.local import LocalRobot
from pkmctl.hardware.mujoco import MujocoRobot
from pkmctl.hardware.shm import ShmRobot
from pkmctl.hardware.udp import UdpRobot

DRIVES = (DriveConfig(), DriveConfig())
CALLS = ("configure", "activate", "read", "write", "deactivate")


class Recording(EtherCATRobot):
    """The EtherCAT backend, recording what reaches its on_error."""

    def __init__(self, sims):
        super().__init__(HardwareInfo("sim0", DRIVES, 0.0005), bus=SimulatedBus(sims), state_timeout=0.05)
        self.errors: list[tuple[str, type]] = []

    def on_error(self, call, error):
        self.errors.append((call, type(error)))
        super().on_error(call, error)


def robot_in(state: Lifecycle) -> Recording:
    r = Recording([SimulatedDrive(), SimulatedDrive()])
    steps = {Lifecycle.UNCONFIGURED: (), Lifecycle.INACTIVE: (r.configure,),
             Lifecycle.ACTIVE: (r.configure, r.activate), Lifecycle.FINALIZED: (r.configure, r.close)}[state]
    for step in steps:
        step()
    assert r.lifecycle is state
    return r


def call(r: Recording, name: str):
    if name == "read":
        return r.read(Feedback(2))
    if name == "write":
        return r.write(np.zeros(2))
    return getattr(r, name)()


@pytest.mark.parametrize("state", list(Lifecycle))
@pytest.mark.parametrize("name", CALLS)
def test_every_call_the_state_does_not_allow_is_refused_naming_the_call_and_the_state(state, name):
    r = robot_in(state)
    allowed = state in TRANSITIONS[name][0] or (name == "deactivate" and state is Lifecycle.INACTIVE)
    if allowed:
        call(r, name)
        return
    with pytest.raises(HardwareError) as info:
        call(r, name)
    assert str(info.value).startswith(f"{name}() on the robot at ethercat://sim0, which is {state.value}")
    assert r.lifecycle is state and r.errors == []  # refused before any callback ran
    r.close()


def test_the_transitions_lead_where_ros2_control_says_and_close_is_safe_twice():
    r = robot_in(Lifecycle.UNCONFIGURED)
    path = []
    for step in (r.configure, r.activate, r.deactivate, r.activate, r.close, r.close):
        step()
        path.append(r.lifecycle)
    i, a, f = Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.FINALIZED
    assert path == [i, a, i, a, f, f]
    assert [s.state for s in r._bus.drives] == [State.SWITCH_ON_DISABLED] * 2  # closing disabled them


def test_a_drive_fault_reaches_on_error_once_per_call_and_leaves_the_state_as_it_was():
    sims = [SimulatedDrive(), SimulatedDrive()]
    r = Recording(sims)
    r.configure()
    sims[1].inject_fault(0x4310, latched=True)
    with pytest.raises(DriveStateError, match="drive 1 is fault"):
        r.activate()
    assert r.errors == [("activate", DriveStateError)] and r.lifecycle is Lifecycle.INACTIVE
    assert sims[0].state is State.SWITCH_ON_DISABLED  # on_error brought the other drive back
    sims[1].clear_fault()
    r.activate()
    fb = Feedback(2)
    for _ in range(3):
        r.read(fb)
        r.write(np.zeros(2))
    sims[0].inject_fault(0x2310)
    reads = 3
    with pytest.raises(DriveStateError, match="drive 0 left operation enabled"):
        for _ in range(5):  # the frame in flight brings a sample latched before the fault
            reads += 1
            r.read(fb)
            r.write(np.zeros(2))
    assert r.errors[1:] == [("read", DriveStateError)] and r.lifecycle is Lifecycle.ACTIVE
    stats = r.statistics()
    assert stats["errors"] == 2 and stats["reads"] == reads and r.last_error.startswith("read: ")
    r.close()


def test_reads_and_writes_are_counted_once_in_the_base():
    r = robot_in(Lifecycle.ACTIVE)
    fb = Feedback(2)
    r._bus.image.lose_frames(2)
    for _ in range(10):
        r.read(fb)
        r.write(np.zeros(2))
    stats = r.statistics()
    assert (stats["reads"], stats["writes"]) == (10, 10)
    assert stats["fresh"] + stats["stale"] == 10 and stats["stale"] == 2 == stats["lost_frames"]
    r.close()


def test_every_backend_declares_its_capabilities():
    assert LocalRobot.capabilities == Capabilities(paced=False, robot_time=False, true_state=True)
    assert MujocoRobot.capabilities == Capabilities(paced=False, robot_time=False, true_state=True)
    for backend in (ShmRobot, UdpRobot, EtherCATRobot):  # their robots keep the time
        assert backend.capabilities == Capabilities(paced=True, robot_time=True, true_state=False)


def test_hardware_info_of_a_scenario_is_what_every_backend_is_built_from():
    sc = load_scenario("table4_dm")
    info = HardwareInfo.of(sc, "pkm-0", rated_torque=1.5)
    assert info.address == "pkm-0" and info.period == sc.simulation.Ts and info.scenario is sc
    assert info.drives == (DriveConfig(sc.sensor.counts_per_rev, sc.robot.gear_ratio, rated_torque=1.5),) * 2
    assert info.identity["kind"] == sc.robot.kind
    shm = ShmRobot(info)
    assert (shm.name, shm.n_joints, shm.period, shm.identity) == ("pkm-0", 2, info.period, info.identity)
    udp = UdpRobot(HardwareInfo("127.0.0.1:7001", DRIVES, 0.001))
    assert (udp.host, udp.port, udp.n_joints) == ("127.0.0.1", 7001, 2)
    with pytest.raises(HardwareError, match="simulates a scenario"):
        LocalRobot(HardwareInfo("local", DRIVES, 0.001))
