"""The simulated robot in its own process, paced in real time, reached by shared memory, UDP or EtherCAT.

``python -m pkmctl.hardware.robot_sim SCENARIO --shm NAME`` (or ``--udp [HOST:]PORT``, or
``--ethercat IFACE``) runs the scenario's plant — built exactly as the ``local`` backend builds it —
behind CiA 402 drives, on its own clock, and serves one controller at a time
(:class:`~pkmctl.hardware.shm.ShmRobot`, :class:`~pkmctl.hardware.udp.UdpRobot`, or an EtherCAT
master: :class:`~pkmctl.hardware.ethercat.EtherCATRobot` through the virtual drives of
:mod:`pkmctl.hardware.ethercat_slave`). It prints ``ready`` on stdout once a controller can attach,
and at exit one JSON line of statistics on stderr.

**One period.** Sync ``k`` is at ``t_k = t_0 + k·T`` on ``CLOCK_MONOTONIC`` (:class:`~pkmctl.clock.
Pacer`, ``T`` = the scenario's ``simulation.Ts``). At each sync the robot

a. takes the latest command received (shared memory: a sequence-locked read of the command block;
   UDP: the socket drained) and applies its controlwords to the drives (every sync, as a drive sees
   its process data every cycle) and, **if the command is newer than the last one applied**, its
   torque. A late controller leaves the drives applying the last torque, as real drives do;
b. samples the encoders as the ``local`` backend does (``counts = floor(q/Δ + 0.5)``, after the
   scenario's encoder noise and interpolation error if any), and publishes feedback ``k``: the counter
   ``k``, the timestamp ``t_k``, the statuswords and the torque it applies over this period;
c. integrates the plant over ``[t_k, t_k+1]`` with that torque held: the command saturated to
   ``plant.tau_max`` when every drive is in *operation enabled*; otherwise the brakes hold the robot
   still.

So a command answering feedback ``k`` acts from sync ``k + 1``: one period of delay, as a CiA 402
drive in cyclic synchronous torque mode (in :func:`pkmctl.loop.simulate` terms,
``plant.delay_samples = 1``; the scenario's own ``delay_samples`` and ``compute_delay``, which model a
controller's timing in a simulation, are not used here: the timing is the real one). The timestamp
of feedback ``k`` is ``t_k`` itself (the plant state is exact at the sync time, whatever the wake-up
lateness), so ``timestamp − k·T`` is the robot's period-0 time, which a controller aligns to. When
the robot wakes up one or more whole periods late, the syncs it missed are run without I/O (the
torque held, the plant integrated, nothing published) and counted; for the drives they are syncs
without a command, as a lost link's would be, and count against the watchdog: the robot never drives
on for longer than its watchdog under a torque nobody re-commands.

**Watchdog and brakes.** While a drive is enabled, ``watchdog_periods`` syncs in a row without a fresh
command trip it: every drive goes to *fault reaction active* (error code 0x8130, life guard), the
controller's torque is dropped and the drives brake (:class:`~pkmctl.hardware.brake.DriveBrake`:
``τ = −B q̇`` within ``±tau_max``, to standstill within twice its ``STOP_TIME``), then the mechanical
brakes close (the plant is held still, its rates zeroed) and the drives are in *fault*. A quick stop
from the controller (controlword 0x02: *quick stop active*, then *switch on disabled*), or drives
disabled while the robot moves, brake it the same way, without a fault. A fault reset from a
controller (the same one or a new one) then re-enables them. The brake acts on the plant's true rates
(a simulation's privilege). A plant that leaves its valid configurations faults the drives with
0xFF01.

**Shared memory** (:class:`~pkmctl.hardware.sim_ports.ShmPort`): the robot creates the block
``/dev/shm/NAME`` (refusing a name that exists), writes its header, publishes the feedback block each
sync and reads the command block; it removes the block and the controllers' lock file at exit, on SIGINT
and SIGTERM too.

**UDP** (:class:`~pkmctl.hardware.sim_ports.UdpPort`): bound to 127.0.0.1 unless another host is given
explicitly. One controller holds the session: its ``HELLO`` is answered ``WELCOME`` (period, encoder); a
``HELLO`` from another address while that controller is active (a fresh command or its ``HELLO`` within
the watchdog) gets ``REJECT "another controller is connected"``. Packets of another version or joint
count and garbage (bad size, magic or CRC) are refused and counted, and answered by a ``REJECT`` with
the reason unless they come from the session's own controller (whose packets were damaged on the way).
``BYE`` ends the session. Feedback goes to the session's controller each sync.

**Fault injection** (:class:`~pkmctl.hardware.packet_faults.FaultInjector`, UDP only, seeded): applied
to the feedback packets the robot sends and to the command packets it receives (session packets pass
untouched): a drop probability, a garbage probability (random bytes in place of the packet), a duplicate
probability (sent twice), a reorder probability (swapped with the next packet) and an added delay (every
packet released ``delay_ms`` later, in order, at the first sync after it is due). Every injected fault
is counted in the statistics. """

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import sys
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path

