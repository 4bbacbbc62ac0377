"""``pkmctl tune``: search gains with differential evolution (:mod:`pkmctl.tune`), under constraints,
optionally over a worst-case set of plant variations, on a scenario with ``--with`` layers."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import (
    SCENARIO_HELP,
    SEED,
    SET_HELP,
    TLS_CA,
    TLS_CERT,
    TLS_KEY,
    WITH_HELP,
    print_notes,
    progress_bar,
    say,
    tls_settings,
)

__all__ = ["CONSTRAINT_HELP", "NAMED_HELP", "OBJECTIVE_HELP", "WORST_CASE_HELP", "register", "tune"]

NAMED_HELP = ("max_abs_error (|e|max, mm), peak_torque (N·m), torque_roughness (RMS of Δτ per period, "
              "N·m), saturation (fraction of the periods, 0 to 1)")
OBJECTIVE_HELP = f"Metric to minimise: a named one, {NAMED_HELP}, or any flat metric column."
CONSTRAINT_HELP = ("METRIC<=BOUND or METRIC>=BOUND in the metric's unit, e.g. 'peak_torque<=400' "
                   "(repeatable; quote it for the shell); METRIC as for --objective.")
WORST_CASE_HELP = ("section.key=v1,v2,... or section.key=start:stop:count (repeatable; Cartesian "
                   "product): the objective is the worst over these variations, applied on top of "
                   "every candidate, and every constraint must hold in each.")


def register(app: typer.Typer) -> None:
    """Add ``tune`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(tune)


def tune(
    scenario: Annotated[str, typer.Argument(help="Base scenario: " + SCENARIO_HELP[10:])],
    param: Annotated[list[str], typer.Option(help="section.key=low:high (repeatable).")],
    objective: Annotated[str, typer.Option(help=OBJECTIVE_HELP)] = "measured.rms_mm.x",
    constraint: Annotated[list[str] | None, typer.Option(help=CONSTRAINT_HELP)] = None,
    worst_case: Annotated[list[str] | None, typer.Option(help=WORST_CASE_HELP)] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("tuned"),
    maxiter: Annotated[int, typer.Option(min=1, help="Generations.")] = 20,
    popsize: Annotated[int, typer.Option(min=2, help="Population per parameter.")] = 10,
    seed: Annotated[int, typer.Option(callback=SEED, help="Seed of the optimiser.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes.")] = os.cpu_count() or 1,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address instead.")] = None,
    tls_ca_file: Annotated[str | None, typer.Option(help=TLS_CA)] = None,
    tls_cert: Annotated[str | None, typer.Option(help=TLS_CERT)] = None,
    tls_key: Annotated[str | None, typer.Option(help=TLS_KEY)] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    with_: Annotated[list[Path] | None, typer.Option("--with", help=WITH_HELP)] = None,
) -> None:
    """Search gains with differential evolution; writes tuned.toml (only if better), tune.json, figures.

    Exits 1 when no candidate meets the constraints (tune.json says which failed, and by how much).
    """
    from pkmctl import tune as tuning
    from pkmctl.calibrate.overlays import resolve_layers
    from pkmctl.output import staged_output
    from pkmctl.scenario import load_scenario_data

    base, notes = load_scenario_data(scenario, set_ or [], resolve_layers(with_))
    print_notes(notes)
    params = [tuning.parse_param(p) for p in param]
    tuning.check_params(params, base)
    constraints = [tuning.parse_constraint(c) for c in constraint or []]
    variations = tuning.parse_worst_case(worst_case or [])
    with staged_output(out) as stage, progress_bar() as bar:
        task = bar.add_task("tuning", total=maxiter)
        result = tuning.tune(base, params, objective, constraints=constraints, worst_case=variations,
                             maxiter=maxiter, popsize=popsize, seed=seed, workers=workers,
                             scheduler=scheduler, tls=tls_settings(tls_ca_file, tls_cert, tls_key),
                             progress=lambda g, v: bar.update(task, completed=g, description=_best(v)),
                             note=lambda line: say(f"pkmctl: note: {line}"))
        tuning.write_outputs(result, base, stage)
    say(_summary(result, objective, out))
    if not result.best_feasible:
        raise typer.Exit(1)  # the search ran, its outputs are written, and no candidate met the constraints


def _best(value: float | None) -> str:
    return "no feasible candidate yet" if value is None or not math.isfinite(value) else f"best {value:.4g}"


def _summary(result, objective: str, out: Path) -> str:
    """The command's last line: baseline against optimum, and where the result is."""
    best = ", ".join(f"{k} = {v:.4g}" for k, v in result.best.items())
    runs = f"{result.evaluations} candidates"
    if len(result.variations) > 1:
        objective = f"{objective} (worst of {len(result.variations)} variations)"
        runs += f" × {len(result.variations)} variations"
    held = f", {len(result.constraints)} constraint(s) hold" if result.constraints and result.better else ""
    own = (f"{result.baseline_value:.4g} with the scenario's values" if result.baseline_feasible
           else "the scenario's values are infeasible")
    if not result.better:
        found = (f"best {result.best_value:.4g} at {best}" if math.isfinite(result.best_value)
                 else f"none feasible; the closest at {best}")
        return (f"{objective}: {own}; {result.verdict} ({runs}; {found}); "
                f"tuned.toml not written, see {out}/tune.json")
    gain = f", {100 * result.improvement:.1f} % better" if result.improvement is not None else ""
    return (f"{objective}: {own}, {result.best_value:.4g} tuned ({runs}{gain}{held}); best {best}; "
            f"see {out}/tuned.toml")
