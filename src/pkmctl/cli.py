"""The ``pkmctl`` command: reproduce the paper, run and sweep scenarios, tune, benchmark.

Bad input (unknown key, unreachable trajectory, diverging run, bad option, unwritable folder)
prints one line on stderr and exits with code 2; Ctrl-C exits with code 130; nothing half-written
is left in ``--out`` and nothing is written outside it.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn

from pkmctl.commands import COMMANDS
from pkmctl.commands.common import (
    LIVE_RATE,
    LIVE_RATE_HELP,
    LOG_FORMAT_HELP,
    SATURATION_WARNING,
    SCENARIO_HELP,
    SEED,
    SET_HELP,
    TLS_CA,
    TLS_CERT,
    TLS_KEY,
    WITH_HELP,
    console,
    live_stream,
    print_notes,
    progress_bar,
    say,
    tls_settings,
)
from pkmctl.errors import INTERRUPTED, PkmctlError
from pkmctl.experiments import EXPERIMENTS

__all__ = ["app", "keys", "main", "refuse_empty_values", "report", "reproduce", "run", "stability", "sweep"]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None,
                  help="Control of parallel kinematic manipulators at very high accelerations.")
def _g(value: float) -> str:
    return f"{value:.3g}"


def _pair(values: list) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in values) + "]"


@app.command()
def reproduce(
    experiment: Annotated[str, typer.Argument(
        help="Experiment: " + ", ".join(EXPERIMENTS) + ", or all (every one, and the report).")] = "all",
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
) -> None:
    """Reproduce the paper: tables (Markdown, CSV), metrics (JSON), figures (PNG), report (all)."""
    from pkmctl.experiments import report
    from pkmctl.output import staged_output

    names = list(EXPERIMENTS) if experiment == "all" else [experiment]
    for name in names:
        if name not in EXPERIMENTS:
            raise PkmctlError(f"unknown experiment {name!r} (known: {', '.join(EXPERIMENTS)}, all)")
    written = []
    with staged_output(out) as stage, progress_bar() as bar:
        task = bar.add_task("starting", total=sum(EXPERIMENTS[n].steps for n in names))

        def step(description: str) -> None:
            bar.update(task, description=description)
            bar.advance(task)

        start = time.perf_counter()
        for i, name in enumerate(names, 1):
            written += EXPERIMENTS[name].run(stage, step)
            if not console.is_terminal:  # a CI log or a pipe: one line per finished experiment
                elapsed = time.perf_counter() - start
                say(f"pkmctl: reproduce: {name} done ({i} of {len(names)}, {elapsed:.0f} s so far)")
        if experiment == "all":
            written += report.write(stage)
        bar.update(task, description="done")
    for path in written:
        say(f"wrote {out / path.name}")


def _summary(name: str, metrics: dict, out: Path) -> str:
    m = metrics["measured"]
    peaks = m["error_peaks_mm"]
    axes = ", ".join(f"{ax} {_pair(v)}" for ax, v in peaks.items())
    rms = ", ".join(f"{ax} {v:.2f}" for ax, v in m["rms_mm"].items())
    tau = max(metrics["peak_abs_torque_Nm"])
    supervisor = metrics["supervisor"]
    said = "" if not supervisor["tripped"] else f"; supervisor ({supervisor['mode']}): {supervisor['text']}"
    return (f"{name}: error peaks {axes} mm; RMS {rms} mm; peak |τ| {tau:.1f} N·m{said}; "
            f"results in {out}/")


def _warn_saturation(metrics: dict, limit: float) -> None:
    sat = metrics["saturation"]
    worst = max(sat["fraction"])
    if worst > SATURATION_WARNING:
        say(f"pkmctl: warning: the torque was saturated {100 * worst:.0f} % of the time (largest "
            f"command {max(sat['peak_command_Nm']):.0f} N·m against plant.tau_max = {limit:g} N·m)")


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help=SCENARIO_HELP)],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    with_: Annotated[list[Path] | None, typer.Option("--with", help=WITH_HELP)] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON on stdout.")] = False,
    log_format: Annotated[str, typer.Option(help=LOG_FORMAT_HELP)] = "npz",
    live: Annotated[str | None, typer.Option(
        help="Then play the run back at real time on a live stream (Foxglove WebSocket) on [HOST:]PORT, "
             "for a demonstration; 127.0.0.1 unless HOST is given (see docs/runs.md).")] = None,
    live_rate: Annotated[float, typer.Option(callback=LIVE_RATE, help=LIVE_RATE_HELP)] = 200.0,
) -> None:
    """Run one scenario; write its signals (.npz, .mcap), metrics (JSON), scenario (TOML) and figures."""
    from pkmctl.output import finite_json, staged_output, write_json
    from pkmctl.scenario import load_scenario_data, scenario_from_dict
    from pkmctl.simulation import simulate
    from pkmctl.telemetry.runfile import parse_formats, save_run

    formats = parse_formats(log_format)
    data, notes = load_scenario_data(scenario, set_ or [], with_ or [])
    print_notes(notes)
    sc = scenario_from_dict(data)
    with live_stream(live, live_rate, lambda text: say(f"pkmctl: warning: {text}")) as stream:
        result = simulate(sc)
        if stream is not None:
            from pkmctl.telemetry.live import play

            counts = play(result, stream)
            say(f"pkmctl: live stream: {counts['published']} records played at real time, "
                f"{counts['dropped']} dropped (ring full)")
    metrics = result.metrics()
    from pkmctl import figures  # matplotlib: once the run succeeded

    with staged_output(out) as stage:
        save_run(result, stage / f"{sc.name}.npz", formats)
        write_json(stage / f"{sc.name}_metrics.json", metrics)
        (stage / f"{sc.name}_scenario.toml").write_text(sc.to_toml(), encoding="utf-8")
        figures.error_figure({sc.name: result}, stage / f"{sc.name}_errors", sc.name)
        figures.torque_figure({sc.name: result}, stage / f"{sc.name}_torques", sc.name)
    _warn_saturation(metrics, sc.plant.tau_max)
    if json_:
        print(json.dumps(finite_json(metrics), indent=2, allow_nan=False))
    else:
        say(_summary(sc.name, metrics, out))


@app.command()
def sweep(
    scenario: Annotated[str, typer.Argument(help="Base scenario: " + SCENARIO_HELP[10:])],
    out: Annotated[Path, typer.Option(help="Output folder (rerun the same command to resume).")] = Path(
        "sweep"),
    grid: Annotated[list[str] | None, typer.Option(
        help="section.key=v1,v2,... or section.key=start:stop:count (repeatable; product).")] = None,
    sample: Annotated[list[str] | None, typer.Option(
        help="section.key=uniform(a,b) or section.key=normal(m,s) (repeatable; Monte Carlo).")] = None,
    n: Annotated[int, typer.Option(min=1, help="Monte Carlo draws per grid point.")] = 100,
    seed: Annotated[int, typer.Option(callback=SEED, help="Seed of the Monte Carlo draws.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes.")] = os.cpu_count() or 1,
    scheduler: Annotated[str | None, typer.Option(
        help="Dask scheduler, tcp://HOST:PORT or tls://HOST:PORT, instead of local processes.")] = None,
    tls_ca_file: Annotated[str | None, typer.Option(help=TLS_CA)] = None,
    tls_cert: Annotated[str | None, typer.Option(help=TLS_CERT)] = None,
    tls_key: Annotated[str | None, typer.Option(help=TLS_KEY)] = None,
    keep_signals: Annotated[bool, typer.Option(help="Also save every run's signals (.npz).")] = False,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    with_: Annotated[list[Path] | None, typer.Option("--with", help=WITH_HELP)] = None,
) -> None:
    """Sweep parameters or sample them (Monte Carlo); one row per run in DIR/sweep.parquet."""
    from rich.progress import MofNCompleteColumn, TimeRemainingColumn

    from pkmctl import sweep as sweeps
    from pkmctl.scenario import load_scenario_data

    base, notes = load_scenario_data(scenario, set_ or [], with_ or [])
    print_notes(notes)
    spec = sweeps.SweepSpec([sweeps.parse_grid(g) for g in grid or []],
                            [sweeps.parse_sample(s) for s in sample or []],
                            n if sample else 1, seed)
    bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), console=console,
                   disable=not console.is_terminal)
    start = time.perf_counter()
    state = {"first": None}

    def progress(done: int, total: int) -> None:
        if state["first"] is None:
            state["first"] = done
            state["task"] = bar.add_task("sweep", total=total, rate="")
        elapsed = time.perf_counter() - start
        rate = (done - state["first"]) / elapsed if elapsed > 0 else 0.0
        bar.update(state["task"], completed=done, rate=f"{rate:.0f} runs/s")

    try:
        with bar:
            result = sweeps.run_sweep(base, spec, out, workers=workers, scheduler=scheduler,
                                      tls=tls_settings(tls_ca_file, tls_cert, tls_key),
                                      keep_signals=keep_signals, progress=progress)
    except KeyboardInterrupt:
        _stopped(out, spec, "interrupted")
        sys.exit(130)
    except PkmctlError:
        raise  # before any run: one line, exit 2
    except Exception as err:  # a killed worker, a lost cluster: the finished runs are saved
        _stopped(out, spec, f"sweep stopped ({type(err).__name__}: {' '.join(str(err).split())[:200]})")
        sys.exit(1)
    print_notes(result.notes)
    elapsed = time.perf_counter() - start
    say(f"{result.total} runs ({result.skipped} already done, {result.ran} run now in {elapsed:.1f} s, "
        f"{result.failed} failed); results in {out}/sweep.parquet")


def _stopped(out: Path, spec, what: str) -> None:
    from pkmctl import sweep as sweeps

    logs = out / "rows"
    done = len(sweeps.done_ids(logs, spec.points())) if logs.is_dir() else 0
    if done:
        say(f"pkmctl: {what}: {done} finished runs are saved in {logs}; run the same command again "
            "to resume")
    else:
        say(f"pkmctl: {what} before any run finished")


@app.command()
def report(
    runs: Annotated[list[Path], typer.Argument(
        help="Saved runs (.npz or .mcap): simulations or robot logs.")],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("report"),
) -> None:
    """A Table-4-like table of saved runs, side by side, and their timing (report.md, report.csv)."""
    from pkmctl.experiments import run_report
    from pkmctl.output import staged_output
    from pkmctl.run import Run

    loaded = {}
    for path in runs:
        run = Run.load(path, experiment=True)
        loaded[path.stem if path.stem not in loaded else str(path)] = run
    print_notes(run_report.notes(loaded))
    with staged_output(out) as stage:
        files = run_report.write(loaded, stage)
    for f in files:
        say(f"wrote {out / f.name}")
    print((out / "report.md").read_text(encoding="utf-8"))


@app.command()
def keys() -> None:
    """Print the reference of every scenario key: unit, default, range and meaning (Markdown)."""
    from pkmctl.scenario import reference_markdown

    print(reference_markdown())


def _parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or not (
            values[0] < values[1] and values[2] < values[3]):
        raise PkmctlError(f"--box expects finite x_min,x_max,z_min,z_max in m with min < max, got {text!r}")
    return values


@app.command()
def stability(
    scenario: Annotated[Path | None, typer.Argument(
        help="Dual Mode scenario (TOML); default: the Table 4 DM scenario.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="Override a key: section.key=value (repeatable).")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the numbers as JSON on stdout.")] = False,
    box: Annotated[str | None, typer.Option(
        help="Also bound the inertia over a workspace box: x_min,x_max,z_min,z_max in m.")] = None,
) -> None:
    """Section 5: Figure 8's numbers (38)–(41), Proposition 1's assumptions, bound (57) vs simulation."""
    from pkmctl.experiments import paper_scenario
    from pkmctl.experiments import stability as report
    from pkmctl.output import staged_output
    from pkmctl.scenario import load_scenario

    sc = load_scenario(scenario, set_ or []) if scenario else paper_scenario("table4_dm", set_ or [])
    bounds = _parse_box(box) if box else None
    with staged_output(out) as stage:
        report.reproduce(stage, scenario=sc, box=bounds)
        text = (stage / "stability.json").read_text()
    if json_:
        print(text)
        return
    for line in report.summary(json.loads(text)):
        say(line)
    say(f"the whole analysis, with its figures: {out / 'stability.md'}")


def refuse_empty_values(argv: list[str]) -> None:
    """Refuse an option given an empty value (``--out ''``, ``--out=``): a path would be read as the
    current folder, a number or a name is missing.

    Parameters
    ----------
    argv : list of str
        The command line after the program's name.

    Raises
    ------
    PkmctlError
        Naming the option.
    """
    for i, arg in enumerate(argv):
        if arg == "--":
            return
        if not arg.startswith("--"):
            continue
        name, eq, value = arg.partition("=")
        given = value if eq else (argv[i + 1] if i + 1 < len(argv) else None)
        if given is not None and not given.strip():
            raise PkmctlError(f"{name} is empty: give its value")


def main() -> None:
    """Entry point: every user error is one line and exit code 2; Ctrl-C is exit code 130."""
    try:
        from pkmctl.registry import load_plugins

        load_plugins()  # the user's controllers and observers (docs/extending.md)
        refuse_empty_values(sys.argv[1:])
        code = app(standalone_mode=False)
    except typer.Exit as ex:
        code = ex.exit_code  # a command's own code, its message its own (robot-sim's 130 on Ctrl-C)
    except (typer.Abort, KeyboardInterrupt):
        print(INTERRUPTED, file=sys.stderr)
        code = 130
    except typer.TyperException as err:  # usage errors: bad option, missing argument
        message = err.format_message() if hasattr(err, "format_message") else str(err)
        print(f"pkmctl: error: {' '.join(message.split())}", file=sys.stderr)
        sys.exit(2)
    except PkmctlError as err:
        print(f"pkmctl: error: {err}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:  # a file system that refuses: unwritable, full, gone
        where = f" {err.filename}" if err.filename else ""
        print(f"pkmctl: error: cannot access{where}: {err.strerror or err}", file=sys.stderr)
        sys.exit(2)
    except MemoryError:
        print("pkmctl: error: out of memory (lower the run's length or raise "
              "simulation.memory_limit_mb only as far as the machine allows)", file=sys.stderr)
        sys.exit(2)
    if isinstance(code, int) and code:
        sys.exit(code)


for _module in COMMANDS:
    _module.register(app)

if __name__ == "__main__":
    main()
