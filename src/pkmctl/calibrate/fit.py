"""The fit: a global start, bounded nonlinear least squares, and the identifiability loop.

1. **Global start.** A Latin hypercube of :func:`start_points` candidates over the bounds (in unit
   coordinates, seeded), with the prior among them, evaluated in parallel through the sweep engine's
   executor; the best :data:`LOCAL_STARTS` (lowest ``½‖r‖²``) each start a local fit,
   and the lowest end is kept. Each evaluated candidate is appended
   to the journal as soon as its chunk finishes: a calibration restarted with the same command
   skips the candidates already evaluated (:mod:`pkmctl.calibrate.journal`).
2. **Local fit.** SciPy's ``least_squares`` (trust-region reflective, bounded to the unit box) on the
   weighted residuals, with a forward-difference Jacobian whose columns run as one batch. One more
   local fit is **continued over growing horizons** from the best candidate (:func:`continued`): the
   first :data:`HORIZON_FIRST` samples of every log, then twice as many, up to the whole logs. A
   lightly damped mode makes the output error multimodal in its frequency, with minima about ``1/T``
   apart over a horizon ``T``; over a short horizon the basin is wide, and each longer horizon's
   basin holds the shorter one's optimum (the continuation of multiple-shooting and
   prediction-error practice for oscillatory systems).
3. **Identifiability.** At the optimum the Jacobian is taken again by central differences, and
   :func:`pkmctl.calibrate.uncertainty.uncertainty` gives the covariance and the verdicts; a
   parameter that is not identifiable is put back at its prior and left out, the others refitted,
   until every remaining one is identifiable.
4. **Jackknife and noise replicates.** The fit is repeated with each of :data:`JACKKNIFE_BLOCKS`
   blocks of the log left out (:func:`jackknife_std`), and its local stage on ``noise_seeds``
   parametric bootstrap replicates: the logs simulated at the estimate with their noise and the
   model's redrawn (:func:`replicate_std`). Each standard deviation is the largest of the
   sandwich's, the jackknife's and the replicates', and each interval the widest of theirs, with
   Student's quantile for the refits' few degrees of freedom
   (:func:`pkmctl.calibrate.uncertainty.combined_std`); a parameter whose
   interval then spans more than half its range is reported not determined (left at its prior in
   the overlay).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pkmctl.calibrate.journal import journaled_costs
from pkmctl.calibrate.model import Model
from pkmctl.calibrate.uncertainty import SPAN_LIMIT, Uncertainty, combined_std, uncertainty

__all__ = ["FitResult", "fit", "start_points"]

STEP = 1e-3
"""Finite-difference step of the Jacobian, unit coordinates (0.1 % of a parameter's range)."""
LOCAL_STARTS = 3
"""Local fits run, from the best candidates of the global stage (the lowest end is kept)."""
HORIZON_FIRST = 100
"""Samples per log of the first horizon of :func:`continued` (50 ms at 2 kHz). Measured on a 0.4 s
log with the platform accelerometer: over 20–120 Hz the arms' bending frequency has 32 local minima
of the cost, 2.5–3.5 Hz apart, and the basin of the truth (55 Hz) is 0.7 Hz wide; over the first
50 ms there is one basin, 20–69 Hz."""
MAX_ROUNDS = 6
"""Most rounds of the identifiability loop."""
JACKKNIFE_BLOCKS = 4
"""Blocks of the jackknife (:func:`jackknife_std`)."""
NOISE_SEEDS = 4
"""Parametric bootstrap replicates whose fits give :func:`replicate_std` (default)."""
RIDGE_STEP = 0.1
"""How far each replicate's extra start lies from the estimate along the cost's flattest direction
(:func:`replicate_std`), unit coordinates: a tenth of the search box."""
OTHER_BASIN = 3.0
"""Ratio to the lowest end's cost beyond which a local fit's end lay in another basin: its start is
not refitted on the replicates (:func:`in_the_basin`; measured on the tests' five unknowns, such ends
cost 7–8 times the estimate's, and a replicate's ends within the basin 0.6–1.4 times)."""
JACKKNIFE_NFEV = 8
"""Most iterations of each jackknife fit (it starts at the estimate)."""


def start_points(m: int) -> int:
    """Candidates of the global stage for ``m`` parameters: ``max(16, 4 m)``.

    Parameters
    ----------
    m : int
        Number of free parameters.
    """
    return max(16, 4 * m)


@dataclass
class FitResult:
    """What the fit found, in unit coordinates.

    Attributes
    ----------
    u : ndarray, shape (m,)
        The estimate (the prior for a parameter left out).
    u_prior : ndarray, shape (m,)
        The prior.
    free : ndarray of bool, shape (m,)
        Parameters estimated (the others are not identifiable and stay at the prior).
    reasons : list of str
        Why each parameter left out is not identifiable ("" for the others).
    final : Uncertainty
        Covariance and verdicts of the free parameters (the last round).
    first : Uncertainty
        Those of every parameter at the first optimum (the report's correlation matrix).
    cost_prior, cost_start, cost : float
        ``½‖r‖²`` at the prior, at the global start and at the estimate.
    evaluations : int
        Model evaluations (each one run per log).
    seconds : dict
        Wall time per stage, s.
    global_points : int
        Candidates of the global stage.
    resumed : int
        Of them, found in the journal of an earlier run.
    replicates_run : int
        Noise replicates that ran (:func:`replicate_std`).
    """

    u: np.ndarray
    u_prior: np.ndarray
    free: np.ndarray
    reasons: list
    final: Uncertainty
    first: Uncertainty
    cost_prior: float
    cost_start: float
    cost: float
    evaluations: int = 0
    seconds: dict = field(default_factory=dict)
    global_points: int = 0
    resumed: int = 0
    replicates_run: int = 0


class Evaluator:
    """Evaluates candidates (unit coordinates) through an executor, counting them, caching the last."""

    def __init__(self, model: Model, ex, chunks: int = 1):
        self.model, self.ex, self.chunks = model, ex, max(1, chunks)
        self.count = 0
        self._cache: dict[bytes, np.ndarray] = {}

    def values(self, u) -> list[float]:
        """Unit coordinates → values in the keys' units.

        Parameters
        ----------
        u : array_like
            Unit coordinates of a candidate, one per parameter, each in [0, 1].
        """
        return [p.from_unit(x) for p, x in zip(self.model.params, u, strict=True)]

    def residuals(self, us: list[np.ndarray]) -> list[np.ndarray]:
        """The weighted residual vectors at ``us``, in parallel chunks.

        Parameters
        ----------
        us : list of ndarray
            The candidates' unit coordinates (each in [0, 1] per parameter); cached ones are not rerun.
        """
        found = {np.asarray(u).tobytes(): self._cache.get(np.asarray(u).tobytes()) for u in us}
        todo = list({k: u for u in us if found[(k := np.asarray(u).tobytes())] is None}.items())
        if todo:
            size = -(-len(todo) // self.chunks)
            chunks = [[self.values(u) for _, u in todo[i : i + size]] for i in range(0, len(todo), size)]
            flat = [r for part in self.ex.map(self.model, chunks) for r in part]
            self.count += len(todo)
            if len(self._cache) > 256:
                self._cache.clear()
            for (k, _), r in zip(todo, flat, strict=True):
                self._cache[k] = found[k] = r
        return [found[np.asarray(u).tobytes()] for u in us]

    def one(self, u) -> np.ndarray:
        """The residual vector at ``u``.

        Parameters
        ----------
        u : array_like
            Unit coordinates of a candidate, one per parameter, each in [0, 1].
        """
        return self.residuals([np.asarray(u, dtype=float)])[0]


def cost_of(r: np.ndarray) -> float:
    """``½‖r‖²``.

    Parameters
    ----------
    r : ndarray
        Weighted residual vector (dimensionless).
    """
    return 0.5 * float(r @ r)


def jacobian(ev: Evaluator, u: np.ndarray, free: np.ndarray, central: bool = False) -> np.ndarray:
    """The Jacobian of the residuals in the free unit coordinates (forward or central differences,
    one-sided at a bound), all columns evaluated together.

    Parameters
    ----------
    ev : Evaluator
        Evaluates the residuals.
    u : ndarray
        Unit coordinates of a candidate, one per parameter, each in [0, 1].
    free : ndarray of bool
        Which parameters are free (the Jacobian has one column per free one).
    central : bool
        Central differences where both steps stay in [0, 1]; else forward (backward at the upper bound).
    """
    idx = np.flatnonzero(free)
    points, steps = [], []
    for i in idx:
        h = STEP
        up, down = u.copy(), u.copy()
        if central and u[i] - h >= 0 and u[i] + h <= 1:
            up[i] += h
            down[i] -= h
            points += [up, down]
            steps.append((2 * h, 2))
        else:
            if u[i] + h > 1:
                h = -h
            up[i] += h
            points.append(up)
            steps.append((h, 1))
    base = ev.one(u)
    results = ev.residuals(points)
    J = np.empty((base.size, idx.size))
    k = 0
    for col, (h, used) in enumerate(steps):
        J[:, col] = (results[k] - (results[k + 1] if used == 2 else base)) / h
        k += used
    return J


def _local(ev: Evaluator, u0: np.ndarray, free: np.ndarray, max_nfev: int, mask=None) -> np.ndarray:
    """``least_squares`` over the free coordinates from ``u0`` (the others held); ``mask`` (0/1 per
    residual) leaves residuals out."""
    from scipy.optimize import least_squares

    idx = np.flatnonzero(free)
    if not idx.size:
        return u0.copy()
    w = 1.0 if mask is None else mask

    def full(x):
        u = u0.copy()
        u[idx] = x
        return u

    res = least_squares(
        lambda x: ev.one(full(x)) * w,
        u0[idx],
        jac=lambda x: jacobian(ev, full(x), free) * (w if mask is None else w[:, None]),
        bounds=(0.0, 1.0),
        method="trf",
        x_scale=1.0,
        ftol=1e-8,
        xtol=1e-8,
        gtol=1e-10,
        max_nfev=max_nfev,
    )
    return full(res.x)


def continued(ev: Evaluator, u0: np.ndarray, free: np.ndarray, max_nfev: int,
              first: int = HORIZON_FIRST) -> np.ndarray:
    """The local fit from ``u0`` continued over growing horizons: the first ``first`` samples of every
    log, then twice as many, …, then the whole logs, each fit starting where the shorter one ended.

    Parameters
    ----------
    ev : Evaluator
        The model's residuals.
    u0 : ndarray, shape (m,)
        The start, unit coordinates.
    free : ndarray of bool, shape (m,)
        The coordinates fitted (the others held).
    max_nfev : int
        Most iterations of each horizon's fit (measured: 10 left one log seed of four in a
        shorter horizon's local minimum).
    first : int
        Samples of the first horizon, per log.
    """
    index = ev.model.samples_in_log()
    u, h = u0.copy(), first
    while h <= index.max():
        u = _local(ev, u, free, max_nfev, (index < h).astype(float))
        h *= 2
    return _local(ev, u, free, max_nfev)


def _local_stage(ev: Evaluator, starts: list[np.ndarray], free: np.ndarray, max_nfev: int,
                 best: np.ndarray) -> tuple[np.ndarray, float, list[float]]:
    """The local fits from ``starts`` and the fit continued over growing horizons from ``best``: the
    lowest end, its cost, and every end's cost (the continued fit's last).

    Parameters
    ----------
    ev : Evaluator
        The model's residuals.
    starts : list of ndarray
        Starts of the plain local fits, unit coordinates.
    free : ndarray of bool
        The coordinates fitted (the others held).
    max_nfev : int
        Most iterations of each fit.
    best : ndarray
        The start of the fit over growing horizons.
    """
    ends = [*(_local(ev, s, free, max_nfev) for s in starts), continued(ev, best, free, max_nfev)]
    costs = [cost_of(ev.one(end)) for end in ends]
    k = int(np.argmin(costs))
    return ends[k], costs[k], costs


def in_the_basin(starts: list[np.ndarray], costs: list[float]) -> list[np.ndarray]:
    """The starts of the local stage worth refitting on a replicate: those whose ends cost at most
    :data:`OTHER_BASIN` times the lowest end's, and the continued fit's start (the last), always.

    Parameters
    ----------
    starts : list of ndarray
        The local stage's starts (the last: the start of the fit over growing horizons).
    costs : list of float
        Their ends' costs ``½‖r‖²``, in the same order.
    """
    low = min(costs)
    return [s for s, c in zip(starts[:-1], costs[:-1], strict=True) if c <= OTHER_BASIN * low] + starts[-1:]


def flattest_direction(J: np.ndarray) -> np.ndarray:
    """The unit vector of the free coordinates along which the cost's quadratic model ``½‖J δ‖²`` rises
    least: the right singular vector of ``J`` with the smallest singular value (sign: its largest
    component positive).

    Parameters
    ----------
    J : ndarray, shape (rows, m)
        Jacobian of the weighted residuals in the free unit coordinates.
    """
    if not J.shape[1]:
        return np.zeros(0)
    d = np.linalg.svd(J, full_matrices=False)[2][-1]
    return d * np.sign(d[np.argmax(np.abs(d))])


def replicate_std(ev: Evaluator, u: np.ndarray, starts: list[np.ndarray], free: np.ndarray, max_nfev: int,
                  seeds: int = NOISE_SEEDS, progress=None, ridge: np.ndarray | None = None
                  ) -> tuple[np.ndarray, int]:
    """The standard deviation of the free coordinates over parametric bootstrap replicates.

    The estimate depends on two realisations of the encoder noise: the log's own, through the real
    closed loop and the encoders' quantization, and the one the model draws. The cost's valleys are
    rugged, with shallow local minima whose places move with both, so the Jacobian's sandwich and the
    jackknife (refits within the one log) miss most of the spread. Each replicate ``b`` simulates
    every log at the estimate as it was recorded, with the log's noise and the model's drawn from
    other seeds (:meth:`~pkmctl.calibrate.model.Model.replicate`), and runs the local stage on it
    again: from the same starts that ended in the estimate's basin (:func:`in_the_basin`; the
    parameters not free held), from the estimate, and from the
    estimate displaced along the cost's flattest direction (``ridge``, :func:`flattest_direction`) by
    :data:`RIDGE_STEP`, on alternate sides for alternate replicates, the lowest end kept. Along a
    ridge (two parameters that act alike, as an actuation delay and a current loop's lag do) a refit
    from the estimate alone stays in the estimate's own minimum. Then ``σ² = Σ_b (u_b − û)² / B``
    over the ``B`` replicates that ran, around the estimate (the bootstrap's truth), with ``B``
    degrees of freedom: a root-mean-square error, which holds the bootstrap's bias too (its ``χ²_B``
    is exact for unbiased replicates only). Starting a replicate's refit at ``û``, its own truth,
    which the estimator never starts from, can make the spread smaller than the estimator's.

    Measured on the tests' five unknowns over 20 log seeds: a refit with the model's noise alone
    redrawn left the delay's 95 % intervals covering the truth 14 times of 20. In a missed seed every
    realisation of the model's noise preferred the same place on the ridge (1.05 periods against the
    truth's 1.43): the log's realisation, which only a replicate of the log redraws, had put it there.
    With the replicates: 16 of 20 (every parameter: 90 of 100, against 87).

    Parameters
    ----------
    ev : Evaluator
        The model's evaluator.
    u : ndarray, shape (m,)
        The estimate, unit coordinates.
    starts : list of ndarray
        The local stage's starts (the last: the start of the fit over growing horizons).
    free : ndarray of bool, shape (m,)
        The estimated coordinates.
    max_nfev : int
        Most iterations of each local fit.
    seeds : int
        Replicates ``B`` asked for.
    progress : callable, optional
        ``progress(stage, done, total)``.
    ridge : ndarray, shape (free count,), optional
        The unit direction of the free coordinates the refits also start along (None: none).

    Returns
    -------
    std : ndarray, shape (free count,)
        ``σ_u`` (zeros when no replicate ran).
    count : int
        Replicates that ran (a log's replicate that does not run to its length is left out).
    """
    idx = np.flatnonzero(free)
    if not idx.size or seeds < 1:
        return np.zeros(idx.size), 0
    held = [np.where(free, s, u) for s in starts]
    ends = []
    for b in range(1, seeds + 1):
        model = ev.model.replicate(ev.values(u), b)
        if model is not None:
            other = Evaluator(model, ev.ex, ev.chunks)
            more = [u]
            if ridge is not None and ridge.size:
                displaced = u.copy()
                displaced[idx] = np.clip(u[idx] + (-1) ** b * RIDGE_STEP * ridge, 0.0, 1.0)
                more.append(displaced)
            ends.append(_local_stage(other, [*held[:-1], *more], free, max_nfev, held[-1])[0][idx])
            ev.count += other.count
        if progress:
            progress("noise replicates", b, seeds)
    if not ends:
        return np.zeros(idx.size), 0
    return np.sqrt(np.mean((np.array(ends) - u[idx]) ** 2, axis=0)), len(ends)


def jackknife_std(
    ev: Evaluator,
    u: np.ndarray,
    free: np.ndarray,
    instants: np.ndarray,
    count: int,
    blocks: int = JACKKNIFE_BLOCKS,
    progress=None,
) -> np.ndarray:
    """The delete-one-block jackknife's standard deviation of the free coordinates.

    The log's instants are cut into ``blocks`` consecutive blocks; the fit is repeated from ``u``
    with each block's residuals left out, and ``σ² = (B − 1)/B Σ_b (u_b − ū)²``. Unlike the Jacobian's
    sandwich it sees what the residuals' model misses: measured on the five unknowns of the tests, the
    delay and the current loop moved between noise seeds five times more than the sandwich said.

    Parameters
    ----------
    ev : Evaluator
        The model's evaluator.
    u : ndarray
        The estimate, unit coordinates.
    free : ndarray of bool
        The estimated coordinates.
    instants : ndarray of int
        The instant of each residual.
    count : int
        Number of instants.
    blocks : int
        Number of blocks ``B``.
    progress : callable, optional
        ``progress(stage, done, total)``.
    """
    idx = np.flatnonzero(free)
    if not idx.size:
        return np.zeros(0)
    ends = np.linspace(0, count, blocks + 1).astype(int)
    estimates = []
    for b in range(blocks):
        mask = ((instants < ends[b]) | (instants >= ends[b + 1])).astype(float)
        estimates.append(_local(ev, u, free, JACKKNIFE_NFEV, mask)[idx])
        if progress:
            progress("jackknife", b + 1, blocks)
    est = np.array(estimates)
    return np.sqrt((blocks - 1) / blocks * np.sum((est - est.mean(axis=0)) ** 2, axis=0))


def fit(
    model: Model,
    ex,
    u_prior: np.ndarray,
    *,
    seed: int = 0,
    points: int | None = None,
    chunks: int = 1,
    journal=None,
    max_nfev: int = 40,
    noise_seeds: int = NOISE_SEEDS,
    progress: Callable[[str, int, int], None] | None = None,
) -> FitResult:
    """Calibrate: global start, local fit, identifiability loop (module docstring).

    Parameters
    ----------
    model : Model
        The output-error model.
    ex : LocalExecutor or DaskExecutor
        Where candidates run (:func:`pkmctl.sweep.executor`).
    u_prior : ndarray, shape (m,)
        The prior, unit coordinates.
    seed : int
        Seed of the Latin hypercube.
    points : int, optional
        Candidates of the global stage (default :func:`start_points`).
    chunks : int
        Chunks each set of candidates is split into (one per worker).
    journal : Journal, optional
        Where the global stage's evaluations are kept and found again on a restart.
    max_nfev : int
        Most iterations of each local fit.
    noise_seeds : int
        Noise replicates refitted for :func:`replicate_std` (0: none).
    progress : callable, optional
        ``progress(stage, done, total)``.
    """
    from scipy.stats import qmc

    report = progress or (lambda *_: None)
    ev = Evaluator(model, ex, chunks)
    m = u_prior.size
    seconds = {}
    t0 = time.perf_counter()
    n = points or start_points(m)
    cands = [u_prior.copy(), *qmc.LatinHypercube(d=m, seed=seed).random(n)]
    report("global start", 0, len(cands))
    costs, resumed = journaled_costs(
        lambda us: [cost_of(r) for r in ev.residuals(us)], cands, journal, step=max(1, chunks * 4),
        progress=lambda done, total: report("global start", done, total),
    )
    best = int(np.argmin(costs))
    seconds["global"] = time.perf_counter() - t0
    cost_prior = costs[0]

    t0 = time.perf_counter()
    free = np.ones(m, dtype=bool)
    reasons = ["" for _ in range(m)]
    order = np.argsort(costs)[:LOCAL_STARTS]
    starts = [cands[int(i)] for i in order] + [cands[best]]  # the last: over growing horizons
    report("least squares", 0, 1)
    u, best_cost, end_costs = _local_stage(ev, starts[:-1], free, max_nfev, starts[-1])
    report("least squares", 1, 1)
    instants, count = model.instants()
    names = [p.name for p in model.params]
    first = None
    for _ in range(MAX_ROUNDS):
        J = jacobian(ev, u, free, central=True)
        unc = uncertainty(J, ev.one(u), instants, count, [n for n, f in zip(names, free, strict=True) if f])
        if first is None:
            first = unc
        flagged = [i for i, why in zip(np.flatnonzero(free), unc.reasons, strict=True) if why]
        if not flagged:
            break
        for i in flagged:
            reasons[i] = unc.reasons[list(np.flatnonzero(free)).index(i)]
        for i in flagged:
            free[i] = False
            u[i] = u_prior[i]
        if not free.any():
            J = np.zeros((model.size, 0))
            unc = uncertainty(J, ev.one(u), instants, count, [])
            break
        u = _local(ev, u, free, max_nfev)
        report("least squares (identifiable set)", 1, 1)
    else:  # rounds exhausted: the verdicts stand, the covariance is the final set's
        J = jacobian(ev, u, free, central=True)
        unc = uncertainty(J, ev.one(u), instants, count, [n for n, f in zip(names, free, strict=True) if f])
    seconds["local"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    jack = jackknife_std(ev, u, free, instants, count, progress=report)
    seconds["jackknife"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ridge = flattest_direction(J) if noise_seeds else None  # J: the last round's, at the final u and free set
    again = in_the_basin(starts, end_costs)  # judged with every parameter free, as the starts ran
    noise, replicates_run = replicate_std(ev, u, again, free, max_nfev, noise_seeds, report, ridge)
    seconds["noise replicates"] = time.perf_counter() - t0
    if free.any():
        unc.std, unc.quantile = combined_std(unc.std, jack, noise, JACKKNIFE_BLOCKS, replicates_run)
        unc.jackknife, unc.replicates = jack, (noise if replicates_run else None)
        idx = np.flatnonzero(free)
        wide = [k for k in range(idx.size) if unc.quantile[k] * unc.std[k] > SPAN_LIMIT]
        for k in wide:
            i = idx[k]
            reasons[i] = (
                f"not determined: its 95 % interval spans {min(2 * unc.quantile[k] * unc.std[k], 9.99):.0%} "
                "of its search range (block jackknife and the noise replicates)"
            )
            free[i], u[i] = False, u_prior[i]
        if wide:  # the others refitted with those at their priors; their spreads kept
            keep = [k for k in range(idx.size) if k not in wide]
            unc.std, unc.jackknife = unc.std[keep], jack[keep]
            unc.replicates = None if unc.replicates is None else unc.replicates[keep]
            unc.quantile = unc.quantile[keep]
            unc.cov = unc.cov[np.ix_(keep, keep)]
            unc.corr = unc.corr[np.ix_(keep, keep)]
            u = _local(ev, u, free, max_nfev)
    return FitResult(
        u,
        u_prior,
        free,
        reasons,
        unc,
        first,
        cost_prior,
        costs[best],
        cost_of(ev.one(u)),
        ev.count,
        seconds,
        len(cands),
        resumed,
        replicates_run,
    )