import numpy as np

from pkmctl.clock import DEFAULT_SPIN_NS, Lateness, Pacer, realtime_privileges
from pkmctl.errors import PkmctlError
from pkmctl.hardware.interface import HardwareError
from pkmctl.hardware.packet_faults import FaultConfig
from pkmctl.hardware.sim_ports import RobotPort, ShmPort, UdpPort, check_shm_name
from pkmctl.hardware.sim_robot import WATCHDOG_FAULT, SimulatedRobot
from pkmctl.hardware.udp import parse_address
from pkmctl.signals import handled

__all__ = ["WATCHDOG_FAULT", "FaultConfig", "SimulatedRobot", "build_parser", "check_shm_name", "exit_code",
           "main", "read_robot_log", "serve", "write_robot_log"]

FIFO_SPIN = 0.6
"""Under ``SCHED_FIFO`` the robot spins through this fraction of each period (it sleeps the rest, so
the kernel's real-time budget of 95 % is never reached): a wake-up from a sleep can be hundreds of
microseconds late on a virtual machine, and the robot's syncs are the clock every controller
aligns to."""


# -- serving ----------------------------------------------------------------------------------------


class _Stop:
    requested = False
    signal = None


@contextmanager
def _signals():
    """SIGINT and SIGTERM end the loop cleanly (in the main thread; elsewhere nothing is installed)."""
    stop = _Stop()

    def handler(signum, frame):
        stop.requested, stop.signal = True, signal.Signals(signum).name

    with handled(handler):
        yield stop


