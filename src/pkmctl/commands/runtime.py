"""``pkmctl rt`` and ``pkmctl robot-sim``: a scenario's controller on a robot in real time, and the
simulated robot in its own process (:mod:`pkmctl.runtime`, :mod:`pkmctl.hardware`); see docs/runtime.md."""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import (
    LIVE_HELP,
    LIVE_RATE,
    LIVE_RATE_HELP,
    LOG_FORMAT_HELP,
    PROBABILITY,
    SCENARIO_HELP,
    SEED,
    SET_HELP,
    WITH_HELP,
    console,
    live_stream,
    number,
    print_notes,
    say,
)
from pkmctl.errors import PkmctlError

__all__ = [
    "ORDER", "ROBOT_HELP", "float_list", "quiet_compiler", "register", "robot_sim", "rt", "signals_held",
    "timing_phrase"
]

ORDER = 40
"""After ``reproduce``, ``run`` and ``sweep`` in ``pkmctl --help``."""

ROBOT_HELP = "The robot: local, shm://NAME, udp://HOST:PORT or ethercat://IFACE (not run on hardware)."


def register(app: typer.Typer) -> None:
    """Add ``rt`` and ``robot-sim`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(rt)
    app.command("robot-sim")(robot_sim)


def quiet_compiler() -> None:
    """Keep Numba's notice about first-class functions (printed when a kernel compiles on a cold cache)
    off the terminal: a command's output is its own lines."""
    from numba.core.errors import NumbaExperimentalFeatureWarning

    warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)


def float_list(text: str | None, name: str) -> list[float] | None:
    """Numbers separated by commas (None stays None); PkmctlError naming the option otherwise.

    Parameters
    ----------
    text : str or None
        The option's value.
    name : str
        The option, for the message.
    """
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise PkmctlError(f"{name} expects numbers separated by commas, got {text!r}") from None


def rt(
    scenario: Annotated[str, typer.Argument(help=SCENARIO_HELP)],
    robot: Annotated[str, typer.Option(help=ROBOT_HELP)],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("rt"),
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    with_: Annotated[list[Path] | None, typer.Option("--with", help=WITH_HELP)] = None,
    rt_priority: Annotated[int | None, typer.Option(min=1, max=99, help="SCHED_FIFO priority.")] = None,
    cpu: Annotated[int | None, typer.Option(min=0, help="Run on this CPU.")] = None,
    busy_wait: Annotated[bool, typer.Option(
        help="Spin through each wait instead of sleeping (virtual machines: idle CPUs wake late).")] = False,
    status: Annotated[bool, typer.Option(help="Live one-line status on the terminal.")] = True,
    rated_torque: Annotated[float | None, typer.Option(
        callback=number(gt=0.0, max=1e5, unit="N·m"),
        help="EtherCAT: the motors' rated torque (0x6076), N·m motor side.")] = None,
    start: Annotated[str | None, typer.Option(help="local: where the robot starts, rad (q1,q2,…).")] = None,
    paced: Annotated[bool, typer.Option(help="local: pace the periods on the wall clock.")] = False,
    force: Annotated[bool, typer.Option(
        help="Run even when the pre-flight measures that this machine cannot keep the rate now.")] = False,
    log_format: Annotated[str, typer.Option(help=LOG_FORMAT_HELP)] = "npz",
    live: Annotated[str | None, typer.Option(help=LIVE_HELP)] = None,
    live_rate: Annotated[float, typer.Option(callback=LIVE_RATE, help=LIVE_RATE_HELP)] = 200.0,
) -> None:
    """Run a scenario on a robot in real time: soft start, experiment, return, with the supervisor."""
    quiet_compiler()
    from pkmctl.output import staged_output, writable_folder
    from pkmctl.runtime import connect, write_outputs
    from pkmctl.runtime.options import RuntimeOptions
    from pkmctl.runtime.session import Session
    from pkmctl.scenario import load_scenario_data, scenario_from_dict
    from pkmctl.telemetry.runfile import parse_formats

    formats = parse_formats(log_format)  # before the robot moves

    if cpu is not None and cpu not in os.sched_getaffinity(0):
        allowed = sorted(os.sched_getaffinity(0))
        raise PkmctlError(f"--cpu {cpu} is not a CPU this process may run on ({allowed})")
    data, notes = load_scenario_data(scenario, set_ or [], with_ or [])
    print_notes(notes)
    sc = scenario_from_dict(data)
    options = RuntimeOptions(rt_priority=rt_priority, cpu=cpu, busy_wait=busy_wait,
                             status=status and console.is_terminal, force=force)
    warn = lambda text: _line(f"pkmctl: warning: {text}")  # noqa: E731
    with live_stream(live, live_rate, warn) as stream, writable_folder(out):
        # the stream's port and the folder checked before the robot is reached
        backend = connect(robot, sc, rated_torque=rated_torque, q_start=float_list(start, "--start"),
                          paced=paced)
        progress = None if options.status else (lambda text: _line(f"pkmctl: {text}"))
        result = Session(sc, backend, options, progress=progress, warn=warn,
                         live=stream.open if stream else None).run()
        if stream is not None and "telemetry" in result.timing:  # the server's counts, once it read all
            result.timing["telemetry"]["server"] = stream.close()
        with signals_held() as held, staged_output(out) as stage:
            write_outputs(result, stage, sc.name, formats)
    timing = timing_phrase(result.timing)
    signum = result.signal if result.outcome == "interrupted" else (held[0] if held else None)
    if result.outcome == "completed" and signum is None:
        say(f"{sc.name} on {robot}: completed; {timing}; results in {out}/")
        return
    what = "completed" if result.outcome == "completed" else result.message
    during = "; interrupted while saving" if held and result.outcome != "interrupted" else ""
    say(f"pkmctl: {what}{during}; {timing}; log saved in {out}/")
    sys.exit(128 + signum if signum else 1)


