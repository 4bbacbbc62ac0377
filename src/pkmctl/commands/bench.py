"""``pkmctl bench``: the compiled closed loop's speed and batch throughput (:mod:`pkmctl.bench.loop`), and
with ``--rt`` the real-time runtime's timing against the simulated robot (:mod:`pkmctl.bench.realtime`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import console, number, say
from pkmctl.errors import PkmctlError

__all__ = ["BATCH_MODES", "ORDER", "bench", "register"]

ORDER = 90
"""Near the end of ``pkmctl --help``."""

BATCH_MODES = ("serial", "prange", "processes", "dask")


def register(app: typer.Typer) -> None:
    """Add ``bench`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(bench)


def _choices(text: str, allowed: tuple, option: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    for v in values:
        if v not in allowed:
            raise PkmctlError(f"{option}: unknown value {v!r} (known: {', '.join(allowed)})")
    if not values:
        raise PkmctlError(f"{option} needs at least one of {', '.join(allowed)}")
    return values


def bench(
    json_: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
    repeats: Annotated[int, typer.Option(min=3, help="Timed runs (the median is reported).")] = 15,
    no_compile: Annotated[bool, typer.Option(
        "--no-compile", help="Skip the cold/warm compile-time measurement.")] = False,
    batch_runs: Annotated[int, typer.Option(
        min=0, help="Runs of the batch-throughput Monte Carlo (0 skips it).")] = 2000,
    modes: Annotated[str, typer.Option(
        help="Batch modes, comma-separated: serial, prange, processes, dask.")] = (
        "serial,prange,processes,dask"),
    rt: Annotated[bool, typer.Option(
        "--rt", help="Instead: time the real-time runtime at 2 kHz against the simulated robot "
        "(shm and udp; sleep + spin, busy-wait and SCHED_FIFO pacing).")] = False,
    logs: Annotated[bool, typer.Option(
        "--logs", help="Instead: time writing and reading the logs (.npz, .mcap) of a --duration run, "
        "simulated and on the local robot.")] = False,
    duration: Annotated[float, typer.Option(
        callback=number(min=0.1, max=3600.0, unit="s"),
        help="--rt: seconds per configuration; --logs: the run's length.")] = 60.0,
    transports: Annotated[str, typer.Option(
        help="--rt: robots, comma-separated: shm, udp, ethercat (root: a veth pair in a network "
        "namespace).")] = "shm,udp",
    pacing: Annotated[str, typer.Option(
        help="--rt: pacings, comma-separated: sleep (sleep + spin), busy (busy-wait), fifo (SCHED_FIFO, "
        "sleep + spin).")] = "sleep,busy,fifo",
    live: Annotated[bool, typer.Option(
        "--live", help="--rt: run each configuration without and with the live stream, alternately, and "
        "compare the period's compute and lateness.")] = False,
    out: Annotated[Path, typer.Option(
        help="--rt: output folder (rt_timing.json, rt_timing.md); --logs: (logs.json, logs.md).")] = Path(
        "bench"),
) -> None:
    """Measure the compiled closed loop (µs per period, integration error, compile time) and batches;
    with --rt, the real-time runtime's lateness, missed deadlines and compute time."""
    from pkmctl.commands.runtime import quiet_compiler

    quiet_compiler()
    from pkmctl.compile_cache import kernels_cached

    _check_choices(rt, logs, transports, pacing, modes)  # bad input: before anything
    if not kernels_cached():
        say("pkmctl: bench: compiling the kernels for this version of the sources first (once; 1–3 minutes "
            "on 2 cores)")
    if rt:
        _bench_rt(duration, transports, pacing, out, json_, live)
        return
    if logs:
        _bench_logs(duration, out, json_)
        return
    from pkmctl.bench import loop as benchmarks

    batch_modes = _choices(modes, BATCH_MODES, "--modes") if batch_runs else []
    _step("the Table 4 DM + HGO closed loop: per period, simulate(), integration error"
          + ("" if no_compile else ", and the compile time (a fresh process compiles every kernel into an "
                                   "empty cache: a minute or two)"))
    with console.status("benchmarking the Table 4 DM + HGO closed loop"):
        res = benchmarks.run(repeats=repeats, compile_check=not no_compile)
    res["batch"] = []
    for mode in sorted(batch_modes, key=benchmarks.FORKING_FIRST.index):
        if mode == "dask":
            try:
                import distributed  # noqa: F401
            except ImportError:
                res["batch"].append({"mode": "dask", "skipped": "pip install 'pkmctl[distributed]'"})
                continue
        _step(f"batch throughput: {batch_runs} Table 4 runs, {mode}")
        with console.status(f"batch throughput: {batch_runs} Table 4 runs, {mode}"):
            res["batch"].append(benchmarks.batch_throughput(batch_runs, mode))
    res["loop_cost_us"] = res["per_period_us_median"]
    if res["batch"]:  # the ratios' loop cost: the lower median, before or after the batches
        res["per_period_us_after_batches"] = benchmarks.loop_cost_us(repeats)
        res["loop_cost_us"] = min(res["per_period_us_median"], res["per_period_us_after_batches"])
        res["wall_efficiency"] = benchmarks.wall_efficiency(res["batch"], res["loop_cost_us"])
    if json_:
        print(json.dumps(res, indent=2))
        return
    _print_loop(res)


def _step(text: str) -> None:
    """One line per benchmark as it starts (a terminal shows a spinner beside it too)."""
    say(f"pkmctl: bench: {text}")


def _print_loop(res: dict) -> None:
    say(f"closed loop: {res['per_period_us_median']:.2f} µs per period (median of {res['repeats']}), "
        f"{res['loop_ms_median']:.2f} ms for {res['periods']} periods")
    say(f"simulate(): {res['simulate_ms_median']:.2f} ms (reference, loop, DGM, Run)")
    say(f"integration: {res['substeps']} RK4 substep(s), error {res['integration_error_rad']:.2e} rad vs "
        "256 substeps")
    if "cold_cache_s" in res:
        say(f"compile: {res['cold_cache_s']:.1f} s cold cache, {res['warm_cache_s']:.2f} s warm cache "
            "(fresh process, import + one simulation)")
    if "per_period_us_after_batches" in res:
        say(f"closed loop after the batches: {res['per_period_us_after_batches']:.2f} µs per period; the "
            f"ratios below divide by the lower median, {res['loop_cost_us']:.2f} µs")
    for b in res["batch"]:
        if "skipped" in b:
            say(f"batch {b['mode']}: skipped ({b['skipped']})")
            continue
        say(f"batch {b['mode']}: {b['runs']} Table 4 runs in {b['seconds']:.1f} s = "
            f"{b['periods_per_s'] / 1e3:.0f} k periods/s, peak RSS {b['peak_rss_MiB']:.0f} MiB, workers "
            f"{b['workers']}")
        if "steady_periods_per_s" in b:
            limit = b["cores_used"] / (1e-6 * res["loop_cost_us"])
            say(f"  once running: {b['steady_periods_per_s'] / 1e3:.0f} k periods/s = "
                f"{b['steady_periods_per_s'] / limit:.2f} of {b['cores_used']} core(s) / loop cost; "
                f"start-up {b['start_up_s']:.1f} s, outputs {b['outputs_s']:.1f} s")
    eff = res.get("wall_efficiency", {})
    if eff:
        say(f"processes, wall clock with start-up and outputs: {eff['of_loop_cost']:.2f} of cores / loop cost"
            + (f"; {eff['of_serial']:.2f} of cores × the serial mode (speed-up / cores)" if "of_serial" in eff
               else ""))


def _check_choices(rt: bool, logs: bool, transports: str, pacing: str, modes: str) -> None:
    """Refuse ``--rt`` with ``--logs`` (each is instead of the loop's benchmark, and of the other), and
    an unknown transport, pacing or batch mode whether or not this run uses it, in one line, before
    compiling or running."""
    if rt and logs:
        raise PkmctlError("--rt and --logs are two different benchmarks: give one of them")
    from pkmctl.bench import realtime as rt_bench

    _choices(transports, rt_bench.TRANSPORTS, "--transports")
    _choices(pacing, rt_bench.PACINGS, "--pacing")
    _choices(modes, BATCH_MODES, "--modes")


def _bench_rt(duration: float, transports: str, pacing: str, out: Path, json_: bool, live: bool) -> None:
    from pkmctl.bench import realtime as rt_bench
    from pkmctl.output import staged_output, write_json

    chosen = _choices(transports, rt_bench.TRANSPORTS, "--transports")
    pacings = _choices(pacing, rt_bench.PACINGS, "--pacing")
    with staged_output(out) as stage:
        report = rt_bench.run(duration, chosen, pacings, progress=lambda text: say(f"pkmctl: bench: {text}"),
                              live=live)
        write_json(stage / "rt_timing.json", report)
        text = rt_bench.markdown(report)
        (stage / "rt_timing.md").write_text(text, encoding="utf-8")
    if json_:
        print(json.dumps(report, indent=2))
    else:
        print(text)
    say(f"wrote {out / 'rt_timing.json'} and {out / 'rt_timing.md'}")


def _bench_logs(duration: float, out: Path, json_: bool) -> None:
    from pkmctl.bench import logs as log_bench
    from pkmctl.output import staged_output, write_json
    from pkmctl.telemetry.runfile import parse_formats

    parse_formats("mcap")  # the telemetry extra, before the runs
    with staged_output(out) as stage:
        report = log_bench.run(duration, progress=lambda text: say(f"pkmctl: bench: {text}"))
        write_json(stage / "logs.json", report)
        text = log_bench.markdown(report)
        (stage / "logs.md").write_text(text, encoding="utf-8")
    print(json.dumps(report, indent=2) if json_ else text)
    say(f"wrote {out / 'logs.json'} and {out / 'logs.md'}")