def serve(scenario, *, shm: str | None = None, udp=None, allow_remote: bool = False, q_start=None,
          watchdog_periods: int = 10, duration: float | None = None, faults=None, seed: int = 0,
          cpu: int | None = None, rt_priority: int | None = None, busy_wait: bool = False,
          ready=None, warn=None, log=None, link_down_after: float | None = None,
          log_formats: tuple[str, ...] = ("npz",), ethercat: str | None = None, frame_faults=None,
          live: str | None = None, live_rate: float = 200.0) -> dict:
    """Run the simulated robot until SIGINT, SIGTERM or ``duration``; print and return its statistics.

    Parameters
    ----------
    scenario : Scenario or str or Path
        The scenario, or a TOML file or shipped scenario's name.
    shm : str, optional
        Serve on the shared-memory block of this name (exactly one of ``shm``, ``udp`` and
        ``ethercat``).
    udp : str or int or tuple, optional
        Serve on UDP: ``"[HOST:]PORT"``, a port, or ``(host, port)``; the host defaults to 127.0.0.1.
    allow_remote : bool
        Allow binding a non-loopback host.
    q_start : array_like, optional
        Joint angles the robot starts at, at rest, rad (default: the reference's start).
    watchdog_periods : int
        Syncs without a fresh command, while enabled, that trip the watchdog.
    duration : float, optional
        Run for this long, s (robot time); default until a signal.
    faults : FaultConfig or dict, optional
        Faults to inject on the UDP cyclic packets.
    seed : int
        Seed of the fault injector.
    cpu : int, optional
        CPU to pin the robot to.
    rt_priority : int, optional
        ``SCHED_FIFO`` priority (never with ``busy_wait``).
    busy_wait : bool
        Spin the whole period instead of sleeping (less lateness, one CPU fully used).
    ready : callable, optional
        Called with the robot's address (``"shm://NAME"``, ``"udp://HOST:PORT"``) once a controller
        can attach.
    warn : callable, optional
        Prints one warning line (default: on stderr, prefixed ``robot-sim: warning:``).
    log : str or Path, optional
        Write the robot's own log here at exit (``.npz``): per sync its counter, true joint angles and
        rates, the torque applied, whether the drives were enabled and braking, and its events.
    link_down_after : float, optional
        The link goes down this long after the drives are first enabled, s (robot time): from then on
        no feedback is published and no command is taken, as with a cut cable (the watchdog then
        brakes the robot).
    log_formats : tuple of str
        The formats of ``log``, ``npz`` and/or ``mcap`` (same stem).
    ethercat : str, optional
        Serve as one virtual CiA 402 EtherCAT drive per joint on this network interface
        (:mod:`pkmctl.hardware.ethercat_slave`; root or ``CAP_NET_RAW``).
    frame_faults : FrameFaults or dict, optional
        EtherCAT only: the faults the drives inject (:class:`~pkmctl.hardware.ethercat_slave.faults.
        FrameFaults`).
    live : str, optional
        Serve a live stream of every sync (true joint angles and rates, applied torque, drives) on this
        ``[HOST:]PORT`` (:mod:`pkmctl.telemetry.live`); its counters are in the statistics
        (``telemetry``).
    live_rate : float
        The live stream's rate, Hz.

    Returns
    -------
    dict
        The statistics, also printed as one JSON line on stderr: the robot's counters and events,
        the transport's counters, the lateness percentiles (µs), the periods run.

    Raises
    ------
    HardwareError
        Bad arguments, a shared-memory name in use, a UDP address that cannot be bound.
    ScenarioError
        A scenario that cannot be loaded.
    """
    warn = warn if warn is not None else _warn
    settings = _check_settings(shm, udp, watchdog_periods, duration, faults, cpu, rt_priority, busy_wait,
                               ethercat, frame_faults)
    log_path = _log_path(log)
    if link_down_after is not None and not (math.isfinite(link_down_after) and link_down_after >= 0):
        raise HardwareError(f"link_down_after must be a time ≥ 0 in s, got {link_down_after!r}")
    scenario = _load(scenario)
    telemetry = {}
    with _live_stream(live, live_rate, warn) as stream:  # its port checked before the robot is built
        robot = SimulatedRobot(scenario, q_start, watchdog_periods, trace=log_path is not None)
        period_ns = round(robot.period * 1e9)
        down = None if link_down_after is None else math.ceil(link_down_after / robot.period - 1e-9)
        # (periods after the first enable)
        with _signals() as stop:
            port = _open_port(settings, robot, seed, allow_remote, warn)
            timing = Lateness()
            try:
                if stream is not None:
                    robot.open_stream(stream)
                _privileges(cpu, rt_priority, warn)
                end = None if duration is None else max(1, math.ceil(duration / robot.period - 1e-9))
                spin_ns = (period_ns if busy_wait else round(FIFO_SPIN * period_ns) if rt_priority
                           else DEFAULT_SPIN_NS)
                periods = _run(robot, port, period_ns, spin_ns, stop, end, timing, ready, down)
            finally:
                port.close()
                if stream is not None and stream.ring is not None:
                    telemetry = {"telemetry": {**stream.ring.counts(), "server": stream.close()}}
                if log_path is not None:
                    write_robot_log(log_path, robot, log_formats, timing.summary())
    stats = {"periods": periods, "period_ns": period_ns, **timing.summary(), "stopped_by": stop.signal,
             "watchdog_periods": robot.watchdog_periods, "robot": robot.statistics(),
             **port.statistics(), **telemetry}
    print(json.dumps(stats), file=sys.stderr, flush=True)
    return stats


