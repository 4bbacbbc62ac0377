"""``pkmctl bench --logs``: how long writing and reading a long run's logs takes, and how large they are.

A Table 4 DM + HGO run of ``duration`` seconds at 2 kHz is made twice: simulated
(:func:`pkmctl.loop.simulate`, the truth included), and on the ``local`` robot by the real-time
session (unpaced: the experiment's Run with its timing, and the whole session's log). Each log is
written as ``.npz`` and as ``.mcap`` with each compression, ``repeats`` times (the median is
reported, with the file's size), and read back through :func:`pkmctl.telemetry.runfile.read_log`.
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

__all__ = ["run", "markdown"]


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _logs(duration: float) -> dict:
    from pkmctl.hardware.local import LocalRobot
    from pkmctl.loop import simulate
    from pkmctl.runtime.options import RuntimeOptions
    from pkmctl.runtime.session import Session
    from pkmctl.scenario import load_scenario

    base = load_scenario("table4_dm")
    cycles = max(1, math.ceil(duration / base.trajectory.cycle_time - 1e-9))
    sc = load_scenario("table4_dm", [f"trajectory.cycles={cycles}"])
    result = Session(sc, LocalRobot(sc), RuntimeOptions(preflight=0.0)).run()
    return {
        "simulation": simulate(sc),
        "robot experiment": result.experiment,
        "robot session": result.session,
    }


def run(duration: float = 60.0, repeats: int = 3, progress=None) -> dict:
    """Measure the logs of a ``duration``-second run (module docstring).

    Parameters
    ----------
    duration : float
        Length of the run, s (whole Table 4 cycles, at least one).
    repeats : int
        Timed writes and reads of each file (the median is reported).
    progress : callable, optional
        ``progress(text)`` before each step.

    Returns
    -------
    dict
        ``duration_s``, ``samples`` and ``files``: per log and format, the write and read medians (s),
        the size (MB) and the messages of an MCAP file.
    """
    from pkmctl.telemetry.mcap_log import LogData
    from pkmctl.telemetry.runfile import read_log, save_log

    say = progress or (lambda text: None)
    say(f"making a {duration:g} s run, simulated and on the local robot")
    logs = _logs(duration)
    files = []
    with tempfile.TemporaryDirectory(prefix="pkmctl-bench-logs-") as tmp:
        for name, run_ in logs.items():
            log = LogData(run_.signals, run_.meta_json(), "run")
            for fmt, compression in (
                ("npz", "zip deflate"),
                ("mcap", "zstd"),
                ("mcap", "lz4"),
                ("mcap", "none"),
            ):
                say(f"{name}: {fmt} ({compression})")
                path = Path(tmp) / f"log.{fmt}"
                how = compression if fmt == "mcap" else "zstd"
                write = _median_s(partial(save_log, log, path, (fmt,), compression=how), repeats)
                read = _median_s(partial(read_log, path), repeats)
                files.append(
                    {
                        "log": name,
                        "format": fmt,
                        "compression": compression,
                        "samples": int(run_["t"].size),
                        "signals": len(run_.signals),
                        "write_s": write,
                        "read_s": read,
                        "size_MB": os.path.getsize(path) / 1e6,
                    }
                )
    return {
        "duration_s": duration,
        "repeats": repeats,
        "files": files,
        "cpus": os.cpu_count(),
        "load_average": os.getloadavg(),
    }


def markdown(report: dict) -> str:
    """The measurements as a Markdown table.

    Parameters
    ----------
    report : dict
        What :func:`run` returned (``duration_s``, ``repeats``, ``files``, ``cpus``, ``load_average``).
    """
    from pkmctl.output import markdown_table

    rows = [
        [
            f["log"],
            f["samples"],
            f["signals"],
            f"{f['format']} ({f['compression']})",
            f"{f['write_s']:.2f}",
            f"{f['read_s']:.2f}",
            f"{f['size_MB']:.1f}",
        ]
        for f in report["files"]
    ]
    head = ["log", "samples", "signals", "format", "write s (median)", "read s (median)", "size MB"]
    load = ", ".join(f"{v:.1f}" for v in report["load_average"])
    return (
        f"Logs of a {report['duration_s']:g} s run at 2 kHz, {report['repeats']} writes and reads each, "
        f"{report['cpus']} CPUs, load average {load} when it ended:\n\n" + markdown_table(head, rows)
    )
