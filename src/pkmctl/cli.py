"""The ``pkmctl`` command: reproduce the paper, run scenarios, benchmark.

Bad input (unknown key, unreachable trajectory, diverging run, bad option) prints one line on
stderr and exits with code 2; nothing half-written is left in ``--out``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from pkmctl.errors import PkmctlError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None,
                  help="Control of parallel kinematic manipulators at very high accelerations.")
console = Console(stderr=True)


def _progress() -> Progress:
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=False, disable=not console.is_terminal)


@app.command()
def reproduce(
    experiment: Annotated[str, typer.Argument(
        help="Experiment: table4, table6, observers, stability, or all (with the report).")] = "all",
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
) -> None:
    """Reproduce the paper: tables (Markdown, CSV), metrics (JSON), figures (PNG), report (all)."""
    from pkmctl.experiments import EXPERIMENTS, report
    from pkmctl.experiments.output import staged_output

    names = list(EXPERIMENTS) if experiment == "all" else [experiment]
    for name in names:
        if name not in EXPERIMENTS:
            raise PkmctlError(f"unknown experiment {name!r} (known: {', '.join(EXPERIMENTS)}, all)")
    written = []
    with staged_output(out) as stage, _progress() as bar:
        task = bar.add_task("starting", total=sum(EXPERIMENTS[n].steps for n in names))

        def step(description: str) -> None:
            bar.update(task, description=description)
            bar.advance(task)

        for name in names:
            written += EXPERIMENTS[name].run(stage, step)
        if experiment == "all":
            written += report.write(stage)
        bar.update(task, description="done")
    for path in written:
        console.print(f"wrote {out / path.name}")


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML).")],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results"),
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="Override a key: section.key=value (repeatable).")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON on stdout.")] = False,
) -> None:
    """Run one scenario; write its signals (.npz), metrics (JSON) and scenario (TOML)."""
    from pkmctl.experiments import figures
    from pkmctl.experiments.output import staged_output, write_json
    from pkmctl.loop import simulate
    from pkmctl.scenario import load_scenario

    sc = load_scenario(scenario, set_ or [])
    result = simulate(sc)
    metrics = result.metrics()
    with staged_output(out) as stage:
        result.save(stage / f"{sc.name}.npz")
        write_json(stage / f"{sc.name}_metrics.json", metrics)
        (stage / f"{sc.name}_scenario.toml").write_text(sc.to_toml(), encoding="utf-8")
        figures.error_figure({sc.name: result}, stage / f"{sc.name}_errors", sc.name)
        figures.torque_figure({sc.name: result}, stage / f"{sc.name}_torques", sc.name)
    if json_:
        print(json.dumps(metrics, indent=2))
    else:
        m = metrics["measured"]
        console.print(f"{sc.name}: error peaks x {m['error_peaks_mm']['x']} mm, "
                      f"z {m['error_peaks_mm']['z']} mm; results in {out}/")


@app.command()
def sweep(
    scenario: Annotated[Path, typer.Argument(help="Base scenario (TOML).")],
    out: Annotated[Path, typer.Option(help="Output folder (rerun the same command to resume).")] = Path(
        "sweep"),
    grid: Annotated[list[str] | None, typer.Option(
        help="section.key=v1,v2,... or section.key=start:stop:count (repeatable; product).")] = None,
    sample: Annotated[list[str] | None, typer.Option(
        help="section.key=uniform(a,b) or section.key=normal(m,s) (repeatable; Monte Carlo).")] = None,
    n: Annotated[int, typer.Option(min=1, help="Monte Carlo draws per grid point.")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the Monte Carlo draws.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes.")] = os.cpu_count() or 1,
    scheduler: Annotated[str | None, typer.Option(
        help="Dask scheduler address, e.g. tcp://127.0.0.1:8786, instead of local processes.")] = None,
    keep_signals: Annotated[bool, typer.Option(help="Also save every run's signals (.npz).")] = False,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="Override a key of the base scenario: section.key=value (repeatable).")] = None,
) -> None:
    """Sweep parameters or sample them (Monte Carlo); one row per run in DIR/sweep.parquet."""
    from rich.progress import MofNCompleteColumn, TimeRemainingColumn

    from pkmctl import sweep as sweeps
    from pkmctl.scenario import load_scenario_data

    base = load_scenario_data(scenario, set_ or [])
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
            task = bar.add_task("sweep", total=total, rate="")
            state["task"] = task
        elapsed = time.perf_counter() - start
        rate = (done - state["first"]) / elapsed if elapsed > 0 else 0.0
        bar.update(state["task"], completed=done, rate=f"{rate:.0f} runs/s")

    try:
        with bar:
            result = sweeps.run_sweep(base, spec, out, workers=workers, scheduler=scheduler,
                                      keep_signals=keep_signals, progress=progress)
    except KeyboardInterrupt:
        done = len(sweeps.read_rows(out / "rows"))
        print(f"pkmctl: interrupted: {done} finished runs are saved in {out}/rows; run the same "
              "command again to resume", file=sys.stderr)
        sys.exit(130)
    except PkmctlError:
        raise
    except Exception as err:  # a killed worker, a lost cluster: the finished runs are saved
        done = len(sweeps.read_rows(out / "rows")) if (out / "rows").exists() else 0
        print(f"pkmctl: sweep stopped ({type(err).__name__}: {' '.join(str(err).split())[:200]}); "
              f"{done} finished runs are saved; run the same command again to resume", file=sys.stderr)
        sys.exit(1)
    elapsed = time.perf_counter() - start
    console.print(f"{result.total} runs ({result.skipped} already done, {result.ran} run now in "
                  f"{elapsed:.1f} s, {result.failed} failed); results in {out}/sweep.parquet")


@app.command()
def tune(
    scenario: Annotated[Path, typer.Argument(help="Base scenario (TOML).")],
    param: Annotated[list[str], typer.Option(help="section.key=low:high (repeatable).")],
    objective: Annotated[str, typer.Option(help="Metric to minimise, e.g. measured.rms_mm.x.")] = (
        "measured.rms_mm.x"),
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("tuned"),
    maxiter: Annotated[int, typer.Option(min=1, help="Generations.")] = 20,
    popsize: Annotated[int, typer.Option(min=2, help="Population per parameter.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of the optimiser.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes.")] = os.cpu_count() or 1,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address instead.")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="Override a key of the base scenario: section.key=value (repeatable).")] = None,
) -> None:
    """Search gains with differential evolution; writes tuned.toml, tune.json, convergence.png."""
    from pkmctl import tune as tuning
    from pkmctl.experiments.output import staged_output
    from pkmctl.scenario import load_scenario_data

    base = load_scenario_data(scenario, set_ or [])
    params = [tuning.parse_param(p) for p in param]
    with _progress() as bar:
        task = bar.add_task("tuning", total=maxiter)
        result = tuning.tune(base, params, objective, maxiter=maxiter, popsize=popsize, seed=seed,
                             workers=workers, scheduler=scheduler,
                             progress=lambda g, v: bar.update(task, completed=g,
                                                              description=f"best {v:.4g}"))
    with staged_output(out) as stage:
        tuning.write_outputs(result, base, stage)
    console.print(f"{objective}: {result.baseline_value:.4g} with the scenario's values, "
                  f"{result.best_value:.4g} tuned ({100 * result.improvement:.1f} % better, "
                  f"{result.evaluations} runs); best "
                  + ", ".join(f"{k} = {v:.4g}" for k, v in result.best.items()) + f"; see {out}/tuned.toml")


def _parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not (values[0] < values[1] and values[2] < values[3]):
        raise PkmctlError(f"--box expects x_min,x_max,z_min,z_max in m with min < max, got {text!r}")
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
    from pkmctl.experiments.output import staged_output
    from pkmctl.scenario import load_scenario

    sc = load_scenario(scenario, set_ or []) if scenario else paper_scenario("table4_dm", set_ or [])
    bounds = _parse_box(box) if box else None
    with staged_output(out) as stage:
        report.reproduce(stage, scenario=sc, box=bounds)
        text = (stage / "stability.json").read_text() if json_ else (stage / "stability.md").read_text()
    print(text)


@app.command()
def bench(
    json_: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
    repeats: Annotated[int, typer.Option(min=3, help="Timed runs (the median is reported).")] = 15,
    no_compile: Annotated[bool, typer.Option(
        "--no-compile", help="Skip the cold/warm compile-time measurement.")] = False,
    batch_runs: Annotated[int, typer.Option(
        min=0, help="Runs of the batch-throughput Monte Carlo (0 skips it; the target: 10000).")] = 2000,
    modes: Annotated[str, typer.Option(
        help="Batch modes, comma-separated: serial, prange, processes, dask.")] = (
        "serial,prange,processes,dask"),
) -> None:
    """Measure the compiled closed loop (µs per period, integration error, compile time) and batches."""
    from pkmctl import bench as benchmarks

    with console.status("benchmarking the Table 4 DM + HGO closed loop"):
        res = benchmarks.run(repeats=repeats, compile_check=not no_compile)
    res["batch"] = []
    for mode in [m.strip() for m in modes.split(",") if m.strip()] if batch_runs else []:
        if mode not in ("serial", "prange", "processes", "dask"):
            raise PkmctlError(f"unknown batch mode {mode!r} (serial, prange, processes, dask)")
        if mode == "dask":
            try:
                import distributed  # noqa: F401
            except ImportError:
                res["batch"].append({"mode": "dask", "skipped": "pip install 'pkmctl[distributed]'"})
                continue
        with console.status(f"batch throughput: {batch_runs} Table 4 runs, {mode}"):
            res["batch"].append(benchmarks.batch_throughput(batch_runs, mode))
    if json_:
        print(json.dumps(res, indent=2))
        return
    console.print(f"closed loop: {res['per_period_us_median']:.2f} µs per period (median of "
                  f"{res['repeats']}; target ≤ {res['target_per_period_us']:g}), "
                  f"{res['loop_ms_median']:.2f} ms for {res['periods']} periods")
    console.print(f"simulate(): {res['simulate_ms_median']:.2f} ms (reference, loop, DGM, Run)")
    console.print(f"integration: {res['substeps']} RK4 substep(s), error "
                  f"{res['integration_error_rad']:.2e} rad vs 256 substeps")
    if "cold_cache_s" in res:
        console.print(f"compile: {res['cold_cache_s']:.1f} s cold cache, {res['warm_cache_s']:.2f} s "
                      "warm cache (fresh process, import + one simulation)")
    for b in res["batch"]:
        if "skipped" in b:
            console.print(f"batch {b['mode']}: skipped ({b['skipped']})")
            continue
        console.print(f"batch {b['mode']}: {b['runs']} Table 4 runs in {b['seconds']:.1f} s = "
                      f"{b['periods_per_s'] / 1e3:.0f} k periods/s (target ≥ 800 k), peak RSS "
                      f"{b['peak_rss_MiB']:.0f} MiB")


def main() -> None:
    """Entry point: run the app, turning every user error into one line and exit code 2."""
    try:
        app(standalone_mode=False)
    except typer.Exit as ex:
        sys.exit(ex.exit_code)
    except typer.Abort:
        print("pkmctl: aborted", file=sys.stderr)
        sys.exit(130)
    except typer.TyperException as err:  # usage errors: bad option, missing argument
        message = err.format_message() if hasattr(err, "format_message") else str(err)
        print(f"pkmctl: error: {' '.join(message.split())}", file=sys.stderr)
        sys.exit(2)
    except PkmctlError as err:
        print(f"pkmctl: error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("pkmctl: interrupted; nothing was written", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