@contextmanager
def _live_stream(address: str | None, rate: float, warn):
    """The live stream of ``address`` (its server listening, its URL said), or None."""
    if address is None:
        yield None
        return
    from pkmctl.telemetry.live import LiveStream

    with LiveStream(address, rate, warn=warn) as stream:
        print(f"robot-sim: live stream on {stream.url}", file=sys.stderr, flush=True)
        yield stream


def _run(robot: SimulatedRobot, port: RobotPort, period_ns: int, spin_ns: int, stop: _Stop, end: int | None,
         timing: Lateness, ready, link_down: int | None = None) -> int:
    """The periodic loop (garbage collection off); returns the syncs run. ``link_down`` syncs after the
    drives are first enabled the link goes down: nothing is published and no command is taken (the
    port is told, :meth:`~pkmctl.hardware.sim_ports.RobotPort.link_down`). The port waits for each
    sync (:meth:`~pkmctl.hardware.sim_ports.RobotPort.wait`: EtherCAT's serves its link meanwhile)."""
    k = 0
    down_at = None
    gc.collect()
    gc.freeze()
    gc.disable()
    pacer = Pacer(period_ns, spin_ns=spin_ns)
    try:
        while not stop.requested and (end is None or k < end):
            late = port.wait(pacer, k)
            timing.record(late)
            behind = late // period_ns
            if end is not None:
                behind = min(behind, end - 1 - k)  # the last sync is run, not skipped past
            for _ in range(behind):
                robot.skip(k)
                k += 1
            timing.missed += behind
            t_k = pacer.deadline(k)
            if link_down is not None and down_at is None and robot.enabled_at is not None:
                down_at = robot.enabled_at + link_down
            up = down_at is None or k < down_at
            if down_at is not None and k == down_at:
                robot.event(k, "link down")
                port.link_down()
            command, is_new = port.poll(k, t_k) if up else (None, False)
            robot.sync(k, command, is_new)
            robot.sample()
            if up:
                port.publish(k, t_k, robot)
            robot.advance()
            if ready is not None:
                ready(port.address)
                ready = None
            k += 1
    finally:
        gc.enable()
        gc.unfreeze()
    return k


def _log_path(log) -> Path | None:
    """The robot's log file, checked before the robot starts (its folder must exist and be writable)."""
    if log is None:
        return None
    path = Path(log)
    if path.suffix != ".npz":
        raise HardwareError(f"the robot's log is an .npz file, got {str(path)!r}")
    if path.is_dir() or not path.parent.is_dir() or not os.access(path.parent, os.W_OK):
        raise HardwareError(f"cannot write the robot's log {path}: its folder must exist and be writable")
    return path


def write_robot_log(path: Path, robot: SimulatedRobot, formats=("npz",),
                    timing: dict | None = None) -> list[Path]:
    """Write the robot's own log (:class:`~pkmctl.hardware.sim_robot.Trace`, its events and statistics,
    its timing) to ``path`` in each of ``formats`` (the suffix changed), atomically.

    Parameters
    ----------
    path : Path
        The ``.npz`` file.
    robot : SimulatedRobot
        The robot, with its trace.
    formats : tuple of str
        ``npz`` and/or ``mcap``.
    timing : dict, optional
        Its wake-up lateness (percentiles and largest, µs), wake-ups and missed syncs.
    """
    from pkmctl.telemetry.mcap_log import LogData
    from pkmctl.telemetry.runfile import save_log

    arrays = robot.trace.arrays() if robot.trace is not None else {}
    meta = json.dumps({"period_s": robot.period, "statistics": robot.statistics(), "timing": timing},
                      default=str)
    return save_log(LogData(arrays, meta, "robot"), path, formats)


