"""``pkmctl rt`` over the virtual EtherCAT link, as docs/runtime.md runs it: the Table 4 DM run tracks
as simulated, and every fault the virtual drives inject ends in the reflex the docs name, with the stop,
the trip latched and the log saved up to it.

On the virtual drives a torque answering the sample latched at one SYNC0 acts from the SYNC0 two
periods later (the frame carrying the sample is read one period after it passed, :attr:`pkmctl.
hardware.ethercat.EtherCATRobot.command_delay`); the tracking is compared, period by period, with the
simulation of that delay (``plant.delay_samples = 2``). Timing effects are bounded as in
``tests/runtime/test_robot_process.py``: the comparison holds until the first period the processes
report late, stale or open, and a run that goes wrong the way a late machine makes it go wrong is
skipped only with the statistics that prove the machine overloaded."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pkmctl.hardware.cia402 import State, decode_state
from pkmctl.run import Run
from pkmctl.supervisor import SafetyConfig
from tests.hardware.ethercat_slave.conftest import MASTER_CPU, SlaveProcess, pinned
from tests.runtime.test_robot_process import (
    PROGRESS,
    _late_machine_failure,
    _overload,
    assert_tracks_as_simulated,
)

pytest.importorskip("pysoem")

ROBOT_WATCHDOG = "100"  # periods; the robot's watchdog is exercised by the runs that lose the link
FAULT_AFTER = "0.3"  # s after the first enable: mid-experiment (the robot starts at the reference's start)


def rt(link, out, *sets: str, timeout: float = 300, wait: bool = True):
    """``pkmctl rt table4_dm --robot ethercat://vA`` inside the namespace."""
    args = link.command(sys.executable, "-m", "pkmctl.cli", "rt", "table4_dm", "--robot",
                        f"ethercat://{link.master}", "--out", str(out), *pinned(MASTER_CPU), "--no-status",
                        "--force")
    for s in sets:
        args += ["--set", s]
    if not wait:
        return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


def _session(out) -> Run | None:
    path = out / "table4_dm_session.npz"
    return Run.load(path) if path.exists() else None


NOT_THE_END = (*PROGRESS, "pkmctl: enabling", "pkmctl: warning:")
"""The lines before the one a run ends with: its progress, and the warnings of a busy machine's
pre-flight (``--force`` runs on)."""


def _line(res) -> str:
    """The line the run ended with, checked to be the only other one."""
    lines = [ln for ln in res.stderr.strip().splitlines() if not ln.startswith(NOT_THE_END)]
    assert len(lines) == 1, res.stderr
    return lines[0]


def _skip_if_overloaded(res, session, robot, **kw) -> None:
    if res.returncode != 0 and _late_machine_failure(res, session):
        overload = _overload(session, robot, **kw)
        if overload:
            pytest.skip(f"machine overloaded: {overload}")


def _stopped_at_the_fault(session: Run) -> int:
    """The row of the trip, checked to be in the experiment, with every row before it logged."""
    mode = np.asarray(session["supervisor_mode"])
    k = int(np.argmax(mode > 0))
    assert mode[k] > 0 and session["phase"][k] == 1
    rows = np.asarray(session["phase_k"])[np.asarray(session["phase"]) == 1]
    assert np.array_equal(rows, np.arange(rows.size))  # the log has every period up to its end
    return k


def test_table4_dm_over_the_virtual_link_tracks_as_simulated(compiled, link, tmp_path):  # noqa: F811
    with SlaveProcess(link, "--watchdog", ROBOT_WATCHDOG) as slave:
        res = rt(link, tmp_path)
        robot = slave.stop()
    session = _session(tmp_path)
    if res.returncode != 0 and _late_machine_failure(res, session):
        overload = _overload(session, robot)
        if overload:
            pytest.skip(f"machine overloaded during the ethercat run: {overload}")
    assert res.returncode == 0, res.stderr
    label = f"ethercat (drives: a cycle's frame answered in {robot['cyclic_service_us']} µs)"
    # a sample latched at SYNC0 k comes with the frame read at k + 1, and the torque computed from it
    # acts from SYNC0 k + 2 (measured: 0.02 mm from that simulation before any late period, 0.85 mm from
    # the one-period delay's)
    assert_tracks_as_simulated(Run.load(tmp_path / "table4_dm.npz"), session, label,
                               res.stderr.strip().splitlines()[-1], delay=2)
    # the first period reads the frame activation left in flight, a sample newer than the last one
    # activation read: the session starts on a fresh sample, its counter that of a SYNC0 in OP
    assert session["fresh"][0] == 1
    run = Run.load(tmp_path / "table4_dm.npz")
    assert run["t"].size == 2400 and run.meta["source"] == "robot" and run.meta["timing"]["paced"]
    stats = run.meta["hardware_statistics"]
    assert stats["distributed_clocks"] and stats["bus"]["sync_mode_refused"] == 0
    assert stats["expected_wkc"] == 6 and stats["cycles"] == stats["frames_fresh"] + stats["frames_stale"]
    assert robot["robot"]["watchdog_trips"] == 0 and robot["sync0_cycle_ns"] == 500_000
    assert all(e["state"] == "INIT" for e in robot["escs"])  # the session closed the bus


