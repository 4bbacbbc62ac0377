"""Gain tuning: a global search of scenario parameters, with constraints and a worst case.

SciPy's differential evolution with ``updating = "deferred"`` evaluates a whole population per
generation; its ``workers`` map is the sweep's executor (:mod:`pkmctl.sweep`), so the population runs
on local processes or on a Dask cluster exactly like a sweep.

* **Objective**: any flat metric column of a sweep row (e.g. ``measured.rms_mm.x``) or a named one
  (:data:`NAMED_METRICS`: ``max_abs_error``, the paper's error peaks as one number ``|e|max``, mm;
  ``peak_torque``, N·m; ``torque_roughness``, N·m; ``saturation``, fraction of the periods).
* **Constraints** ``METRIC<=BOUND`` or ``METRIC>=BOUND`` (:func:`parse_constraint`), in the metric's
  unit.
* **Worst case**: a set of override sets (plant or robot variations, :func:`parse_worst_case`) applied
  by :func:`pkmctl.scenario.set_keys` on top of every candidate; the candidate's objective is the worst
  (largest) over them, and every constraint must hold in each of them.

An evaluation is one compiled batch of closed-loop runs, one per variation. Constraints are handled
by a **penalty in the order of Deb's feasibility rules**: a feasible candidate scores its objective,
an infeasible one :data:`INFEASIBLE` times one plus its summed relative violation, a failed one (a
run that is invalid, diverges or has no value) :data:`FAILED`. Every feasible candidate thus beats every
infeasible one, and infeasible ones are ranked by how far they are from feasibility (Deb 2000, "An
efficient constraint handling method for genetic algorithms", Computer Methods in Applied Mechanics
and Engineering 186). SciPy's ``NonlinearConstraint`` is not used: differential evolution evaluates
it candidate by candidate in the calling process, outside the ``workers`` map, so every candidate
would run twice or the executor would be given up.

The scenario's own values are the **baseline**: a ``tuned.toml`` is written only when the optimum is
feasible and either the baseline is infeasible or the optimum's objective is strictly lower.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.errors import PkmctlError, ScenarioError
from pkmctl.objectives import (
    MAX_VARIATIONS,
    NAMED_METRICS,
    Constraint,
    NamedMetric,
    Param,
    check_metric_name,
    check_params,
    check_variations,
    describe,
    has_metric,
    metric_unit,
    metric_value,
    parse_constraint,
    parse_param,
    parse_worst_case,
)
from pkmctl.sweep import executor, run_chunk

__all__ = [
    "Constraint", "Evaluation", "FAILED", "INFEASIBLE", "MAX_VARIATIONS", "NAMED_METRICS", "NamedMetric",
    "Objective", "Param", "TuneResult", "check_metric_name", "check_params", "check_variations", "describe",
    "evaluate", "metric_unit", "metric_value", "parse_constraint", "parse_param", "parse_worst_case",
    "to_json", "tune", "write_outputs"
]


INFEASIBLE = 1e9
"""Score of a candidate that violates a constraint, times one plus its summed relative violation.