def read_robot_log(path) -> dict:
    """A robot log written by :func:`write_robot_log` (``.npz`` or ``.mcap``): its arrays, and ``meta``
    (period, statistics, timing).

    Parameters
    ----------
    path : str or Path
        The ``.npz`` or ``.mcap`` file.
    """
    if Path(path).suffix == ".mcap":
        from pkmctl.telemetry.runfile import read_log

        log = read_log(path)
        return {**log.signals, "meta": log.meta}
    with np.load(path, allow_pickle=False) as data:
        out = {k: data[k] for k in data.files if k != "meta"}
        out["meta"] = json.loads(str(data["meta"]))
    return out


def _check_settings(shm, udp, watchdog_periods, duration, faults, cpu, rt_priority, busy_wait, ethercat=None,
                    frame_faults=None) -> dict:
    if sum(where is not None for where in (shm, udp, ethercat)) != 1:
        raise HardwareError("give exactly one of shm (a shared-memory name), udp ([HOST:]PORT) and ethercat "
                            "(a network interface)")
    if not (isinstance(watchdog_periods, int) and 1 <= watchdog_periods <= 1_000_000):
        raise HardwareError(f"watchdog_periods must be an integer ≥ 1, got {watchdog_periods!r}")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration)
                                     and duration > 0):
        raise HardwareError(f"duration must be a positive number of seconds, got {duration!r}")
    if busy_wait and rt_priority is not None:
        raise HardwareError("busy_wait with a SCHED_FIFO priority would stall the robot (the kernel "
                            "throttles real-time tasks that never sleep): use one or the other")
    if rt_priority is not None and not (isinstance(rt_priority, int) and 1 <= rt_priority <= 99):
        raise HardwareError(f"rt_priority must be an integer in [1, 99], got {rt_priority!r}")
    if cpu is not None and not (isinstance(cpu, int) and cpu >= 0):
        raise HardwareError(f"cpu must be a CPU number ≥ 0, got {cpu!r}")
    config = _fault_config(faults)
    if shm is not None:
        check_shm_name(shm)
    if udp is None and config.active:
        raise HardwareError("fault injection acts on UDP packets: use it with udp, not shm or ethercat")
    frames = _frame_faults(frame_faults)
    if ethercat is not None:
        from pkmctl.hardware.ethercat_slave.port import check_interface

        check_interface(ethercat)
    if ethercat is None and frames is not None:  # a modifier alone (--late-us, a code) counts too
        raise HardwareError("frame faults act on EtherCAT frames (--drop-frames, --bad-wkc, --late-frames, "
                            "--late-us, --drive-fault-*, --al-error-*, --fault-drive): give ethercat")
    return {"shm": shm, "udp": None if udp is None else parse_address(udp), "faults": config,
            "ethercat": ethercat, "frame_faults": frames}


def _frame_faults(faults):
    if faults is None:
        return None
    from pkmctl.hardware.ethercat_slave.faults import FrameFaults

    return _config_of(FrameFaults, faults, "frame_faults", "frame fault")


def _fault_config(faults) -> FaultConfig:
    return FaultConfig() if faults is None else _config_of(FaultConfig, faults, "faults", "fault injection")


