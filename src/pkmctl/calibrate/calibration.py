"""One calibration from logs, end to end: read, estimate the delay, choose the parameters, fit, report.

:func:`calibrate` reads every log (:mod:`pkmctl.calibrate.logs`) and the validation log before
anything runs, parses the parameters against the first log's scenario, estimates each signal's
noise (:mod:`pkmctl.calibrate.noise`) and the actuation delay (:mod:`pkmctl.calibrate.delay`), fits
(:mod:`pkmctl.calibrate.fit`) and measures the fit of every logged signal before and after — and of
the validation log, which the fit never saw. The result (:class:`Calibration`) is in the keys' units.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.calibrate.delay import delay_grid, refine_minimum
from pkmctl.calibrate.fit import NOISE_SEEDS, FitResult, fit
from pkmctl.calibrate.logs import CalibrationLog, check_same_robot, load_calibration_log
from pkmctl.calibrate.model import (
    FAILED_RESIDUAL,
    MODEL_SETTINGS,
    Model,
    log_settings,
    model_data,
    noise_settings,
)
from pkmctl.calibrate.noise import encoder_noise_counts, noise_levels
from pkmctl.calibrate.parameters import (
    DELAY,
    Parameter,
    apply,
    default_parameters,
    parse_parameter,
    prior_value,
)
from pkmctl.errors import PkmctlError

__all__ = ["Calibration", "calibrate", "fit_figures"]


@dataclass
class Calibration:
    """The outcome of :func:`calibrate` (values in the keys' units).

    Attributes
    ----------
    logs : list of CalibrationLog
        The calibration logs.
    params : list of Parameter
        The parameters.
    prior, value, std : ndarray, shape (m,)
        Prior, estimate (the prior where not identifiable) and standard deviation (NaN there).
    interval : ndarray, shape (m, 2)
        95 % intervals (NaN where not identifiable).
    reasons : list of str
        Why each parameter is not identifiable ("" when it is).
    fit : FitResult
        The fit in unit coordinates.
    delay_scan : float
        The delay estimated first by the output-error scan, periods.
    noise_counts : float or None
        The encoders' noise estimated from the logs, RMS counts (None: not quantized).
    figures : dict
        ``{"before": …, "after": …}``: per log, per signal column, NRMSE and VAF.
    validation : dict or None
        The same for the validation log.
    runs : dict
        The model runs before and after, per log (for the figures).
    seconds : float
        Wall time of the whole calibration, s.
    """

    logs: list
    params: list
    prior: np.ndarray
    value: np.ndarray
    std: np.ndarray
    interval: np.ndarray
    reasons: list
    fit: FitResult
    delay_scan: float
    noise_counts: float | None
    sigmas: list
    figures: dict
    validation: dict | None = None
    validation_log: CalibrationLog | None = None
    runs: dict = field(default_factory=dict)
    seconds: float = 0.0
    workers: int = 1
    model_settings: list | None = None

    @property
    def identifiable(self) -> np.ndarray:
        """Which parameters were estimated."""
        return self.fit.free

    def overlay_items(self) -> list[tuple[str, object]]:
        """The overlay's ``(section.key, value)`` pairs: the estimated parameters (the others stay the
        scenario's), the plant model they need, the estimated encoder noise."""
        data = self.logs[0].data
        chosen = [p for p, f in zip(self.params, self.identifiable, strict=True) if f]
        values = [v for v, f in zip(self.value, self.identifiable, strict=True) if f]
        items = apply(chosen, values, data, self.logs[0].n_motors)
        if any(p.key in ("plant.f_n", "plant.zeta") for p in chosen):
            items.insert(0, ("plant.model", "flexible"))
        if self.noise_counts is not None:
            items.append(("sensor.noise_counts", round(float(self.noise_counts), 6)))
        return items


def _parameters(texts, log: CalibrationLog, delay: float) -> list[Parameter]:
    if not texts:
        return default_parameters(log.data, log.n_motors, delay)
    params = [parse_parameter(t, log.data, log.n_motors) for t in texts]
    names = [p.name for p in params]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise PkmctlError(f"--param {twice[0]} is given twice")
    keys = {p.key for p in params}
    for p in params:
        if p.index is None and p.per_motor and any(q.key == p.key and q.index is not None for q in params):
            raise PkmctlError(f"--param {p.key} is given whole and per motor")
    if DELAY in keys and ("plant.compute_delay" in keys):
        raise PkmctlError(f"--param {DELAY} and plant.compute_delay set the same delay: give one")
    return params


def _delay_estimate(logs: list[CalibrationLog], model: Model) -> float:
    """The actuation delay (periods), estimated first (:mod:`pkmctl.calibrate.delay`)."""
    from pkmctl.calibrate.fit import cost_of

    scan = Model(
        model.datas,
        model.measured,
        model.sigmas,
        [Parameter(DELAY, None, 0.0, 10.0)],
        model.n_motors,
        model.settings,
    )
    grid = delay_grid()
    residuals = scan([[d] for d in grid])
    failed = [bool(np.all(r >= FAILED_RESIDUAL)) for r in residuals]
    costs = np.array([np.inf if bad else cost_of(r) for r, bad in zip(residuals, failed, strict=True)])
    if all(failed):
        raise PkmctlError(f"{logs[0].path}: the prior model of this log does not run at any delay")
    return refine_minimum(grid, costs)


def fit_figures(measured: dict, run) -> dict:
    """Per signal column: NRMSE (rms of the error over the signal's standard deviation) and VAF (%).

    Parameters
    ----------
    measured : dict of str to ndarray
        Logged signals ``(N, columns)``.
    run : Run or Exception
        The model's run (an exception: no figures).
    """
    out = {}
    if isinstance(run, Exception):
        return out
    for name, y in measured.items():
        sim = np.asarray(run[name], dtype=float)
        sim = sim[:, None] if sim.ndim == 1 else sim
        k = min(sim.shape[0], y.shape[0])
        for c in range(y.shape[1]):
            e = y[:k, c] - sim[:k, c]
            var = float(np.var(y[:k, c]))
            out[f"{name}.{c + 1}"] = {
                "nrmse": float(np.sqrt(np.mean(e**2) / var)) if var else math.nan,
                "vaf_percent": 100.0 * (1.0 - float(np.var(e)) / var) if var else math.nan,
                "rms_error": float(np.sqrt(np.mean(e**2))),
            }
    return out


def _model_of(logs: list[CalibrationLog], params: list[Parameter]) -> Model:
    sigmas = [noise_levels(log.signals, log.resolution) for log in logs]
    counts = [_noise_counts([log]) or 0.0 for log in logs]
    settings = [noise_settings(log.data, c, log.resolution) for log, c in zip(logs, counts, strict=True)]
    recorded = [log_settings(log.data, c) for log, c in zip(logs, counts, strict=True)]
    return Model(
        [log.data for log in logs], [log.signals for log in logs], sigmas, params, logs[0].n_motors, settings,
        recorded,
    )


def calibrate(
    paths,
    *,
    params=None,
    layers=(),
    validate=None,
    seed: int = 0,
    points: int | None = None,
    noise_seeds: int = NOISE_SEEDS,
    workers: int = 1,
    scheduler: str | None = None,
    tls=None,
    journal_dir: Path | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Calibration:
    """Calibrate the scenario's numeric keys to the logs (module docstring).

    Parameters
    ----------
    paths : sequence of str or Path
        Logs (``.npz`` or ``.mcap`` of ``pkmctl run`` or ``pkmctl rt``).
    params : sequence of str, optional
        ``--param`` texts (:func:`pkmctl.calibrate.parameters.parse_parameter`); default set if none.
    layers : sequence of Path
        ``--with`` files laid over each log's scenario (the prior).
    validate : str or Path, optional
        Another log, predicted with the calibrated model and never fitted.
    seed : int
        Seed of the global stage.
    points : int, optional
        Candidates of the global stage.
    noise_seeds : int
        Parametric bootstrap replicates (the logs and the model's noise redrawn) refitted for the
        intervals (:func:`pkmctl.calibrate.fit.replicate_std`; 0: none).
    workers : int
        Local processes (1: this process, each batch on every core through Numba's threads).
    scheduler : str, optional
        Dask scheduler address instead.
    tls : TLS, optional
        Certificates of a ``tls://`` scheduler.
    journal_dir : Path, optional
        Where the global stage is journaled for a restart (:mod:`pkmctl.calibrate.journal`); the
        folder is created only once every input has been checked.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Raises
    ------
    PkmctlError
        Before any run for bad input (naming it).
    """
    from pkmctl.sweep import executor

    start = time.perf_counter()
    report = progress or (lambda *_: None)
    if not paths:
        raise PkmctlError("give at least one log to calibrate from")
    logs = [load_calibration_log(p, layers) for p in paths]
    val = load_calibration_log(validate, layers) if validate else None
    check_same_robot(logs, val)
    user = list(params or [])
    for text in user:  # every parameter checked before anything runs
        parse_parameter(text, logs[0].data, logs[0].n_motors)
    report("delay scan", 0, 1)
    delay = _delay_estimate(logs, _model_of(logs, []))
    chosen = _parameters(user, logs[0], delay)
    prior = np.array(
        [delay if p.key == DELAY else prior_value(p, logs[0].data, logs[0].n_motors) for p in chosen]
    )
    prior = np.clip(prior, [p.low for p in chosen], [p.high for p in chosen])
    model = _model_of(logs, chosen)
    u_prior = np.array([p.to_unit(v) for p, v in zip(chosen, prior, strict=True)])
    ex = executor(workers, scheduler, tls)
    journal = None
    try:
        if journal_dir is not None:
            from pkmctl.calibrate.journal import Journal

            journal = Journal(journal_dir, _manifest(logs, chosen, prior, seed, points))
        result = fit(
            model, ex, u_prior, seed=seed, points=points, chunks=ex.workers, journal=journal,
            noise_seeds=noise_seeds, progress=report,
        )
    finally:
        ex.close()
    value = np.array([p.from_unit(x) for p, x in zip(chosen, result.u, strict=True)])
    value = np.where(result.free, value, prior)  # not identifiable: the prior itself, not its round trip
    std, interval = _intervals(chosen, result, value)
    report("fit figures", 0, 1)
    runs = model.runs([prior, value])
    figures = {
        "before": {str(log.path): fit_figures(log.signals, r) for log, r in zip(logs, runs[0], strict=True)},
        "after": {str(log.path): fit_figures(log.signals, r) for log, r in zip(logs, runs[1], strict=True)},
    }
    validation = None
    if val is not None:
        vmodel = _model_of([val], chosen)
        vruns = vmodel.runs(
            [[prior_value(p, val.data, val.n_motors) if p.key != DELAY else delay for p in chosen], value]
        )
        validation = {
            "log": str(val.path),
            "before": fit_figures(val.signals, vruns[0][0]),
            "after": fit_figures(val.signals, vruns[1][0]),
        }
    cal = Calibration(
        logs,
        chosen,
        prior,
        value,
        std,
        interval,
        result.reasons,
        result,
        delay,
        _noise_counts(logs),
        model.sigmas,
        figures,
        validation,
        val,
        {"before": runs[0], "after": runs[1]},
        0.0,
        ex.workers,
        model.settings,
    )
    cal.seconds = time.perf_counter() - start
    return cal


def _intervals(
    params: list[Parameter], result: FitResult, value: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations and 95 % intervals in the keys' units (NaN where not identifiable)."""
    m = len(params)
    std, interval = np.full(m, np.nan), np.full((m, 2), np.nan)
    free = np.flatnonzero(result.free)
    q95 = result.final.q95()
    for k, i in enumerate(free):
        p, su, q = params[i], float(result.final.std[k]), float(q95[k])
        std[i] = su * p.scale(value[i])
        u = result.u[i]
        interval[i] = [p.from_unit(u - q * su), p.from_unit(u + q * su)]
    return std, interval


def _noise_counts(logs: list[CalibrationLog]) -> float | None:
    """The encoders' noise (RMS counts) from the logs, or None when they are not quantized."""
    if not logs[0].resolution:
        return None
    values = [encoder_noise_counts(log.signals["q_m"], log.resolution, 1.0 / log.resolution) for log in logs]
    return float(np.mean(values))


def _manifest(logs, params, prior, seed, points) -> dict:
    import hashlib

    digest = hashlib.sha256()
    for log in logs:
        for name, s in log.signals.items():
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(s).tobytes())
    return {
        "logs": [str(log.path) for log in logs],
        "signals_sha256": digest.hexdigest(),
        "params": [p.to_json() for p in params],
        "prior": [float(v) for v in prior],
        "seed": seed,
        "points": points,
        "model": [list(kv) for kv in MODEL_SETTINGS],
    }  # the noise settings follow from the signals


def prediction_data(cal: Calibration, data: dict) -> dict:
    """A scenario's data with the calibrated overlay laid over it (what ``--with calibrated.toml`` runs).

    Parameters
    ----------
    cal : Calibration
        The calibration.
    data : dict
        Scenario data.
    """
    from pkmctl.scenario import set_keys

    return set_keys(data, cal.overlay_items())[0]


__all__ += ["prediction_data", "model_data"]
