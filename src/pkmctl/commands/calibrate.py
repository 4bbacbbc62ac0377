"""``pkmctl calibrate``: closed-loop output-error calibration of the simulated robot from logs, or a
calibration to reported results with ``--to-metrics`` (:mod:`pkmctl.calibrate`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import (
    SEED,
    TLS_CA,
    TLS_CERT,
    TLS_KEY,
    WITH_HELP,
    number,
    progress_bar,
    say,
    tls_settings,
)

__all__ = ["PARAM_HELP", "calibrate", "register"]

PARAM_HELP = (
    "section.key=LO:HI, section.key[i]=LO:HI (motor i, from 0), section.key (the schema's range) "
    "or delay=LO:HI (periods); repeatable. Default: the documented set (docs/calibration.md)."
)


TO_METRICS_HELP = (
    "Calibrate to reported metrics instead of logs: a metrics file (docs/calibration.md) or a shipped "
    "one's name (table4_real)."
)


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(calibrate)


def calibrate(
    logs: Annotated[
        list[Path] | None, typer.Argument(help="Logs (.npz or .mcap of pkmctl run or pkmctl rt).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("calibrated"),
    param: Annotated[list[str] | None, typer.Option(help=PARAM_HELP)] = None,
    with_: Annotated[list[Path] | None, typer.Option("--with", help=WITH_HELP)] = None,
    validate: Annotated[
        Path | None, typer.Option(help="Another log, predicted by the calibrated model.")
    ] = None,
    points: Annotated[
        int | None,
        typer.Option(
            callback=number(int, min=1, max=100_000),
            help="Candidates of the global stage (default max(16, 4m)).",
        ),
    ] = None,
    seed: Annotated[int, typer.Option(callback=SEED, help="Seed of the global stage.")] = 0,
    noise_seeds: Annotated[
        int,
        typer.Option(
            callback=number(int, min=0, max=100),
            help="Noise replicates (the logs simulated at the estimate, their noise and the model's "
            "redrawn) whose fits give the intervals (0: none; each costs about one more "
            "least-squares stage).",
        ),
    ] = 4,
    workers: Annotated[
        int,
        typer.Option(
            callback=number(int, min=1, max=1024),
            help="Local processes (1: this one, each batch on every core).",
        ),
    ] = 1,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address instead.")] = None,
    tls_ca_file: Annotated[str | None, typer.Option(help=TLS_CA)] = None,
    tls_cert: Annotated[str | None, typer.Option(help=TLS_CERT)] = None,
    tls_key: Annotated[str | None, typer.Option(help=TLS_KEY)] = None,
    to_metrics: Annotated[str | None, typer.Option(help=TO_METRICS_HELP)] = None,
    maxiter: Annotated[
        int,
        typer.Option(callback=number(int, min=1, max=100_000), help="Generations (--to-metrics)."),
    ] = 60,
    popsize: Annotated[
        int,
        typer.Option(
            callback=number(int, min=2, max=1000), help="Population per parameter (--to-metrics)."
        ),
    ] = 10,
) -> None:
    """Calibrate the simulated robot to logs (closed-loop output error) or to reported metrics
    (--to-metrics); writes calibrated.toml, calibration.json, calibration.md and figures."""
    from pkmctl.calibrate.calibration import calibrate as run_calibration
    from pkmctl.calibrate.logs import check_same_robot, load_calibration_log
    from pkmctl.calibrate.overlays import resolve_layers
    from pkmctl.calibrate.parameters import parse_parameter
    from pkmctl.calibrate.report import write_outputs
    from pkmctl.errors import PkmctlError
    from pkmctl.output import refuse_file_in_the_way, staged_output

    refuse_file_in_the_way(out)  # its journal goes in there first
    layers = resolve_layers(with_)
    if to_metrics is not None:
        if logs or validate:
            raise PkmctlError("--to-metrics calibrates to a metrics file: give no logs and no --validate")
        return _to_metrics(to_metrics, out, param, layers, seed, maxiter, popsize, workers, scheduler,
                           tls_settings(tls_ca_file, tls_cert, tls_key))
    if not logs:
        raise PkmctlError("give at least one log to calibrate from, or --to-metrics FILE")
    checked = [load_calibration_log(p, layers) for p in logs]  # every input refused before --out is made
    check_same_robot(checked, load_calibration_log(validate, layers) if validate else None)
    for text in param or []:
        parse_parameter(text, checked[0].data, checked[0].n_motors)
    with progress_bar() as bar:
        task = bar.add_task("calibrating", total=None)

        def progress(stage: str, done: int, total: int) -> None:
            bar.update(task, description=stage, completed=done, total=total)

        cal = run_calibration(
            logs,
            params=param,
            layers=layers,
            validate=validate,
            seed=seed,
            points=points,
            noise_seeds=noise_seeds,
            workers=workers,
            scheduler=scheduler,
            tls=tls_settings(tls_ca_file, tls_cert, tls_key),
            journal_dir=out / "journal",
            progress=progress,
        )
    with staged_output(out) as stage:
        write_outputs(cal, stage)
    if cal.identifiable.any() and cal.fit.replicates_run < noise_seeds:
        say(f"pkmctl: note: {cal.fit.replicates_run} of {noise_seeds} noise replicates ran (the others did "
            "not run to the log's length at the estimate): the intervals rest on fewer refits")
    say(_summary(cal, out))


def _to_metrics(path, out, param, layers, seed, maxiter, popsize, workers, scheduler, tls) -> None:
    """``--to-metrics``: every input checked (in :func:`calibrate_to_metrics`) before ``out`` is made."""
    from pkmctl.calibrate.metrics_fit import calibrate_to_metrics
    from pkmctl.calibrate.metrics_report import write_metrics_outputs
    from pkmctl.calibrate.targets import load_targets
    from pkmctl.output import staged_output

    targets = load_targets(path)
    with progress_bar() as bar:
        task = bar.add_task("calibrating to metrics", total=None)

        def progress(stage: str, done: int, total: int) -> None:
            bar.update(task, description=stage, completed=done, total=total)

        cal = calibrate_to_metrics(targets, params=param, layers=layers, seed=seed, maxiter=maxiter,
                                   popsize=popsize, workers=workers, scheduler=scheduler, tls=tls,
                                   journal_dir=out / "journal", progress=progress)
    command = f"pkmctl calibrate --to-metrics {path} --seed {seed} --maxiter {maxiter} --popsize {popsize}"
    with staged_output(out) as stage:
        write_metrics_outputs(cal, stage, command)
    fitted = "; ".join(f"{p.name} = {v:.4g}" + (f" ({why})" if why else "")
                       for p, v, why in zip(cal.params, cal.value, cal.verdicts, strict=True))
    resumed = f" ({cal.resumed} candidates from the journal)" if cal.resumed else ""
    say(f"calibrated {len(cal.params)} parameters to {len(targets.entries)} metrics in "
        f"{sum(cal.seconds.values()):.0f} s{resumed}, cost {cal.cost_prior:.4g} → {cal.cost:.4g}: {fitted}; "
        f"see {out}/calibration.md")


def _summary(cal, out: Path) -> str:
    fitted = [
        f"{p.name} = {v:.4g} ± {s:.2g}"
        for p, v, s, ok in zip(cal.params, cal.value, cal.std, cal.identifiable, strict=True)
        if ok
    ]
    missing = [p.name for p, ok in zip(cal.params, cal.identifiable, strict=True) if not ok]
    text = f"calibrated {len(fitted)} of {len(cal.params)} parameters in {cal.seconds:.1f} s: " + "; ".join(
        fitted
    )
    if missing:
        text += f"; not identifiable (left at the prior): {', '.join(missing)}"
    return text + f"; see {out}/calibration.md"