def _config_of(cls, value, name: str, what: str):
    """``value`` as a ``cls`` (itself, or built from a dict of its fields); one line naming what is wrong."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        unknown = set(value) - {f.name for f in fields(cls)}
        if unknown:
            raise HardwareError(f"unknown {what} key(s): {', '.join(sorted(unknown))}")
        return cls(**value)
    raise HardwareError(f"{name} must be a {cls.__name__} or a dict, got {type(value).__name__}")


def _load(scenario):
    if isinstance(scenario, (str, Path)):
        from pkmctl.scenario import load_scenario

        return load_scenario(scenario)
    return scenario


def _open_port(settings: dict, robot: SimulatedRobot, seed: int, allow_remote: bool, warn):
    if settings["shm"] is not None:
        return ShmPort(settings["shm"], robot)
    if settings["ethercat"] is not None:
        from pkmctl.hardware.ethercat_slave.port import EthercatPort

        return EthercatPort(settings["ethercat"], robot, settings["frame_faults"], seed)
    host, port = settings["udp"]
    return UdpPort(host, port, robot, settings["faults"], seed, allow_remote, warn)


def _privileges(cpu, rt_priority, warn) -> None:
    if cpu is None and rt_priority is None:
        return
    refused = realtime_privileges(priority=rt_priority, cpu=cpu, lock_memory=True)
    if refused:
        warn("not granted: " + "; ".join(refused))


def _warn(text: str) -> None:
    print(f"robot-sim: warning: {text}", file=sys.stderr, flush=True)


# -- command line -----------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit code 2."""

    def error(self, message):
        print(f"robot-sim: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m pkmctl.hardware.robot_sim``."""
    p = _Parser(prog="python -m pkmctl.hardware.robot_sim",
                description="Run the scenario's simulated robot in real time for one controller.")
    p.add_argument("scenario", help="a scenario TOML file or a shipped scenario's name")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--shm", metavar="NAME", help="serve on the shared-memory block /dev/shm/NAME")
    where.add_argument("--udp", metavar="[HOST:]PORT", help="serve on UDP (host 127.0.0.1 by default)")
    where.add_argument("--ethercat", metavar="IFACE",
                       help="serve as one virtual CiA 402 EtherCAT drive per joint on this network interface")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (repeatable)")
    p.add_argument("--start", metavar="Q1,Q2,...", help="start at these joint angles, rad (at rest)")
    p.add_argument("--watchdog", type=int, default=10, metavar="N",
                   help="syncs without a fresh command that trip the watchdog (default 10)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    for name, what in (("drop", "drop"), ("duplicate", "duplicate"), ("reorder", "swap with the next"),
                       ("garbage", "replace by random bytes")):
        p.add_argument(f"--{name}", type=float, default=0.0, metavar="P",
                       help=f"UDP: probability to {what} a cyclic packet")
    p.add_argument("--delay-ms", type=float, default=0.0, metavar="D",
                   help="UDP: delay every cyclic packet, ms")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injector")
    for name, what in (("drop-frames", "lose the reply to"), ("late-frames", "answer late"),
                       ("bad-wkc", "return with a wrong working counter")):
        p.add_argument(f"--{name}", type=float, default=0.0, metavar="P",
                       help=f"EtherCAT: probability to {what} a cyclic frame")
    p.add_argument("--late-us", type=float, default=1000.0, metavar="US",
                   help="EtherCAT: how late a late reply is, µs (default 1000)")
    p.add_argument("--drive-fault-after", type=float, metavar="S",
                   help="EtherCAT: a drive faults S seconds after the first enable")
    p.add_argument("--drive-fault-code", type=_code, default=0x2310, metavar="CODE",
                   help="EtherCAT: its error code, 0x603F (default 0x2310)")
    p.add_argument("--al-error-after", type=float, metavar="S",
                   help="EtherCAT: a drive's ESC drops to SAFE-OP+ERROR S seconds after the first enable")
    p.add_argument("--al-error-code", type=_code, default=0x001A, metavar="CODE",
                   help="EtherCAT: its AL status code (default 0x001A, synchronization error)")
    p.add_argument("--fault-drive", type=int, default=0, metavar="I",
                   help="EtherCAT: the drive (0-based position) the timed faults hit (default 0)")
    p.add_argument("--link-down-after", type=float, metavar="S",
                   help="the link goes down S seconds after the first enable (no feedback, no command taken)")
    p.add_argument("--log", metavar="PATH.npz", help="write the robot's own log here at exit")
    p.add_argument("--log-format", default="npz", metavar="FORMATS",
                   help="formats of --log: npz, mcap or npz,mcap (default npz)")
    p.add_argument("--cpu", type=int, help="pin the robot to this CPU")
    p.add_argument("--rt-priority", type=int, metavar="P", help="SCHED_FIFO priority 1-99")
    p.add_argument("--busy-wait", action="store_true", help="spin the whole period instead of sleeping")
    return p


def _code(text: str) -> int:
    """An error code written in decimal or 0x-hexadecimal."""
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"an error code is a number such as 0x2310, got {text!r}") from None