A factor, not an offset: differential evolution stops when the population's scores agree to a
relative ``tol``, which scores offset by 1e9 would always do."""


FAILED = 1e12
"""Score of a candidate one of whose runs failed or has no value for a metric used."""


@dataclass
class Evaluation:
    """A candidate's runs over the worst-case set, and its score.

    Parameters
    ----------
    records : list of dict
        Per variation: ``point``, ``status``, ``error``, ``objective`` (its value) and ``constraints``
        (each constraint's metric value), in the metrics' units.
    value : float or None
        The objective: the worst (largest) over the variations; None if a run failed.
    worst : dict
        Per constraint (its text): the worst value over the variations.
    violation : float
        Summed relative violation of the constraints (0 when feasible).
    failure : str
        Why the candidate could not be scored (empty when it could).
    """

    records: list[dict]
    value: float | None
    worst: dict[str, float]
    violation: float
    failure: str = ""

    @property
    def feasible(self) -> bool:
        """Whether every run succeeded and every constraint holds in every variation."""
        return not self.failure and self.violation == 0

    @property
    def score(self) -> float:
        """What differential evolution minimises: the objective, or the penalty (module docstring)."""
        if self.failure:
            return FAILED
        if self.violation > 0:
            return INFEASIBLE * (1.0 + min(self.violation, FAILED / INFEASIBLE - 2))
        return float(self.value)

    def why_infeasible(self, constraints: list[Constraint]) -> str:
        """The failure, or the violated constraints with their worst values ("" when feasible).

        Parameters
        ----------
        constraints : list of Constraint
            The constraints this evaluation was scored with (their texts key :attr:`worst`).
        """
        if self.failure:
            return self.failure
        return "; ".join(f"{c.metric} = {self.worst[c.text]:.4g}{_unit(c.metric)} violates {c.text}"
                         for c in constraints if c.violation(self.worst[c.text]) > 0)

    def to_json(self) -> dict:
        """Plain data for ``tune.json``."""
        return {"value": self.value, "feasible": self.feasible, "violation": self.violation,
                "failure": self.failure, "worst": self.worst, "variations": self.records}


def _unit(metric: str) -> str:
    unit = metric_unit(metric)
    return f" {unit}" if unit else ""


def evaluate(rows: list[dict], variations: list[dict], metric: str,
             constraints: list[Constraint]) -> Evaluation:
    """Score the rows of one candidate's runs (one per variation, in order).

    Parameters
    ----------
    rows : list of dict
        Sweep rows (:func:`pkmctl.sweep.run_chunk`).
    variations : list of dict
        The override set of each row.
    metric : str
        The objective (named or flat column).
    constraints : list of Constraint
        Constraints that must hold in every variation.
    """
    records = [{"point": point, "status": row["status"], "error": row["error"],
                "objective": metric_value(row, metric),
                "constraints": {c.text: metric_value(row, c.metric) for c in constraints}}
               for point, row in zip(variations, rows, strict=True)]
    failure = next((_failure(r, metric) for r in records if _failure(r, metric)), "")
    if failure:
        return Evaluation(records, None, {}, 0.0, failure)
    worst = {c.text: c.worst([r["constraints"][c.text] for r in records]) for c in constraints}
    violation = sum(c.violation(worst[c.text]) for c in constraints)
    return Evaluation(records, max(r["objective"] for r in records), worst, violation)


def _failure(record: dict, metric: str) -> str:
    where = describe(record["point"])
    if record["status"] != "ok":
        return f"run {record['status']} at {where}: {record['error']}"
    missing = [m for m, v in [(metric, record["objective"]), *record["constraints"].items()] if v is None]
    return f"{missing[0]} has no finite value at {where}" if missing else ""


class Objective:
    """The penalised objective of a candidate over the worst-case set (picklable, for workers).

    Parameters
    ----------
    base : dict
        Base scenario data.
    keys : list of str
        The tuned keys, in the order of the candidate vector.
    metric : str
        Metric to minimise (named or flat column).
    constraints : list of Constraint
        Constraints that must hold in every variation.
    variations : list of dict
        Override sets applied on top of each candidate (``[{}]``: the scenario as it is).
    """

    def __init__(self, base: dict, keys: list[str], metric: str, constraints: list[Constraint] = (),
                 variations: list[dict] | None = None):
        self.base, self.keys, self.metric = base, keys, metric
        self.constraints = list(constraints)
        self.variations = variations if variations is not None else [{}]

    def rows(self, x) -> list[dict]:
        """The sweep rows of the runs at ``x``, one per variation (one compiled batch).

        Parameters
        ----------
        x : array_like
            The candidate: one value per tuned key, in :attr:`keys`' order and the keys' units.
        """
        candidate = dict(zip(self.keys, map(float, x), strict=True))
        items = [(i, {**candidate, **point}) for i, point in enumerate(self.variations)]
        return run_chunk(self.base, items, threads=1)

    def evaluate(self, x) -> Evaluation:
        """The candidate ``x`` run and scored over every variation.

        Parameters
        ----------
        x : array_like
            The candidate: one value per tuned key, in :attr:`keys`' order and the keys' units.
        """
        return evaluate(self.rows(x), self.variations, self.metric, self.constraints)

    def __call__(self, x) -> float:
        return self.evaluate(x).score


@dataclass
class TuneResult:
    """The outcome of :func:`tune`: the optimum and the baseline, each over the worst-case set.

    ``best_value`` and ``baseline_value`` are the objectives (worst over the variations; ``inf`` when a
    run failed); ``history`` is the best feasible objective after each generation (None while no
    candidate is feasible); ``evaluations`` counts candidates, each one run per variation.
    """

    params: list[Param]
    metric: str
    best: dict
    best_value: float
    baseline: dict
    baseline_value: float
    history: list[float | None] = field(default_factory=list)
    evaluations: int = 0
    constraints: list[Constraint] = field(default_factory=list)
    variations: list[dict] = field(default_factory=lambda: [{}])
    best_evaluation: Evaluation | None = None
    baseline_evaluation: Evaluation | None = None

    @property
    def best_feasible(self) -> bool:
        """Whether the optimum satisfies every constraint in every variation."""
        return self.best_evaluation.feasible if self.best_evaluation else math.isfinite(self.best_value)

    @property
    def baseline_feasible(self) -> bool:
        """Whether the scenario's own values satisfy every constraint in every variation."""
        ev = self.baseline_evaluation
        return ev.feasible if ev else math.isfinite(self.baseline_value)

    @property
    def improvement(self) -> float | None:
        """Relative reduction of the objective from the baseline (None unless both are feasible, > 0)."""
        if not (self.best_feasible and self.baseline_feasible and self.baseline_value > 0):
            return None
        return 1.0 - self.best_value / self.baseline_value

    @property
    def better(self) -> bool:
        """Whether the optimum is feasible and beats the baseline (infeasible, or a higher objective)."""
        return self.best_feasible and (not self.baseline_feasible or self.best_value < self.baseline_value)

    @property
    def verdict(self) -> str:
        """Why no ``tuned.toml`` is written ("" when the optimum is better)."""
        if self.better:
            return ""
        if not self.best_feasible:
            why = self.best_evaluation.why_infeasible(self.constraints) if self.best_evaluation else ""
            return "no candidate is feasible" + (f" (closest: {why})" if why else "")
        return f"no candidate beat the scenario's own value {self.baseline_value:.4g}"


def tune(base: dict, params: list[Param], metric: str = "measured.rms_mm.x", *,
         constraints: Iterable[Constraint | str] = (), worst_case: list[dict] | None = None,
         maxiter: int = 20, popsize: int = 10, seed: int = 0, workers: int = 1, scheduler: str | None = None,
         tls=None, progress: Callable[[int, float | None], None] | None = None,
         note: Callable[[str], None] | None = None) -> TuneResult:
    """Minimise ``metric`` over ``params`` with differential evolution, under constraints, worst case.

    Parameters
    ----------
    base : dict
        Base scenario data; its values of the tuned keys are the baseline.
    params : list of Param
        Tuned keys and bounds (in the keys' units).
    metric : str
        Objective: a key of :data:`NAMED_METRICS` or a flat metric column
        (:func:`pkmctl.sweep.flatten`), in its unit; the worst over the variations is minimised.
    constraints : iterable of Constraint or str
        ``METRIC<=BOUND`` / ``METRIC>=BOUND`` (:func:`parse_constraint`), holding in every variation.
    worst_case : list of dict, optional
        Override sets applied on top of each candidate (e.g. ``parse_worst_case(["plant.payload=0,1"])``);
        default: the scenario as it is.
    maxiter, popsize, seed : int
        Differential-evolution settings.
    workers, scheduler, tls
        The executor, as for a sweep (:func:`pkmctl.sweep.run_sweep`).
    progress : callable, optional
        ``progress(generation, best_value)`` after each generation (None: nothing feasible yet).
    note : callable, optional
        Receives one-line notes: kind changes of the variations, an infeasible baseline.

    Raises
    ------
    ScenarioError
        Before any run, for a malformed metric or constraint, a key the scenario lacks, a bad
        worst-case set.
    PkmctlError
        After the baseline's runs (before the optimiser), for a metric the runs do not have, or a
        baseline none of whose runs succeeds.
    """
    from scipy.optimize import differential_evolution

    note = note or (lambda _: None)
    objective, baseline = _problem(base, params, metric, constraints, worst_case, note)
    history: list[float | None] = []

    def callback(intermediate_result):
        fun = float(intermediate_result.fun)
        history.append(fun if fun < INFEASIBLE else None)
        if progress:
            progress(len(history), history[-1])

    ex = executor(workers, scheduler, tls)
    try:
        base_eval = _baseline(objective, baseline, note)
        res = differential_evolution(objective, [(p.low, p.high) for p in params], maxiter=maxiter,
                                     popsize=popsize, seed=seed, workers=ex.map, updating="deferred",
                                     polish=False, callback=callback, tol=1e-6)
    finally:
        ex.close()
    best_eval = objective.evaluate(res.x)
    return TuneResult(params, metric, dict(zip(objective.keys, map(float, res.x), strict=True)),
                      _value(best_eval), baseline, _value(base_eval), history, int(res.nfev),
                      objective.constraints, objective.variations, best_eval, base_eval)


def _problem(base, params, metric, constraints, worst_case, note) -> tuple[Objective, dict]:
    """Every check that needs no run; the objective and the baseline (the tuned keys' own values)."""
    from pkmctl.scenario import scenario_from_dict

    check_metric_name(metric, "--objective")
    constraints = [c if isinstance(c, Constraint) else parse_constraint(c) for c in constraints]
    variations = [dict(v) for v in worst_case] if worst_case is not None else [{}]
    keys = [p.key for p in params]
    data = scenario_from_dict(base).to_dict()
    baseline = {k: _lookup(data, k) for k in keys}
    for line in check_variations(base, baseline, variations):
        note(line)
    return Objective(base, keys, metric, constraints, variations), baseline


def _baseline(objective: Objective, baseline: dict, note) -> Evaluation:
    """Run the baseline over the variations; check the metrics exist; note when it is infeasible."""
    rows = objective.rows([baseline[k] for k in objective.keys])
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        raise PkmctlError(f"the base scenario cannot be tuned: its own run fails ({rows[0]['status']}: "
                          f"{rows[0]['error']})")
    inputs = {*objective.keys, *(k for v in objective.variations for k in v)}
    _check_known(ok[0], objective.metric, "unknown objective", inputs)
    for c in objective.constraints:
        _check_known(ok[0], c.metric, f"--constraint {c.text!r}: unknown metric", inputs)
    ev = evaluate(rows, objective.variations, objective.metric, objective.constraints)
    if not ev.feasible:
        note(f"the scenario's own values are infeasible: {ev.why_infeasible(objective.constraints)}; "
             "any feasible candidate will beat them")
    return ev


def _check_known(row: dict, name: str, what: str, inputs: set[str]) -> None:
    if has_metric(row, name):
        return
    known = sorted(k for k in row if k not in {"run_id", "status", "error", *inputs})
    raise PkmctlError(f"{what} {name!r}: the run has no such metric (named: "
                      f"{', '.join(NAMED_METRICS)}; columns e.g. {', '.join(known[:4])})")


def _value(ev: Evaluation) -> float:
    return ev.value if ev.value is not None else math.inf


def _lookup(data: dict, key: str):
    section, name = key.split(".", 1)
    try:
        return data[section][name]
    except KeyError:
        raise ScenarioError(f"--param {key}: the scenario has no key {key}") from None


def to_json(result: TuneResult) -> dict:
    """Everything ``tune.json`` records: settings, constraints, worst-case set, both evaluations.

    Parameters
    ----------
    result : TuneResult
        The outcome of :func:`tune`.
    """
    return {
        "metric": result.metric, "metric_unit": metric_unit(result.metric),
        "params": [p.__dict__ for p in result.params],
        "constraints": [c.to_json() for c in result.constraints],
        "worst_case": result.variations,
        "constraint_handling": "penalty in the order of Deb's feasibility rules (pkmctl.tune)",
        "best": result.best, "best_value": result.best_value, "best_feasible": result.best_feasible,
        "baseline": result.baseline, "baseline_value": result.baseline_value,
        "baseline_feasible": result.baseline_feasible, "improvement": result.improvement,
        "tuned_toml_written": result.better, "verdict": result.verdict,
        "best_evaluation": result.best_evaluation.to_json() if result.best_evaluation else None,
        "baseline_evaluation": result.baseline_evaluation.to_json() if result.baseline_evaluation else None,
        "history": result.history, "evaluations": result.evaluations,
        "runs": result.evaluations * len(result.variations)}


def write_outputs(result: TuneResult, base: dict, out: Path) -> list[Path]:
    """``tune.json``, ``convergence.png``, ``worst_case.png`` (several variations) and ``tuned.toml``.

    A ``tuned.toml`` worse than the scenario it started from (infeasible, or an objective not strictly
    lower than a feasible baseline's) is never written.

    Parameters
    ----------
    result : TuneResult
        The outcome of :func:`tune`.
    base : dict
        The base scenario data the tuning started from (``tuned.toml`` is it with the optimum set).
    out : Path
        The output folder (existing).

    Returns
    -------
    list of Path
        The files written.
    """
    from pkmctl.output import write_json
    from pkmctl.scenario import scenario_from_dict, set_keys

    files = []
    if result.better:
        tuned = scenario_from_dict(set_keys(base, result.best.items())[0])
        (out / "tuned.toml").write_text(tuned.to_toml(), encoding="utf-8")
        files.append(out / "tuned.toml")
    files.append(write_json(out / "tune.json", to_json(result)))
    files += _plot_convergence(result, base, out / "convergence")
    if len(result.variations) > 1 and result.best_evaluation and result.baseline_evaluation:
        files += _plot_variations(result, out / "worst_case")
    return files


def _ylabel(result: TuneResult) -> str:
    unit = metric_unit(result.metric)
    worst = f"worst of {len(result.variations)} variations: " if len(result.variations) > 1 else ""
    return worst + result.metric + (f" [{unit}]" if unit else "")


def _plot_convergence(result: TuneResult, base: dict, path: Path) -> list[Path]:
    from matplotlib.ticker import MaxNLocator

    from pkmctl.plotting import save_figure, subplots
    from pkmctl.scenario import unit_of

    fig, ax = subplots(figsize=(7, 4))
    history = [np.nan if v is None else v for v in result.history]
    ax.plot(np.arange(1, len(history) + 1), history, "o-", ms=3, label="best feasible of the population")
    if result.baseline_feasible and math.isfinite(result.baseline_value):
        ax.axhline(result.baseline_value, color="r", ls="--", label="baseline (scenario's own values)")
    else:
        ax.plot([], [], " ", label="baseline infeasible")
    ax.set(xlabel="generation", ylabel=_ylabel(result),
           title="Differential evolution: " + ", ".join(
               f"{p.key} [{unit_of(p.key, base) or '-'}]" for p in result.params))
    if result.constraints:
        ax.text(0.02, 0.02, "subject to " + ", ".join(c.text for c in result.constraints),
                transform=ax.transAxes, fontsize=8)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def _plot_variations(result: TuneResult, path: Path) -> list[Path]:
    from pkmctl.plotting import save_figure, subplots

    n = len(result.variations)
    fig, ax = subplots(figsize=(max(6.0, 0.8 * n + 3), 4))
    x = np.arange(n)
    for shift, label, ev in ((-0.2, "baseline", result.baseline_evaluation),
                             (0.2, "tuned", result.best_evaluation)):
        values = [np.nan if r["objective"] is None else r["objective"] for r in ev.records]
        ax.bar(x + shift, values, width=0.4, label=f"{label}{'' if ev.feasible else ' (infeasible)'}")
    unit = metric_unit(result.metric)
    ax.set_xticks(x, [describe(v).replace(", ", "\n") for v in result.variations], fontsize=7)
    ax.set(ylabel=result.metric + (f" [{unit}]" if unit else ""),
           title="Objective in each variation of the worst-case set")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    return save_figure(fig, path)