FAULTS = ("--drop-frames", "0.003", "--late-frames", "0.002", "--bad-wkc", "0.002", "--seed", "7")
"""A reply lost, late or short of the working counter is a stale sample: 0.7 % of the session's
periods, about 25, well within a budget of :data:`WITHIN`."""
WITHIN = 200


@pytest.mark.slow
def test_faulty_frames_are_stale_samples_counted_within_the_budget_and_trip_beyond(compiled, link,  # noqa: F811
                                                                                  tmp_path):
    with SlaveProcess(link, *FAULTS, "--watchdog", ROBOT_WATCHDOG) as slave:
        res = rt(link, tmp_path / "within", f"safety.stale_budget={WITHIN}")
        robot = slave.stop()
    session = _session(tmp_path / "within")
    _skip_if_overloaded(res, session, robot, stale=False)
    assert res.returncode == 0, res.stderr
    injected = robot["faults_injected"]
    client = Run.load(tmp_path / "within" / "table4_dm.npz").meta["hardware_statistics"]
    stale = int(np.sum(~session["fresh"].astype(bool)))
    print(f"\ninjected {injected}\nclient {client}\nstale reads {stale}")
    assert injected["dropped"] > 0 and injected["late"] > 0 and injected["bad_wkc"] > 0
    # every fault injected reached the master as what it is: a reply short of the working counter, or
    # none (a reply later than the receive timeout is lost); a busy machine can only add to them. The
    # session's stale reads are among those the backend counted (lost, short, or a repeated sample).
    assert client["wkc_errors"] >= injected["bad_wkc"]
    assert client["lost_frames"] >= injected["dropped"] + injected["late"]
    counted = ("lost_frames", "wkc_errors", "repeated_samples", "ambiguous_samples")
    assert client["frames_stale"] == sum(client[c] for c in counted)
    assert 0 < stale <= min(WITHIN, client["frames_stale"])

    tight = 3
    with SlaveProcess(link, "--drop-frames", "0.02", "--seed", "7", "--watchdog", ROBOT_WATCHDOG):
        res = rt(link, tmp_path / "beyond", f"safety.stale_budget={tight}")
    assert res.returncode == 1, res.stderr
    assert "the budget of lost or stale robot samples was exhausted" in _line(res)
    session = _session(tmp_path / "beyond")
    trip = session.meta["trip"]
    assert trip["reason"] == "stale_budget" and trip["value"] == tight + 1
    k = _stopped_at_the_fault(session)
    stale_so_far = np.cumsum(~session["fresh"].astype(bool))
    assert stale_so_far[k] == tight + 1 and stale_so_far[k - 1] == tight
    assert Run.load(tmp_path / "beyond" / "table4_dm.npz").meta["safety"]["trip"]["reason"] == "stale_budget"


@pytest.mark.slow
def test_a_drive_fault_is_a_robot_fault_with_its_code_then_torque_off(compiled, link, tmp_path):  # noqa: F811
    fault = ("--drive-fault-after", FAULT_AFTER, "--drive-fault-code", "0x2310", "--fault-drive", "1")
    log = ("--log", str(tmp_path / "robot.npz"))
    with SlaveProcess(link, *fault, "--watchdog", ROBOT_WATCHDOG, *log) as slave:
        res = rt(link, tmp_path)
        robot = slave.stop()
    session = _session(tmp_path)
    _skip_if_overloaded(res, session, robot)
    assert res.returncode == 1, res.stderr
    line = _line(res)
    assert "the robot reported a fault (0x2310 = continuous over-current)" in line, line
    assert "torque off at once (category 0)" in line, line
    trip = session.meta["trip"]
    assert trip["reason"] == "robot_fault" and int(trip["value"]) == 0x2310
    k = _stopped_at_the_fault(session)
    stats = session.meta["hardware_statistics"]
    assert any(e["drive"] == 1 and e["error_code"] == 0x2310 for e in stats["emergencies"])
    events = [e["event"] for e in robot["robot"]["events"]]
    assert "drive fault" in events and "braking" in events and "standstill" in events
    # the other drive honours the quick stop (0x605A = 2): quick stop active while the robot brakes,
    # then switch on disabled, which the session waited for
    after = [decode_state(int(w)) for w in np.asarray(session["statusword"])[k:, 0]]
    assert State.QUICK_STOP_ACTIVE in after and after[-1] is State.SWITCH_ON_DISABLED
    assert "did not report standstill" not in line
    from pkmctl.hardware.robot_sim import read_robot_log

    log = read_robot_log(tmp_path / "robot.npz")
    assert not log["enabled"][-1] and np.abs(log["qdot"][-1]).max() == 0.0  # braked, brakes closed


