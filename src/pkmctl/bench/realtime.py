"""The real-time benchmark behind ``pkmctl bench --rt``: how well the runtime keeps a 2 kHz period.

For each transport (``shm``, ``udp`` on loopback; on request ``ethercat``, the virtual EtherCAT
drives of :mod:`pkmctl.hardware.ethercat_slave` on a veth pair in a network namespace the benchmark
makes, as root) and each pacing (**sleep + spin**: sleep until
:attr:`~pkmctl.runtime.session.RuntimeOptions.spin_us` before the deadline, then spin; **busy-wait**:
spin through the whole wait; **SCHED_FIFO**: sleep + spin at a real-time priority, where the system
grants it), it starts the simulated robot (``python -m pkmctl.hardware.robot_sim``) in its own process
on the last CPU, pacing itself the same way, and runs the Table 4 Dual Mode + HGO experiment at 5 G
(:data:`MOTION`), repeated for the asked duration (``trajectory.cycles``), through the runtime's
:class:`~pkmctl.runtime.session.Session` pinned to CPU 0 — the very path ``pkmctl rt`` takes. It
reports, for the experiment's periods (:func:`~pkmctl.runtime.timing.timing_summary`): the wake-up
lateness p50/p99/p99.9/max, the compute time of the compiled period measured around the call, the I/O
time, the missed deadlines (torque written after the robot's next sync) and overruns, the stale reads,
and the robot's own wake-up lateness and missed syncs; beside them, the period's compute inside compiled
code (:func:`pkmctl.bench.loop.period_compute`), the machine (CPUs, kernel, load average before and
after) and its latency floor on each CPU used, measured first (:func:`machine_floor`: how often a
loop that only reads the clock loses its CPU, which bounds what any pacing can achieve there).

The benchmark measures timing, not safety: the supervisor's budgets of stale samples and missed
deadlines and the robot's watchdog are widened (:data:`BENCH_SETS`, :data:`ROBOT_WATCHDOG`) so
that a late machine is measured to the end instead of stopped; every other reflex stays as the
scenario sets it, and a trip is reported.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import time
import uuid

import numpy as np
from numba import njit

from pkmctl.errors import PkmctlError
from pkmctl.runtime.kernel import stream_record
from pkmctl.telemetry.ring import read

__all__ = [
    "BENCH_SETS", "BenchRobot", "DEFAULT_TRANSPORTS", "FIFO_PRIORITY", "FLOOR_SECONDS", "LIVE_ROUNDS",
    "LIVE_TARGET_US", "MOTION", "PACINGS", "PACING_TEXT", "READY_TIMEOUT", "ROBOT_WATCHDOG", "SCENARIO",
    "TABLE_HEADER", "TARGETS", "TRANSPORTS", "cycles_for", "floor_text", "live_comparison", "live_text",
    "machine", "machine_floor", "markdown", "outcome_text", "record_cost", "run", "run_configuration",
    "service_text", "table_rows"
]

TRANSPORTS = ("shm", "udp", "ethercat")
DEFAULT_TRANSPORTS = ("shm", "udp")
"""The transports measured unless others are asked (``ethercat`` needs root)."""
PACINGS = ("sleep", "busy", "fifo")
PACING_TEXT = {"sleep": "sleep + spin", "busy": "busy-wait", "fifo": "SCHED_FIFO, sleep + spin"}
FIFO_PRIORITY = 80
"""The ``SCHED_FIFO`` priority of both processes in the ``fifo`` configurations."""
SCENARIO = "table4_dm"

BENCH_SETS = ("safety.stale_budget=10000000", "safety.stale_run=1000", "safety.late_budget=10000000")
"""Supervisor limits widened for the benchmark, to the schema's bounds: stale samples (in all, and
1000 = 0.5 s in a row) and missed deadlines are counted, not tripped on."""

ROBOT_WATCHDOG = 2000
"""The benchmark robot's watchdog, periods (1 s at 2 kHz): a stalled controller is measured, not
stopped."""

TARGETS = {"compute_us": 5.0, "p99_9_us": 100.0, "missed_per_1e4": 1.0}
"""Targets: the period's own compute ≤ 5 µs; on an idle machine with ``shm``, p99.9 lateness
≤ 100 µs and at most 1 missed deadline in 10⁴ periods."""

LIVE_TARGET_US = 0.2
"""Target: the period's compute with the ring's record at most 0.2 µs more than without."""

READY_TIMEOUT = 180.0
"""Longest wait for the robot process to be ready, s (it loads or compiles its kernels)."""


def machine() -> dict:
    """What the figures were measured on: CPUs, kernel release, Python, load average (1, 5, 15 min)."""
    return {"cpus": os.cpu_count(), "kernel": platform.release(), "machine": platform.machine(),
            "python": platform.python_version(), "loadavg": list(os.getloadavg())}


MOTION = ("trajectory.peak_g=5",)
"""The benchmark's reference: the Table 4 cycle at 5 G instead of 20 G. A timing benchmark must run to
its end: at 20 G, the stale samples and missed deadlines of a loaded machine make the Dual Mode +
HGO loop trip its tracking or speed reflex within seconds (measured), and what is then measured is
the stop, not the pacing."""


def cycles_for(duration: float) -> int:
    """Pick-and-place cycles of the benchmark's reference lasting at least ``duration`` s (at least 1).

    Parameters
    ----------
    duration : float
        The experiment's wanted length, s.
    """
    from pkmctl.scenario import load_scenario

    cycle = load_scenario(SCENARIO, list(MOTION)).trajectory.cycle_time
    return max(1, math.ceil(duration / cycle - 1e-9))


class BenchRobot:
    """The simulated robot in a child process for one configuration, stopped on exit.

    Parameters
    ----------
    transport : str
        ``"shm"``, ``"udp"`` or ``"ethercat"`` (a network namespace with a veth pair is made, and this
        thread enters it for the configuration: the robot process starts in it, the master's socket
        opens in it).
    pacing : str
        One of :data:`PACINGS`: the robot paces itself as the controller does.
    sets : sequence of str
        Scenario overrides.
    cpu : int or None
        The CPU it busy-waits on.
    """

    def __init__(self, transport: str, pacing: str, sets, cpu: int | None):
        self.link = None
        if transport == "ethercat":
            from pkmctl.hardware.ethercat_slave.netns import VirtualLink

            self.link = VirtualLink()
            self.where, self.url = self.link.name, f"ethercat://{self.link.master}"
            place = ["--ethercat", self.link.slave]
        elif transport == "shm":
            self.where = f"pkmbench-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            self.url = f"shm://{self.where}"
            place = ["--shm", self.where]
        else:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            self.where, self.url, place = str(port), f"udp://127.0.0.1:{port}", ["--udp", str(port)]
        self.transport = transport
        pace = {"sleep": [], "busy": ["--busy-wait"], "fifo": ["--rt-priority", str(FIFO_PRIORITY)]}[pacing]
        args = [sys.executable, "-m", "pkmctl.hardware.robot_sim", SCENARIO, *place, *pace,
                "--watchdog", str(ROBOT_WATCHDOG)]
        for item in sets:
            args += ["--set", item]
        if cpu is not None:
            args += ["--cpu", str(cpu)]
        self.args = args
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> BenchRobot:
        import select

        if self.link is not None:
            self._enter_link()
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + READY_TIMEOUT
        while time.monotonic() < deadline:
            if select.select([self.proc.stdout], [], [], 0.2)[0]:
                if self.proc.stdout.readline().strip() == "ready":
                    return self
            if self.proc.poll() is not None:
                break
        err = self._finish()
        self.__exit__()
        raise RuntimeError(f"the simulated robot did not start: {err.strip()[-300:]}")

    def _enter_link(self) -> None:
        from pkmctl.hardware.interface import HardwareError

        if os.geteuid() != 0:
            raise HardwareError("the ethercat configuration makes a network namespace with a veth pair and "
                                "opens raw sockets: run pkmctl bench as root (or see docs/runtime.md, "
                                "EtherCAT, first on the virtual drive)")
        self.link.__enter__()
        self._inside = self.link.entered()
        try:
            self._inside.__enter__()
        except BaseException:
            self.link.__exit__()
            raise

    def stop(self) -> dict:
        """SIGTERM the robot; its exit statistics (the JSON line on its stderr)."""
        err = self._finish()
        for line in reversed(err.strip().splitlines()):
            if line.startswith("{"):
                return json.loads(line)
        return {}

    def _finish(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        if self.link is not None and getattr(self, "_inside", None) is not None:
            inside, self._inside = self._inside, None
            inside.__exit__(None, None, None)
            self.link.__exit__()
        if self.transport == "shm":
            from pkmctl.hardware.protocol import shm_lock_path

            for path in (f"/dev/shm/{self.where}", shm_lock_path(self.where)):
                try:
                    os.unlink(path)
                except FileNotFoundError:
                    pass


def _cpus() -> tuple[int | None, int | None]:
    """(controller CPU, robot CPU): 0 and the last one this process may use, when there are two."""
    allowed = sorted(os.sched_getaffinity(0))
    return (allowed[0], allowed[-1]) if len(allowed) >= 2 else (None, None)


def run_configuration(transport: str, pacing: str, duration: float, live: bool = False) -> dict:
    """One configuration: a robot process and a session against it; the figures (see the module).

    Parameters
    ----------
    transport : str
        ``"shm"``, ``"udp"`` or ``"ethercat"`` (as root: see :class:`BenchRobot`).
    pacing : str
        ``"sleep"`` (sleep + spin), ``"busy"`` (busy-wait) or ``"fifo"`` (``SCHED_FIFO``, sleep + spin).
    duration : float
        Length of the experiment, s (rounded up to whole cycles of the reference).
    live : bool
        Stream it live (:class:`~pkmctl.telemetry.live.LiveStream` on a free loopback port, 200 Hz, no
        viewer): the period writes its record into the ring, the server process reads and publishes.
    """
    from pkmctl.hardware.interface import HardwareError
    from pkmctl.runtime import connect
    from pkmctl.runtime.options import RuntimeOptions
    from pkmctl.runtime.session import EXPERIMENT, Session
    from pkmctl.scenario import load_scenario

    sets = [*MOTION, f"trajectory.cycles={cycles_for(duration)}", *BENCH_SETS]
    scenario = load_scenario(SCENARIO, sets)
    controller_cpu, robot_cpu = _cpus()
    options = RuntimeOptions(busy_wait=pacing == "busy", cpu=controller_cpu, force=True,
                             rt_priority=FIFO_PRIORITY if pacing == "fifo" else None)
    stream = None
    try:
        with _restored(), BenchRobot(transport, pacing, sets, robot_cpu) as robot, _live(live) as stream:
            result = Session(scenario, connect(robot.url, scenario), options,
                             live=stream.open if stream else None).run()
            robot_stats = robot.stop()
            if stream is not None:
                result.timing["telemetry"]["server"] = stream.close()
    except (HardwareError, RuntimeError, PkmctlError) as err:  # a configuration that could not run: said
        return {"transport": transport, "pacing": pacing, "pacing_text": PACING_TEXT[pacing], "live": live,
                "outcome": "failed", "message": str(err), "trip": None, "error": str(err)}
    s = result.session
    exp = np.asarray(s["phase"]) == EXPERIMENT
    return {"transport": transport, "pacing": pacing, "pacing_text": PACING_TEXT[pacing], "live": live,
            "controller_cpu": controller_cpu, "robot_cpu": robot_cpu, "outcome": result.outcome,
            "message": result.message, "trip": result.trip, "warnings": result.warnings,
            "preflight": result.session.meta.get("preflight"),
            **result.timing, "stale_reads": int(np.sum(~np.asarray(s["fresh"][exp], dtype=bool))),
            "robot": {"lateness_us": robot_stats.get("lateness_us"),
                      "missed_syncs": robot_stats.get("missed_syncs"),
                      "periods": robot_stats.get("periods"),
                      "watchdog_trips": robot_stats.get("robot", {}).get("watchdog_trips"),
                      "frame_service_us": robot_stats.get("cyclic_service_us")}}


@contextlib.contextmanager
def _restored():
    """This thread's CPU affinity and scheduling policy put back on leaving.

    A session pins the process to its CPU and, asked to, puts it at a ``SCHED_FIFO`` priority, and
    leaves both set after its run: without this, every later configuration would run at the
    priority of the last ``fifo`` one (a "sleep + spin" run at ``SCHED_FIFO``), and every process it
    starts (the robot, the live stream's server) would inherit it.
    """
    affinity = os.sched_getaffinity(0)
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        os.sched_setaffinity(0, affinity)
        os.sched_setscheduler(0, policy, param)


def _live(live: bool):
    """A live stream on a free loopback port (nobody watching), or nothing."""
    if not live:
        return contextlib.nullcontext()
    from pkmctl.telemetry.live import LiveStream

    return LiveStream("127.0.0.1:0")


LIVE_ROUNDS = 2
"""``--live``: each configuration runs this many times without the stream and with it, alternately."""


def run(duration: float = 60.0, transports=DEFAULT_TRANSPORTS, pacings=PACINGS, progress=None,
        live: bool = False) -> dict:
    """Every configuration asked, and the compiled period's compute; a JSON-ready dict.

    Parameters
    ----------
    duration : float
        Length of each configuration's experiment, s.
    transports, pacings : sequence of str
        Subsets of :data:`TRANSPORTS` and :data:`PACINGS`.
    progress : callable, optional
        ``progress(text)`` before each configuration.
    live : bool
        Run each configuration :data:`LIVE_ROUNDS` times without the live stream and with it,
        alternately, and compare (:func:`live_comparison`); measure the record's own cost in compiled
        code (:func:`record_cost`).
    """
    from pkmctl.bench.loop import period_compute

    report = {"what": "pkmctl rt against the simulated robot, Table 4 DM + HGO at 5 G, 2 kHz",
              "motion": list(MOTION),
              "duration_s": float(duration), "cycles": cycles_for(duration), "machine_before": machine(),
              "safety_overrides": list(BENCH_SETS), "robot_watchdog_periods": ROBOT_WATCHDOG,
              "targets": dict(TARGETS), "floor": machine_floor(duration, progress), "runs": []}
    for transport in transports:
        for pacing in pacings:
            for streamed in (False, True) * LIVE_ROUNDS if live else (False,):
                if progress is not None:
                    with_live = ", live stream" if streamed else ""
                    progress(f"{transport}, {PACING_TEXT[pacing]}{with_live}: {duration:g} s at 2 kHz")
                report["runs"].append(run_configuration(transport, pacing, duration, streamed))
    report["kernel_compute"] = period_compute()
    if live:
        report["record_cost"] = record_cost()
        report["live"] = live_comparison(report["runs"])
    report["machine_after"] = machine()
    return report


def live_comparison(runs: list[dict]) -> list[dict]:
    """Per configuration, the runs with the live stream against those without: the medians of their
    compute p50 and p99.9 and of their lateness p99.9 (µs), the spread of the runs without (max − min),
    the records dropped by a full ring and the records the server read. Only the runs that completed
    are compared (one a reflex stopped after a few periods measured its start, not the loop); those
    that did not are counted.

    Parameters
    ----------
    runs : list of dict
        The runs of :func:`run` (``live`` True and False, alternately).
    """
    out = []
    for key in dict.fromkeys((r["transport"], r["pacing"]) for r in runs):
        group = [r for r in runs if (r["transport"], r["pacing"]) == key]
        stopped = [sum(r["live"] is flag and r["outcome"] != "completed" for r in group)
                   for flag in (False, True)]
        off, on = ([r for r in group if r["live"] is flag and r["outcome"] == "completed"]
                   for flag in (False, True))
        if not off or not on:
            out.append({"transport": key[0], "pacing": key[1], "runs_without": len(off), "runs_with": len(on),
                        "not_completed": stopped})
            continue

        def med(rs, what, stat):
            return float(np.median([r[what][stat] for r in rs]))

        tel = [r["telemetry"] for r in on]
        out.append({
            "transport": key[0], "pacing": key[1], "runs_without": len(off), "runs_with": len(on),
            "not_completed": stopped,
            "compute_p50_us": [med(off, "compute", "p50_us"), med(on, "compute", "p50_us")],
            "compute_p99_9_us": [med(off, "compute", "p99_9_us"), med(on, "compute", "p99_9_us")],
            "compute_p50_difference_us": med(on, "compute", "p50_us") - med(off, "compute", "p50_us"),
            "lateness_p99_9_us": [med(off, "lateness", "p99_9_us"), med(on, "lateness", "p99_9_us")],
            "lateness_p99_9_spread_without_us": float(np.ptp([r["lateness"]["p99_9_us"] for r in off])),
            "missed_deadlines": [[r["missed_deadlines"] for r in off], [r["missed_deadlines"] for r in on]],
            "records": [t["published"] for t in tel], "dropped": [t["dropped"] for t in tel],
            "server_read": [(t.get("server") or {}).get("read") for t in tel],
        })
    return out


def record_cost(records: int = 1 << 20, repeats: int = 7) -> dict:
    """The period's record (:func:`pkmctl.runtime.kernel.stream_record`) alone, in compiled code, ns:
    written into a ring emptied between batches (outside the timing), and into the off ring; the
    medians of ``repeats`` alternated batches of ``records`` records.

    Parameters
    ----------
    records : int
        Records per batch.
    repeats : int
        Batches of each kind.
    """
    from pkmctl.runtime.kernel import record_signals
    from pkmctl.telemetry import ring as ringbuf

    n, m, wo, wc = 2, 2, 9, 2  # Table 4 DM + HGO: the HGO's and the Dual Mode's logged states
    where = record_signals(n, m, wo, wc)
    words = 1 + sum(1 if w is None else w for _, w in where.values())
    ring = ringbuf.Ring.create(words, {"kind": "bench"}, layout=(wo, wc))
    try:
        out = np.empty((ring.capacity, words))
        args = (np.zeros(4), np.ones(n), np.ones(n), np.ones(n), np.ones(n), np.ones(3 * n + 3 * m),
                np.ones(wo), np.ones(wc))
        _records(ring.array, True, out, 16, *args)
        _records(ringbuf.off(), False, out, 16, *args)
        times = {"ring": [], "off": []}
        for _ in range(repeats):
            for kind, block in (("ring", ring.array), ("off", ringbuf.off())):
                t0 = time.perf_counter()
                _records(block, kind == "ring", out, records, *args)
                times[kind].append(1e9 * (time.perf_counter() - t0) / records)
        dropped = ring.counts()["dropped"]
    finally:
        ring.close()
    ring_ns, off_ns = float(np.median(times["ring"])), float(np.median(times["off"]))
    return {"ring_ns": ring_ns, "off_ns": off_ns, "difference_ns": ring_ns - off_ns, "records": records,
            "repeats": repeats, "dropped": dropped, "what": "one period's record, compiled; the reader's "
            "copies between batches of a full ring included (an upper bound)"}


@njit(cache=True)
def _records(ring, drain, out, count, facts, qm, vhat, tau_cmd, tau_out, ref, ostate, cstate):
    """``count`` period records into ``ring``, emptied every ``out.shape[0]`` records if ``drain``."""
    cap = out.shape[0]
    for k in range(count):
        if drain and k % cap == 0:
            read(ring, out)
        stream_record(ring, k, k, True, 0.0, facts, qm, vhat, tau_cmd, tau_out, ref, ostate.shape[0],
                      ostate, cstate.shape[0], cstate)
    return count


FLOOR_SECONDS = 10.0
"""Longest measurement of the machine's latency floor per CPU, s."""


def machine_floor(duration: float, progress=None) -> list[dict]:
    """The latency floor (:func:`pkmctl.runtime.latency.spin_floor`) of the controller's and the
    robot's CPUs, each measured alone for ``min(duration, FLOOR_SECONDS)`` s before the runs.

    Parameters
    ----------
    duration : float
        Length of each configuration's experiment, s (bounds each CPU's measurement).
    progress : callable, optional
        ``progress(text)`` before each CPU's measurement.

    Returns
    -------
    list of dict
        One :func:`~pkmctl.runtime.latency.spin_floor` result per CPU (one, None, when the process
        may use a single CPU).
    """
    from pkmctl.runtime.latency import spin_floor

    seconds = min(duration, FLOOR_SECONDS)
    out = []
    for cpu in dict.fromkeys(_cpus()):
        if progress is not None:
            where = "" if cpu is None else f" on CPU {cpu}"
            progress(f"the machine's latency floor{where}: {seconds:g} s of clock reads")
        out.append(spin_floor(seconds, cpu))
    return out


def _us(value) -> str:
    return "–" if value is None else f"{value:.0f}" if value >= 10 else f"{value:.1f}"


TABLE_HEADER = ["robot", "pacing", "periods", "missed", "missed / 10⁴", "lateness p50 µs", "p99 µs",
                "p99.9 µs", "max µs", "compute p50 µs", "compute p99.9 µs", "I/O p99.9 µs", "stale reads",
                "robot p99.9 µs", "outcome"]


def outcome_text(r: dict) -> str:
    """A configuration's outcome with its reason: the reflex latched first and when, the category 0
    switch if any, or the error that kept it from running.

    Parameters
    ----------
    r : dict
        One run of :func:`run`'s report.
    """
    if "error" in r:
        return f"failed: {r['error']}"
    trip = r.get("trip")
    if not trip:
        return r["outcome"]
    text = f"{r['outcome']} ({trip['reason']} at {trip['t']:.3f} s"
    off = trip.get("torque_off")
    if off:
        text += f", then torque off: {off['reason']}"
    return text + ")"


def table_rows(report: dict) -> list[list[str]]:
    """One row per configuration of :func:`run`'s report (the columns of :data:`TABLE_HEADER`).

    Parameters
    ----------
    report : dict
        What :func:`run` returned; its ``runs`` make the rows (a failed one: dashes and its error).
    """
    rows = []
    for r in report["runs"]:
        pacing = r["pacing_text"] + (" + live" if r.get("live") else "")
        if "error" in r:
            rows.append([r["transport"], pacing, *["–"] * (len(TABLE_HEADER) - 3), outcome_text(r)])
            continue
        lat, comp, io = r["lateness"], r["compute"], r["io"]
        robot = (r["robot"].get("lateness_us") or {}).get("p99.9")
        rows.append([r["transport"], pacing, str(r["periods"]), str(r["missed_deadlines"]),
                     f"{r['missed_per_1e4']:.1f}", _us(lat["p50_us"]), _us(lat["p99_us"]),
                     _us(lat["p99_9_us"]), _us(lat["max_us"]), _us(comp["p50_us"]), _us(comp["p99_9_us"]),
                     _us(io["p99_9_us"]), str(r["stale_reads"]), _us(robot), outcome_text(r)])
    return rows


def markdown(report: dict) -> str:
    """The report as Markdown: the machine, the table, the compiled compute.

    Parameters
    ----------
    report : dict
        What :func:`run` returned.
    """
    from pkmctl.output import markdown_table

    before, after = report["machine_before"], report["machine_after"]
    load = ", ".join(f"{v:.2f}" for v in before["loadavg"])
    kernel = report["kernel_compute"]["per_period_ns_median"] / 1e3
    return (f"Machine: {before['cpus']} CPUs, kernel {before['kernel']} ({before['machine']}), Python "
            f"{before['python']}; load average {load} before, "
            f"{', '.join(f'{v:.2f}' for v in after['loadavg'])} after (1, 5, 15 min).\n\n"
            f"{report['duration_s']:g} s per configuration ({report['cycles']} cycles of the Table 4 "
            "reference at 5 G), controller and robot each on its own CPU.\n\n"
            + markdown_table(TABLE_HEADER, table_rows(report))
            + f"\nCompiled period (observer + controller + supervisor): {kernel:.2f} µs "
            f"(target ≤ {TARGETS['compute_us']:g} µs).\n\n" + service_text(report) + live_text(report)
            + floor_text(report["floor"]))


def service_text(report: dict) -> str:
    """How fast the virtual EtherCAT drives answered a cycle's frame, per ``ethercat`` run (Markdown).

    Parameters
    ----------
    report : dict
        What :func:`run` returned (empty text without an ``ethercat`` run that reported its frames).
    """
    lines = []
    for r in report["runs"]:
        s = (r.get("robot") or {}).get("frame_service_us")
        if r["transport"] == "ethercat" and s:
            lines.append(f"* {r['pacing_text']}: p50 {_us(s['p50'])} µs, p99 {_us(s['p99'])} µs, max "
                         f"{_us(s['max'])} µs over {s['frames']} frames.")
    if not lines:
        return ""
    return ("Virtual EtherCAT drives, a cycle's frame from its arrival to the reply sent "
            "(`pkmctl.hardware.ethercat_slave`):\n\n" + "\n".join(lines) + "\n\n")


def live_text(report: dict) -> str:
    """The live stream's comparison as Markdown (empty without ``--live``).

    Parameters
    ----------
    report : dict
        What :func:`run` returned; with ``live``, its ``record_cost`` and ``live`` entries are shown.
    """
    if "live" not in report:
        return ""
    cost = report["record_cost"]
    lines = [f"Live stream ({LIVE_ROUNDS} runs without and with it per configuration, alternately; 200 Hz "
             f"on loopback, no viewer). The record alone, compiled: {cost['ring_ns']:.0f} ns into a ring, "
             f"{cost['off_ns']:.0f} ns into the off ring: {cost['difference_ns']:.0f} ns more (target "
             f"≤ {LIVE_TARGET_US * 1e3:.0f} ns).\n"]
    for c in report["live"]:
        what = f"* {c['transport']}, {PACING_TEXT[c['pacing']]}"
        stopped = "" if not any(c["not_completed"]) else (
            f" (not completed, left out: {c['not_completed'][0]} without, {c['not_completed'][1]} with)")
        if "compute_p50_us" not in c:
            lines.append(f"{what}: not compared: {c['runs_without']} runs without and {c['runs_with']} with "
                         f"the stream completed{stopped}.")
            continue
        (c0, c1), (l0, l1) = c["compute_p50_us"], c["lateness_p99_9_us"]
        lines.append(f"{what}: {c['runs_without']} and {c['runs_with']} runs{stopped}, compute p50 {c0:.2f} "
                     f"→ {c1:.2f} µs ({c['compute_p50_difference_us']:+.2f} µs), lateness p99.9 {l0:.0f} → "
                     f"{l1:.0f} µs (spread of the runs without: "
                     f"{c['lateness_p99_9_spread_without_us']:.0f} µs), "
                     f"missed {c['missed_deadlines'][0]} → {c['missed_deadlines'][1]}; records "
                     f"{c['records']}, dropped {c['dropped']}, read by the server {c['server_read']}.")
    return "\n".join(lines) + "\n\n"


def floor_text(floor: list[dict]) -> str:
    """The machine's latency floor as Markdown (one line per CPU measured).

    Parameters
    ----------
    floor : list of dict
        :func:`machine_floor`'s results.
    """
    lines = []
    for f in floor:
        g = f["gaps_over_us"]
        where = "its CPU" if f["cpu"] is None else f"CPU {f['cpu']}"
        lines.append(f"* {where}, {f['duration_s']:.0f} s: gaps ≥ 100 µs {g['100']['per_1e4_periods']:.1f} "
                     f"per 10⁴ periods ({g['100']['count']}), ≥ 500 µs {g['500']['count']}, ≥ 1 ms "
                     f"{g['1000']['count']}; longest {f['max_gap_us']:.0f} µs.")
    return ("Machine floor: a compiled loop that only reads the clock, alone on an idle CPU, was interrupted "
            "(`pkmctl.runtime.latency`):\n\n" + "\n".join(lines) + "\n")