def _line(text: str) -> None:
    """One progress line on stderr, written plainly: it is called on the robot's clock."""
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


@contextlib.contextmanager
def signals_held():
    """Hold the first SIGINT or SIGTERM while a robot's log is saved (a second one interrupts).

    The motion is over by then; the log is the record of what the robot did, and of a trip. The
    held signals are yielded as a list, in order, for the exit code.
    """
    from pkmctl.signals import handled

    held: list[int] = []

    def hold(signum, frame):
        if held:
            raise KeyboardInterrupt
        held.append(signum)

    with handled(hold):
        yield held


def timing_phrase(timing: dict) -> str:
    """The experiment's timing in a few words: p99.9 lateness, missed deadlines and the periods lost to
    stalls, or "unpaced".

    Parameters
    ----------
    timing : dict
        :func:`pkmctl.runtime.timing.timing_summary` of the experiment.
    """
    lat = timing["lateness"]
    live = timing.get("telemetry")
    stream = "" if live is None else (f"; live stream: {live['published']} records, {live['dropped']} "
                                      "dropped (ring full)")
    if not timing["paced"] or lat["p99_9_us"] is None:
        return "unpaced" + stream
    stalls = timing.get("stalled_periods", 0)
    lost = (f"; {stalls} robot periods lost to stalls of this process (the drives held the torque)"
            if stalls else "")
    return (f"lateness p99.9 {lat['p99_9_us']:.0f} µs, {timing['missed_deadlines']} missed deadlines in "
            f"{timing['periods']} periods{lost}{stream}")