def _cli_frame_faults(args):
    """The EtherCAT fault options as a FrameFaults (None when none is given)."""
    from pkmctl.hardware.ethercat_slave.faults import FrameFaults

    given = {"drop": args.drop_frames, "bad_wkc": args.bad_wkc, "late": args.late_frames,
             "late_us": args.late_us, "drive_fault_after": args.drive_fault_after,
             "drive_fault_code": args.drive_fault_code, "al_error_after": args.al_error_after,
             "al_error_code": args.al_error_code, "joint": args.fault_drive}
    if given == FrameFaults().as_dict():  # none given (a modifier alone counts: it would be ignored)
        return None
    return FrameFaults(**given)


def exit_code(stopped_by: str | None) -> int:
    """The exit code of a robot that stopped on ``stopped_by`` (a signal's name or None): 130 for a
    Ctrl-C (SIGINT) and 143 for SIGTERM, as ``pkmctl rt``; 0 at the end of ``--duration``. Either way
    it stopped cleanly, and its statistics and log are written.

    Parameters
    ----------
    stopped_by : str or None
        ``"SIGINT"``, ``"SIGTERM"`` or None (the statistics' ``stopped_by``).
    """
    return {"SIGINT": 130, "SIGTERM": 143}.get(stopped_by, 0)


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, serve; the exit code of :func:`exit_code` (2 with one line on stderr on bad
    input).

    Parameters
    ----------
    argv : list of str, optional
        The command line's arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    terminated = []

    def until_served(signum, frame):  # until serve() installs its own handlers
        terminated.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, until_served)
    try:
        faults = None
        if args.udp is not None:
            faults = FaultConfig(args.drop, args.delay_ms, args.duplicate, args.reorder, args.garbage)
        elif any((args.drop, args.delay_ms, args.duplicate, args.reorder, args.garbage)):
            raise HardwareError("--drop, --delay-ms, --duplicate, --reorder and --garbage act on UDP: "
                                "use --udp")
        options = {"shm": args.shm, "udp": args.udp, "watchdog_periods": args.watchdog,
                   "duration": args.duration, "faults": faults, "cpu": args.cpu,
                   "rt_priority": args.rt_priority, "busy_wait": args.busy_wait, "ethercat": args.ethercat,
                   "frame_faults": _cli_frame_faults(args)}
        _check_settings(**options)  # before the scenario, which takes a while to load
        _log_path(args.log)
        from pkmctl.telemetry.runfile import parse_formats

        formats = parse_formats(args.log_format)
        q_start = _parse_start(args.start)
        from pkmctl.scenario import load_scenario

        scenario = load_scenario(args.scenario, args.overrides)
        remote = args.udp is not None and not str(args.udp).isdigit()
        stats = serve(scenario, **options, allow_remote=remote, q_start=q_start, seed=args.seed,
                      ready=lambda address: print("ready", flush=True), log=args.log,
                      link_down_after=args.link_down_after, log_formats=formats)
    except PkmctlError as err:
        print(f"robot-sim: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # stopped while loading: nothing was created yet
        return exit_code("SIGTERM" if terminated else "SIGINT")
    return exit_code(stats["stopped_by"])


def _parse_start(text: str | None):
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise HardwareError(f"--start takes joint angles in rad separated by commas, got {text!r}") from None


if __name__ == "__main__":
    sys.exit(main())
