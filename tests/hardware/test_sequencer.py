"""The master's side of CiA 402, written once: the Sequencer steers drives through the drive's state
machine (VirtualDrive runs the transition table), resets a fault present at the start, refuses a new
one, holds a drive that is not ready at switched on and names each late drive on a timeout."""

from __future__ import annotations

import pytest

from pkmctl.hardware.cia402 import DriveStateError, State
from pkmctl.hardware.drive import VirtualDrive
from pkmctl.hardware.sequencer import Sequencer

OE, SO, SOD, F = State.OPERATION_ENABLED, State.SWITCHED_ON, State.SWITCH_ON_DISABLED, State.FAULT


def steer(drives, sequencer, ready=None, periods=10) -> list[list[int]]:
    """Run the sequence one period at a time; the controlwords sent, until it is done."""
    sent = []
    for _ in range(periods):
        states = [d.state for d in drives]
        if not sequencer.late(states, ready):
            return sent
        sequencer.check_faults(states)
        words = sequencer.controlwords(states, ready)
        sent.append(words)
        for d, cw in zip(drives, words, strict=True):
            d.command(cw)
    raise AssertionError(f"not done after {periods} periods: {[d.state for d in drives]}")


def describe(drives):
    return lambda i: f"drive {i} is {drives[i].state.label}"


def test_enable_is_shutdown_switch_on_enable_operation_and_a_fault_at_the_start_is_reset_first():
    drives = [VirtualDrive(), VirtualDrive(F)]
    sent = steer(drives, Sequencer(2, OE, "the robot", describe(drives)))
    assert [words[0] for words in sent] == [0x06, 0x07, 0x0F, 0x0F]  # then held
    assert [words[1] for words in sent] == [0x80, 0x06, 0x07, 0x0F]  # fault reset on a rising edge first
    assert all(d.state is OE for d in drives)
    disable = Sequencer(2, SOD, "the robot", describe(drives), previous=sent[-1])
    assert steer(drives, disable) == [[0x00, 0x00]] and all(d.state is SOD for d in drives)


def test_a_fault_after_the_drive_obeyed_is_refused_with_its_drive_state_and_code():
    drives = [VirtualDrive(), VirtualDrive()]
    sequencer = Sequencer(2, OE, "the robot at x", describe(drives), lambda i: 0x2310)
    for d, cw in zip(drives, sequencer.controlwords([d.state for d in drives]), strict=True):
        d.command(cw)
    sequencer.check_faults([d.state for d in drives])  # both obey: from now on a fault is new
    drives[1].fault(0x2310)
    with pytest.raises(DriveStateError) as info:
        sequencer.check_faults([d.state for d in drives])
    err = info.value
    assert (err.drive, err.state, err.error_code) == (1, F, 0x2310)
    assert str(err) == ("the robot at x: drive 1 faulted while being brought to operation enabled: "
                        "drive 1 is fault")


def test_a_drive_not_ready_waits_switched_on_and_the_timeout_names_it():
    drives = [VirtualDrive(), VirtualDrive()]
    sequencer = Sequencer(2, OE, "the robot", describe(drives))
    for _ in range(6):
        words = sequencer.controlwords([d.state for d in drives], [True, False])
        for d, cw in zip(drives, words, strict=True):
            d.command(cw)
    states = [d.state for d in drives]
    assert states == [OE, SO] and sequencer.late(states, [True, False]) == [1]
    assert sequencer.late(states, [True, True]) == [1] and sequencer.late([OE, OE], [True, False]) == [1]
    err = sequencer.timeout_error(states, 0.5, [True, False])
    assert str(err) == "the robot: drives not operation enabled after 0.5 s: drive 1 is switched on"
    assert (err.drive, err.state) == (1, SO)
    with pytest.raises(ValueError, match="cannot steer a drive to fault"):
        Sequencer(1, F, "the robot", describe(drives))