def robot_sim(
    scenario: Annotated[str, typer.Argument(help=SCENARIO_HELP)],
    shm: Annotated[str | None, typer.Option(help="Serve through shared memory of this name.")] = None,
    udp: Annotated[str | None, typer.Option(
        help="Serve over UDP on [HOST:]PORT (loopback unless HOST is given).")] = None,
    ethercat: Annotated[str | None, typer.Option(
        help="Serve as one virtual CiA 402 EtherCAT drive per joint on this network interface "
        "(root).")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    start: Annotated[str | None, typer.Option(help="Where the robot starts, rad (q1,q2,…).")] = None,
    watchdog: Annotated[int, typer.Option(min=1, help="Periods without a command before torque off.")] = 10,
    duration: Annotated[float | None, typer.Option(callback=number(gt=0.0, unit="s"),
                                                   help="Stop after this many seconds.")] = None,
    drop: Annotated[float, typer.Option(callback=PROBABILITY, help="UDP: drop probability.")] = 0.0,
    delay_ms: Annotated[float, typer.Option(callback=number(min=0.0, max=10_000.0, unit="ms"),
                                            help="UDP: added delay, ms.")] = 0.0,
    duplicate: Annotated[float, typer.Option(callback=PROBABILITY,
                                             help="UDP: duplicate probability.")] = 0.0,
    reorder: Annotated[float, typer.Option(callback=PROBABILITY, help="UDP: reorder probability.")] = 0.0,
    garbage: Annotated[float, typer.Option(callback=PROBABILITY, help="UDP: garbage probability.")] = 0.0,
    seed: Annotated[int, typer.Option(callback=SEED, help="Seed of the fault injector.")] = 0,
    cpu: Annotated[int | None, typer.Option(min=0, help="Run on this CPU.")] = None,
    rt_priority: Annotated[int | None, typer.Option(min=1, max=99, help="SCHED_FIFO priority.")] = None,
    busy_wait: Annotated[bool, typer.Option(help="Spin through each wait instead of sleeping.")] = False,
    link_down_after: Annotated[float | None, typer.Option(
        callback=number(min=0.0, unit="s"),
        help="The link goes down this many seconds after the first enable (no feedback, no "
             "command).")] = None,
    log: Annotated[Path | None, typer.Option(help="Write the robot's own log (.npz) here at exit.")] = None,
    log_format: Annotated[str, typer.Option(help=LOG_FORMAT_HELP + " Of --log, beside it.")] = "npz",
    drop_frames: Annotated[float, typer.Option(
        callback=PROBABILITY, help="EtherCAT: probability that a cyclic frame's reply is lost.")] = 0.0,
    bad_wkc: Annotated[float, typer.Option(
        callback=PROBABILITY, help="EtherCAT: probability of a reply with a wrong working counter.")] = 0.0,
    late_frames: Annotated[float, typer.Option(
        callback=PROBABILITY, help="EtherCAT: probability of a late reply.")] = 0.0,
    late_us: Annotated[float, typer.Option(
        callback=number(min=0.0, max=1e6, unit="µs"), help="EtherCAT: how late, µs.")] = 1000.0,
    drive_fault_after: Annotated[float | None, typer.Option(
        callback=number(min=0.0, max=86400.0, unit="s"),
        help="EtherCAT: a drive faults this many seconds after the first enable.")] = None,
    drive_fault_code: Annotated[str, typer.Option(help="EtherCAT: its error code (0x603F).")] = "0x2310",
    al_error_after: Annotated[float | None, typer.Option(
        callback=number(min=0.0, max=86400.0, unit="s"),
        help="EtherCAT: a drive's ESC drops to SAFE-OP+ERROR this many seconds after the first "
        "enable.")] = None,
    al_error_code: Annotated[str, typer.Option(help="EtherCAT: its AL status code.")] = "0x001A",
    fault_drive: Annotated[int, typer.Option(min=0, help="EtherCAT: the drive the timed faults hit.")] = 0,
    live: Annotated[str | None, typer.Option(help=LIVE_HELP)] = None,
    live_rate: Annotated[float, typer.Option(callback=LIVE_RATE, help=LIVE_RATE_HELP)] = 200.0,
) -> None:
    """A simulated robot in its own process, reachable by shared memory, UDP or EtherCAT (for pkmctl rt).

    It prints ``ready`` on stdout once a controller can attach, and its statistics as one JSON line
    on stderr when it stops (Ctrl-C, SIGTERM or --duration).
    """
    if sum(where is not None for where in (shm, udp, ethercat)) != 1:
        raise PkmctlError("give exactly one of --shm NAME, --udp [HOST:]PORT and --ethercat IFACE")
    quiet_compiler()
    from pkmctl.hardware import robot_sim as sim
    from pkmctl.scenario import load_scenario_data, scenario_from_dict
    from pkmctl.telemetry.runfile import parse_formats

    formats = parse_formats(log_format)

    data, notes = load_scenario_data(scenario, set_ or [])
    print_notes(notes)
    faults = {"drop": drop, "delay_ms": delay_ms, "duplicate": duplicate, "reorder": reorder,
              "garbage": garbage}
    remote = udp is not None and not udp.isdigit()
    frames = {"drop": drop_frames, "bad_wkc": bad_wkc, "late": late_frames, "late_us": late_us,
              "drive_fault_after": drive_fault_after,
              "drive_fault_code": _code(drive_fault_code, "--drive-fault-code"),
              "al_error_after": al_error_after, "al_error_code": _code(al_error_code, "--al-error-code"),
              "joint": fault_drive}
    from pkmctl.hardware.ethercat_slave.faults import FrameFaults

    frames = frames if frames != FrameFaults().as_dict() else None  # an EtherCAT option given: serve() checks
    stats = sim.serve(scenario_from_dict(data), shm=shm, udp=udp, allow_remote=remote,
                      q_start=float_list(start, "--start"), watchdog_periods=watchdog, duration=duration,
                      faults=faults, seed=seed, cpu=cpu, rt_priority=rt_priority, busy_wait=busy_wait,
                      ready=lambda address: print("ready", flush=True), log=log,
                      link_down_after=link_down_after, log_formats=formats, ethercat=ethercat,
                      frame_faults=frames, live=live, live_rate=live_rate)
    code = sim.exit_code(stats["stopped_by"])
    if code:
        raise typer.Exit(code)  # stopped cleanly, its statistics (and log) written: not "nothing was written"


def _code(text: str, option: str) -> int:
    """A 16-bit error code given as 0x2310 or 8976 (checked whether or not a fault uses it).

    Parameters
    ----------
    text : str
        The option's value.
    option : str
        The option's name, for the message.
    """
    try:
        code = int(text, 0)
    except ValueError:
        code = -1
    if not 0 < code <= 0xFFFF:
        raise PkmctlError(f"{option} expects a 16-bit error code such as 0x2310, got {text!r}")
    return code
