"""Identification from a Run's log: the IDIM of :mod:`pkmctl.identify.idim` on a saved run.

A log is the ``NAME.npz`` that ``pkmctl run`` or ``pkmctl rt`` writes (:meth:`pkmctl.run.Run.save`).
Its encoder positions ``q_m`` and its torque ``tau`` (the command sent to the drives after the
torque limit, held over each period) are the data; its metadata carry the scenario, hence the robot
whose regressor is used and the sampling period.

When the log is a simulation (:attr:`pkmctl.run.Run.has_truth`), the truth of each identified
parameter follows from the scenario: the ``[robot]`` section with ``plant.payload`` gives the base
parameters, ``plant.viscous_extra`` adds to ``f_v``, ``plant.coulomb`` is ``f_c``. The drives of
:mod:`pkmctl.plant.actuation` apply ``(1 + κ) τ + τ_0``, so a model written against the logged
command sees every parameter divided by ``1 + κ`` and the offset ``−τ_0 / (1 + κ)``. A current
loop or a computation delay (``plant.current_loop_hz``, ``plant.compute_delay``) adds a lag that the
truth does not carry: identify with ``torque_delay`` raised by it.

The estimates pass the checks of :mod:`pkmctl.identify.checks` before they are written as a model;
a log whose run was stopped early (the supervisor's stop, a runtime session that did not complete)
is refused as well: its data end in a stop, not in the trajectory. Both refusals can be overridden
(``force``): the model file then says in its header that it must not be used.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pkmctl.errors import IdentificationError
from pkmctl.identify.checks import Plausibility, plausibility
from pkmctl.identify.filtering import filter_settings
from pkmctl.identify.identification import CrossValidation, Identification, prediction_error
from pkmctl.identify.idim import identify
from pkmctl.identify.observations import check_inputs
from pkmctl.identify.regressor import UNITS, parameter_names
from pkmctl.identify.settings import FilterSettings, check_settings

__all__ = [
    "LogIdentification", "RunLog", "identify_log", "load_log", "parameters_table", "scenario_truth",
    "torque_figure", "unit_of_parameter", "write_outputs"
]


@dataclass(frozen=True, eq=False)
class RunLog:
    """The identification data of one log.

    Attributes
    ----------
    q_m, tau : ndarray, shape (N, n)
        Encoder positions (rad) and logged torques (N·m).
    Ts : float
        Sampling period, s.
    robot : Robot
        The scenario's robot (its regressor; its dynamic values are not used).
    truth : dict or None
        True parameter values by name (a simulation), else None.
    source : str
        The file and the scenario's name.
    notes : tuple of str
        What the truth does not account for (a current loop, a computation delay).
    stop : str
        Why the run ended before its trajectory did (the supervisor stopped it, the session did not
        complete), else empty.
    path : Path or None
        The file read.
    """

    q_m: np.ndarray
    tau: np.ndarray
    Ts: float
    robot: object
    truth: dict | None
    source: str
    notes: tuple[str, ...] = ()
    stop: str = ""
    path: Path | None = None


def load_log(path) -> RunLog:
    """Read a run file for identification.

    Parameters
    ----------
    path : str or Path
        An ``.npz`` or ``.mcap`` written by ``pkmctl run`` or ``pkmctl rt``.

    Returns
    -------
    RunLog

    Raises
    ------
    RunFileError
        If the file is missing, not a valid run file, or lacks ``q_m``, ``tau`` or a valid scenario
        (:meth:`pkmctl.run.Run.load`).
    """
    from pkmctl.run import Run, stop_reason
    from pkmctl.scenario import scenario_from_dict

    path = Path(path)
    run = Run.load(path, signals=("q_m", "tau"), purpose="to identify from", scenario=True)
    sc = scenario_from_dict(run.meta["scenario"])
    robot = sc.robot.robot()
    Ts = run.meta.get("Ts", sc.simulation.Ts)
    if not (isinstance(Ts, int | float) and not isinstance(Ts, bool) and math.isfinite(Ts) and Ts > 0):
        raise IdentificationError(f"{path}: its sampling period Ts = {Ts!r} is not a positive number of "
                                  f"seconds")
    try:
        q_m, tau = check_inputs(run.signals["q_m"], run.signals["tau"], float(Ts), robot.n_joints)
    except IdentificationError as err:
        raise IdentificationError(f"{path}: {err}") from None
    truth, notes = (scenario_truth(sc, robot) if run.has_truth else (None, ()))
    return RunLog(q_m, tau, float(Ts), robot, truth, f"{path.name} (scenario {sc.name})", notes,
                  stop_reason(run.meta), path)


def scenario_truth(scenario, robot) -> tuple[dict, tuple[str, ...]]:
    """The values a model of the logged torque should find, by parameter name (module docstring).

    Parameters
    ----------
    scenario : Scenario
        The simulated scenario.
    robot : Robot
        Its robot without payload.

    Returns
    -------
    truth : dict
        ``{"I_a1": …, "f_c1": …, "tau_offset1": …}`` (kg·m², N·m·s/rad, N, kg, N·m).
    notes : tuple of str
        Plant effects the truth leaves out.
    """
    from pkmctl.plant.actuation import per_motor

    p, n = scenario.plant, robot.n_joints
    truth = dict(zip(robot.regressor_names(), robot.with_payload(p.payload).base_parameters(), strict=True))
    gain = 1.0 + per_motor(p.torque_constant_error, n, 0.0, "torque_constant_error")
    extra = per_motor(p.viscous_extra, n, 0.0, "viscous_extra")
    coulomb = per_motor(p.coulomb, n, 0.0, "coulomb")
    offset = per_motor(p.torque_offset, n, 0.0, "torque_offset")
    for j in range(n):
        if f"f_v{j + 1}" in truth:
            truth[f"f_v{j + 1}"] += extra[j]
        truth[f"f_c{j + 1}"] = coulomb[j]
        truth[f"tau_offset{j + 1}"] = -offset[j]
    for name in truth:
        digits = name[len(name.rstrip("0123456789")):]
        truth[name] = float(truth[name] / (gain[int(digits) - 1] if digits else gain.mean()))
    notes = []
    if p.current_loop_hz > 0:
        notes.append(f"the plant's current loop ({p.current_loop_hz:g} Hz) lags the torque by about "
                     f"{1 / (2 * math.pi * p.current_loop_hz * scenario.simulation.Ts):.3g} periods more")
    if p.compute_delay > 0:
        notes.append(f"the computation delay ({p.compute_delay:g} of a period) lags the torque")
    return truth, tuple(notes)


@dataclass(frozen=True, eq=False)
class LogIdentification:
    """An identification from a log, its fit and its cross-validation.

    Attributes
    ----------
    result : Identification
        Estimates, standard deviations, settings.
    fit : CrossValidation
        Torque prediction error on the identification data itself.
    validation : CrossValidation or None
        Torque prediction error on the validation log.
    log, validation_log : RunLog, RunLog or None
        The data.
    checks : Plausibility
        Whether the estimates can serve as a model (:func:`pkmctl.identify.checks.plausibility`),
        with the run's early stop among the problems when it was forced.
    """

    result: Identification
    fit: CrossValidation
    validation: CrossValidation | None
    log: RunLog
    validation_log: RunLog | None = None
    checks: Plausibility = Plausibility()

    @property
    def usable(self) -> bool:
        """The estimates passed every check: the model may be used."""
        return self.checks.usable

    def to_json(self) -> dict:
        """Plain data for ``identification.json``: parameters, truth, errors, settings, fit, validation."""
        r = self.result

        def cv(c: CrossValidation | None):
            return None if c is None else {"relative_rms": c.relative_rms.tolist(), "overall": c.overall,
                                           "rms_Nm": c.rms.tolist(), "rows": c.rows}

        err = r.relative_error
        written = self.checks.written(r)
        params = [{"name": name, "unit": unit_of_parameter(name), "estimate": float(r.theta[i]),
                   "written": float(written[i]), "std": float(r.std[i]),
                   "std_random": float(r.std_random[i]), "std_processing": float(r.std_processing[i]),
                   "relative_std": float(r.relative_std[i]),
                   "truth": None if r.truth is None or math.isnan(r.truth[i]) else float(r.truth[i]),
                   "relative_error": None if err is None or math.isnan(err[i]) else float(err[i])}
                  for i, name in enumerate(r.names)]
        s = r.settings
        return {"source": r.source, "robot": r.robot_kind, "parameters": params,
                "settings": {"Ts": s.Ts, "cutoff_hz": s.cutoff_hz,
                             "parallel_cutoff_hz": s.decimation_cutoff_hz,
                             "decimation": s.decimation, "edge_samples": s.edge, "order": s.order,
                             "bandwidth_hz": None if math.isnan(s.bandwidth_hz) else s.bandwidth_hz,
                             "torque_delay_periods": s.torque_delay},
                "rank": r.rank, "condition": r.condition, "condition_normalised": r.condition_normalised,
                "rows": r.rows, "rows_removed": r.rows_removed, "raw_replaced": r.raw_replaced,
                "low_speed_samples": r.low_speed_samples, "residual_std_Nm": r.sigma_joint.tolist(),
                "passes": r.passes, "converged": r.converged, "processing_variants": r.variants,
                "usable": self.usable, "problems": list(self.checks.problems),
                "notes": list(self.checks.notes),
                "fit": cv(self.fit), "validation": cv(self.validation),
                "validation_source": self.validation_log.source if self.validation_log else None,
                "truth_notes": list(self.log.notes)}


def unit_of_parameter(name: str) -> str:
    """The unit of an identified parameter (``I_a2`` → ``kg·m²``); ``""`` if unknown.

    Parameters
    ----------
    name : str
        Parameter name, with or without its joint number (``I_a2``, ``f_v``).
    """
    return UNITS.get(name.rstrip("0123456789"), UNITS.get(name, ""))


def identify_log(path, *, validation=None, offsets: bool = False, cutoff_hz: float | None = None,
                 parallel_cutoff_hz: float | None = None, decimation: int | None = None,
                 torque_delay: float = 0.5, low_speed: float = 0.01, outlier_sigma: float = 3.0,
                 raw_outlier_sigma: float = 5.0, force: bool = False,
                 labels: dict | None = None) -> LogIdentification:
    """Identify a robot's base parameters, Coulomb friction and optional offsets from a run file.

    Parameters
    ----------
    path : str or Path
        The run file (``.npz`` of ``pkmctl run`` or ``pkmctl rt``).
    validation : str or Path, optional
        Another run file, on another trajectory of the same robot, for the cross-validation.
    offsets : bool
        Also identify a torque offset per motor.
    cutoff_hz : float, optional
        Differentiation cut-off, Hz (default: 8 × the parallel cut-off).
    parallel_cutoff_hz : float, optional
        Cut-off of the parallel filter of the torque and the regressor, Hz (default: 5 × the
        trajectory's bandwidth).
    decimation : int, optional
        One sample in ``decimation`` kept (default ``⌊f_s / (2 f_d)⌋``).
    torque_delay : float
        Lag of the applied torque behind the logged one, periods (0.5: zero-order hold).
    low_speed : float
        Samples with ``|q̇| ≤ low_speed`` rad/s are left out of their joint's equations.
    outlier_sigma, raw_outlier_sigma : float
        Outlier thresholds (:func:`pkmctl.identify.idim.identify`).
    force : bool
        Identify a run that was stopped early, and return estimates that fail the checks of
        :mod:`pkmctl.identify.checks` (their problems in ``checks``) instead of refusing them.
    labels : dict, optional
        Names of the settings in error messages (the command line's options).

    Returns
    -------
    LogIdentification

    Raises
    ------
    IdentificationError
        For a file that is not a run, a validation log of another robot or the identification log
        itself, bad settings, data that do not identify the model (the message names the
        parameters), or (without ``force``) a stopped run or estimates that fail the checks.
    """
    check_settings(cutoff_hz=cutoff_hz, decimation_cutoff_hz=parallel_cutoff_hz, decimation=decimation,
                   torque_delay=torque_delay, low_speed=low_speed, outlier_sigma=outlier_sigma,
                   raw_outlier_sigma=raw_outlier_sigma, labels=labels)
    log = load_log(path)
    forced = "force=True" if labels is None else _label(labels, "force")
    if log.stop and not force:
        raise IdentificationError(f"{log.path}: {log.stop}: its data end in a stop, not in the trajectory; "
                                  f"identify from a run that completed ({forced} identifies it anyway)")
    other = None
    if validation is not None:
        other = load_log(validation)
        _check_validation(log, other, labels)
    settings = filter_settings(log.q_m, log.Ts, cutoff_hz=cutoff_hz, decimation_cutoff_hz=parallel_cutoff_hz,
                               decimation=decimation, torque_delay=torque_delay, labels=labels)
    names = parameter_names(log.robot, offsets)
    truth = None if log.truth is None else {k: log.truth[k] for k in names}
    result = identify(log.q_m, log.tau, log.Ts, log.robot, offsets=offsets, settings=settings, truth=truth,
                      outlier_sigma=outlier_sigma, raw_outlier_sigma=raw_outlier_sigma, low_speed=low_speed,
                      source=log.source, labels=labels)
    fit = prediction_error(log.robot, result.theta, log.q_m, log.tau, log.Ts, offsets=offsets,
                           settings=settings, low_speed=low_speed)
    checks = plausibility(result, fit)
    if log.stop:
        checks = Plausibility((f"{log.stop}: its data end in a stop",) + checks.problems, checks.zeroed,
                              checks.notes)
    if not checks.usable and not force:
        raise IdentificationError(f"the estimates from {log.path.name} are not usable as a model: "
                                  f"{'; '.join(checks.problems)} ({forced} writes them, marked unusable)")
    check = None
    if other is not None:
        check = prediction_error(log.robot, result.theta, other.q_m, other.tau, other.Ts, offsets=offsets,
                                 settings=_validation_settings(other, settings), low_speed=low_speed)
    return LogIdentification(result, fit, check, log, other, checks)


def _label(labels: dict | None, name: str) -> str:
    return (labels or {}).get(name, name)


def _check_validation(log: RunLog, other: RunLog, labels: dict | None) -> None:
    """Refuse a validation log of another robot, or one that is the identification log itself."""
    option = _label(labels, "validation")
    if other.robot.kind != log.robot.kind or other.robot.n_joints != log.robot.n_joints:
        raise IdentificationError(f"the {option} log is of a {other.robot.kind}, the identification "
                                  f"log of a {log.robot.kind}")
    same_file = log.path is not None and other.path is not None and log.path.resolve() == other.path.resolve()
    if same_file or (other.q_m.shape == log.q_m.shape and np.array_equal(other.q_m, log.q_m)
                     and np.array_equal(other.tau, log.tau)):
        raise IdentificationError(f"the {option} log {other.path} holds the identification data themselves: "
                                  f"a cross-validation needs the log of another trajectory")
    if other.stop:
        raise IdentificationError(f"the {option} log {other.path}: {other.stop}: it cannot validate a model")


def _validation_settings(log: RunLog, settings: FilterSettings) -> FilterSettings:
    """Filters chosen from the validation trajectory's own bandwidth, with the identification's
    torque delay (another trajectory may be much faster than the exciting one)."""
    return filter_settings(log.q_m, log.Ts, torque_delay=settings.torque_delay)


def parameters_table(result: Identification) -> str:
    """A Markdown table: parameter, unit, truth (when known), estimate, relative std, relative error.

    Parameters
    ----------
    result : Identification
        The identification: names, estimates, relative standard deviations and the truth when known.
    """
    err = result.relative_error
    head = ["parameter", "unit"] + (["truth"] if result.truth is not None else []) + ["estimate", "rel. std"]
    head += ["rel. error"] if err is not None else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, name in enumerate(result.names):
        row = [name, unit_of_parameter(name)]
        if result.truth is not None:
            row.append(f"{result.truth[i]:.5g}")
        row += [f"{result.theta[i]:.5g}", f"{100 * result.relative_std[i]:.3g} %"]
        if err is not None:
            row.append("—" if math.isnan(err[i]) else f"{100 * err[i]:+.3g} %")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def write_outputs(ident: LogIdentification, out: Path) -> list[Path]:
    """``identified.toml``, ``parameters.md``, ``identification.json`` and ``torque_prediction.png``.

    Parameters
    ----------
    ident : LogIdentification
        The identification.
    out : Path
        The folder (a staging folder: every file is complete when this returns).

    Returns
    -------
    list of Path
    """
    from pkmctl.output import write_json

    out = Path(out)
    warnings = [] if ident.usable else (
        ["NOT USABLE AS A MODEL: do not pass this file to --with. It failed these checks:"]
        + [f"  - {p}" for p in ident.checks.problems])
    toml = ident.result.to_toml(theta=ident.checks.written(ident.result),
                                warnings=warnings + list(ident.checks.notes))
    model_source = f"source = {json.dumps('IDIM-WLS from ' + ident.log.source, ensure_ascii=False)}\n"
    (out / "identified.toml").write_text(toml + model_source, encoding="utf-8")
    lines = [f"# Identified parameters of the {ident.result.robot_kind}", "",
             f"Data: {ident.log.source}; {ident.result.settings.describe()}.", "",
             parameters_table(ident.result), "", f"Fit: {ident.fit}."]
    if ident.validation is not None:
        lines.append(f"Cross-validation on {ident.validation_log.source}: {ident.validation}.")
    lines += [f"Note: {n}." for n in ident.log.notes + ident.checks.notes]
    lines += [f"**Not usable as a model**: {p}." for p in ident.checks.problems]
    (out / "parameters.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    files = [out / "identified.toml", out / "parameters.md",
             write_json(out / "identification.json", ident.to_json())]
    return files + torque_figure(ident, out / "torque_prediction")


def torque_figure(ident: LogIdentification, path: Path) -> list[Path]:
    """Measured (filtered, decimated) against predicted torque per joint, on the validation log if
    there is one, else on the identification data.

    Parameters
    ----------
    ident : LogIdentification
        The identification from logs (its fit, and its cross-validation when there is a validation log).
    path : Path
        Where to write the figure, without suffix (``path.png`` is written).
    """
    from pkmctl.plotting import save_figure, subplots

    cv, where = ((ident.validation, f"cross-validation on {ident.validation_log.source}")
                 if ident.validation is not None else (ident.fit, f"fit on {ident.log.source}"))
    n = cv.measured.shape[1]
    fig, axes = subplots(n, 1, figsize=(9, 2.4 * n + 0.6), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(cv.t, cv.measured[:, j], lw=1.0, marker=".", ms=3, label="measured (filtered)")
        ax.plot(cv.t, cv.predicted[:, j], lw=0.9, ls="--", label="identified model")
        ax.plot(cv.t, cv.measured[:, j] - cv.predicted[:, j], lw=0.7, color="0.5", label="error")
        ax.set_ylabel(f"τ{j + 1} [N·m]")
        ax.set_title(f"joint {j + 1}: error {100 * cv.relative_rms[j]:.2g} % RMS", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"Torque prediction, {where}", fontsize=10)
    return save_figure(fig, path)