@pytest.mark.slow
def test_an_al_error_stops_the_outputs_the_stale_samples_trip(compiled, link, tmp_path):  # noqa: F811
    """The ESC of drive 0 drops to SAFE-OP + error (0x001A) and stops taking outputs: its working
    counter falls short, every sample is stale, the stale-sample reflex trips, the stop finds no fresh
    sample (category 0) and the robot's own watchdog brakes it; the AL status code is in the log."""
    with SlaveProcess(link, "--al-error-after", FAULT_AFTER, "--al-error-code", "0x001A",
                      "--watchdog", ROBOT_WATCHDOG) as slave:
        res = rt(link, tmp_path)
        robot = slave.stop()
    session = _session(tmp_path)
    _skip_if_overloaded(res, session, robot, stale=False)  # stale samples are the fault's effect
    assert res.returncode == 1, res.stderr
    line = _line(res)
    assert line.startswith("pkmctl: robot stopped: too many lost or stale robot samples in a row"), line
    trip = session.meta["trip"]
    assert trip["reason"] == "stale_run" and trip["torque_off"]["reason"] == "stop_stale"
    _stopped_at_the_fault(session)
    stats = session.meta["hardware_statistics"]
    assert stats["wkc_errors"] >= SafetyConfig().stale_run
    assert stats["bus"]["states_at_close"][0] == {"state": "SAFE-OP+ERROR", "al_code": 0x001A}
    assert robot["robot"]["watchdog_trips"] == 1 and robot["escs"][0]["al_status_code"] == 0x001A


@pytest.mark.slow
@pytest.mark.parametrize("how", ["link down", "killed"])
def test_a_lost_link_or_a_dead_slave_trips_the_stale_samples_and_the_log_is_saved(compiled, link, tmp_path,  # noqa: F811
                                                                                  how):
    extra = ("--link-down-after", FAULT_AFTER) if how == "link down" else ()
    with SlaveProcess(link, *extra, "--watchdog", ROBOT_WATCHDOG) as slave:
        ctrl = rt(link, tmp_path, "trajectory.cycles=20", wait=False)
        try:
            for text in ctrl.stderr:
                if text.startswith("pkmctl: phase: experiment"):
                    break
            time.sleep(float(FAULT_AFTER))
            if how == "killed":
                slave.proc.send_signal(signal.SIGKILL)
                slave.proc.communicate()
            _, rest = ctrl.communicate(timeout=120)
        finally:
            if ctrl.poll() is None:
                ctrl.kill()
                ctrl.communicate()
        robot = slave.stop() if how == "link down" else None
    lines = [ln for ln in rest.strip().splitlines() if not ln.startswith(NOT_THE_END)]
    assert ctrl.returncode == 1 and len(lines) == 1, rest
    session = _session(tmp_path)
    trip = session.meta["trip"]
    first = int(np.argmax(session["supervisor_mode"] > 0))
    if trip["reason"] != "stale_run" and session["phase"][first] != 1:
        pytest.skip(f"the run stopped before the link was lost: {lines[0]}")
    assert lines[0].startswith("pkmctl: robot stopped: too many lost or stale robot samples in a row"), \
        lines[0]
    assert "the robot no longer answers" in lines[0] and f"log saved in {tmp_path}/" in lines[0]
    assert trip["reason"] == "stale_run" and trip["torque_off"]["reason"] == "stop_stale"
    k = _stopped_at_the_fault(session)
    fresh = session["fresh"].astype(bool)
    assert k - int(np.flatnonzero(fresh[:k + 1])[-1]) == SafetyConfig().stale_run
    assert session.meta["hardware_statistics"]["lost_frames"] >= SafetyConfig().stale_run
    if robot is not None:
        assert robot["unanswered_link_down"] > 0 and robot["robot"]["watchdog_trips"] == 1
