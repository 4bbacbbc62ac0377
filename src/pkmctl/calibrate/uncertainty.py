"""Uncertainty and identifiability of an output-error estimate, from the Jacobian at the optimum.

With ``J`` the Jacobian of the weighted residuals ``r`` in the unit coordinates ``u``
(:mod:`pkmctl.calibrate.parameters`) at the optimum, the estimate's covariance is the sandwich

    Σ_u = A S Aᵀ,    A = (JᵀJ)⁻¹,

with ``S`` the Newey–West sum of the scores' autocovariances (:func:`pkmctl.identify.hac.hac_covariance`):
in closed loop the residuals are coloured (the controller and the observer filter the encoder noise
into the torque), and the textbook ``σ² (JᵀJ)⁻¹`` would then be too narrow. The lags cover the
residuals' correlation time (:func:`correlation_lags`). The standard deviation of a parameter is
``σ_u`` times ``dp/du``; the 95 % interval is ``u ± q σ_u`` mapped back (asymmetric for a
logarithmic parameter), clipped to the bounds, with ``q`` = 1.96 or Student's quantile (below).

Identifiability (reported, never silently "fixed"): a parameter is **not identifiable** from the logs
when

* its sensitivity is nil: the column of ``J`` is below :data:`SENSITIVITY_FLOOR` of the largest
  ("no effect on the logged signals");
* its correlation with another parameter exceeds :data:`CORRELATION_LIMIT` in magnitude, and it is the
  less determined of the two ("correlated 0.998 with plant.X");
* its 95 % interval spans more than :data:`SPAN_LIMIT` of its search range ("not determined").

The singular values of ``J`` with its columns scaled to unit norm tell how close the set is to
rank deficiency (the smallest against the largest).

The deviation reported is the largest of the sandwich's, a block jackknife's and a parametric
bootstrap's, and the interval the widest of theirs, each part's deviation estimated from few refits
taking Student's quantile at its degrees of freedom (:func:`combined_std`, :func:`quantile95`)
instead of the normal one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.identify.hac import hac_covariance, newey_west_lags

__all__ = [
    "CORRELATION_LIMIT",
    "SENSITIVITY_FLOOR",
    "SPAN_LIMIT",
    "Uncertainty",
    "combined_std",
    "correlation_lags",
    "quantile95",
    "uncertainty",
]

CORRELATION_LIMIT = 0.99
"""|correlation| beyond which the less determined of two parameters is not identifiable."""
SENSITIVITY_FLOOR = 1e-6
"""Relative column norm of ``J`` below which a parameter has no effect on the logged signals."""
SPAN_LIMIT = 0.5
"""Fraction of its search range (in unit coordinates) beyond which a 95 % interval says 'not determined'."""
Z95 = 1.959963984540054
"""Two-sided 95 % quantile of the normal distribution."""
MAX_LAGS = 400
"""Most lags of the Newey–West sum (0.2 s at 2 kHz)."""
CORRELATION_FLOOR = 0.1
"""Autocorrelation of the scores below which they count as uncorrelated (:func:`correlation_lags`)."""


@dataclass
class Uncertainty:
    """Covariance, correlation, singular values and the identifiability verdicts, in unit coordinates.

    Attributes
    ----------
    cov : ndarray, shape (m, m)
        ``Σ_u``.
    std : ndarray, shape (m,)
        ``σ_u``.
    corr : ndarray, shape (m, m)
        Correlation matrix.
    singular : ndarray, shape (m,)
        Singular values of ``J`` with unit-norm columns, descending.
    reasons : list of str
        Per parameter, why it is not identifiable ("" when it is).
    lags : int
        Lags of the Newey–West sum.
    jackknife : ndarray, shape (m,), optional
        The block jackknife's ``σ_u`` (:func:`pkmctl.calibrate.fit.jackknife_std`).
    replicates : ndarray, shape (m,), optional
        ``σ_u`` of the parametric bootstrap replicates (:func:`pkmctl.calibrate.fit.replicate_std`).
    quantile : ndarray, shape (m,), optional
        The two-sided 95 % quantile of each interval (:func:`quantile95`; None: :data:`Z95`).
    """

    cov: np.ndarray
    std: np.ndarray
    corr: np.ndarray
    singular: np.ndarray
    reasons: list
    lags: int
    jackknife: np.ndarray | None = None
    replicates: np.ndarray | None = None
    quantile: np.ndarray | None = None

    def q95(self) -> np.ndarray:
        """Per parameter, the two-sided 95 % quantile its interval uses (:data:`Z95` unless
        :func:`combined_std` set Student's)."""
        return np.full(self.std.shape, Z95) if self.quantile is None else self.quantile


def correlation_lags(scores: np.ndarray) -> int:
    """Lags covering the scores' correlation: the last lag at which the autocorrelation of any
    parameter's score series exceeds :data:`CORRELATION_FLOOR` in magnitude, times 1.5, at least
    Newey–West's rule and at most :data:`MAX_LAGS`. (A closed loop's residuals ring with its modes:
    their autocorrelation crosses zero early and comes back, so the first crossing is not the
    correlation's length.)

    Parameters
    ----------
    scores : ndarray, shape (instants, m)
        Per instant, the sum of ``J_row r_row`` over the rows observed then.
    """
    count = scores.shape[0]
    last = 0
    for c in range(scores.shape[1]):
        s = scores[:, c] - scores[:, c].mean()
        var = float(s @ s)
        if var <= 0:
            continue
        n = min(MAX_LAGS, count - 1)
        rho = np.array([float(s[lag:] @ s[:-lag]) / var for lag in range(1, n + 1)])
        above = np.flatnonzero(np.abs(rho) > CORRELATION_FLOOR)
        if above.size:
            last = max(last, int(above[-1]) + 1)
    return int(min(MAX_LAGS, max(newey_west_lags(count), math.ceil(1.5 * last))))


def uncertainty(
    J: np.ndarray, r: np.ndarray, instants: np.ndarray, count: int, names: list[str]
) -> Uncertainty:
    """The covariance and the identifiability verdicts (module docstring).

    Parameters
    ----------
    J : ndarray, shape (rows, m)
        Jacobian of the weighted residuals in unit coordinates.
    r : ndarray, shape (rows,)
        Weighted residuals at the optimum.
    instants : ndarray of int, shape (rows,)
        Time instant of each residual.
    count : int
        Number of instants.
    names : list of str
        Parameter names, for the reasons.
    """
    m = J.shape[1]
    norms = np.linalg.norm(J, axis=0)
    top = float(norms.max()) if m else 0.0
    reasons = ["" for _ in range(m)]
    for i in range(m):
        if not top or norms[i] < SENSITIVITY_FLOOR * top:
            reasons[i] = (
                f"no effect on the logged signals (sensitivity {norms[i] / (top or 1):.1e} of the largest)"
            )
    singular = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), compute_uv=False) if m else np.zeros(0)
    scores = np.zeros((count, m))
    np.add.at(scores, instants, J * r[:, None])
    lags = correlation_lags(scores)
    A = np.linalg.pinv(J.T @ J)
    cov = hac_covariance(J, r, instants, count, inverse=A, lags=lags)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    for i in range(m):
        if reasons[i]:
            continue
        partners = [j for j in range(m) if j != i and not reasons[j] and abs(corr[i, j]) > CORRELATION_LIMIT]
        worse = [j for j in partners if std[i] >= std[j]]
        if worse:
            j = max(worse, key=lambda j: abs(corr[i, j]))
            reasons[i] = f"correlated {corr[i, j]:+.3f} with {names[j]}"
        elif Z95 * std[i] > SPAN_LIMIT:
            reasons[i] = (
                f"not determined: its 95 % interval spans {min(2 * Z95 * std[i], 9.99):.0%} of its "
                "search range"
            )
    return Uncertainty(cov, std, corr, singular, reasons, lags)


def quantile95(parts: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """The two-sided 95 % quantile of a standard deviation summed in quadrature from estimated parts:
    Student's t at the Welch–Satterthwaite degrees of freedom ``ν = (Σ v_k)² / Σ (v_k² / ν_k)`` (for
    one part, its own degrees of freedom).

    Parameters
    ----------
    parts : list of (ndarray, float or ndarray)
        Each part's variance ``v_k`` and its degrees of freedom ``ν_k``, per parameter (``inf`` for
        one known from the model, as the sandwich's).
    """
    from scipy.stats import t

    total = sum(np.asarray(v, dtype=float) for v, _ in parts)
    spread = sum(np.asarray(v, dtype=float) ** 2 / np.asarray(dof, dtype=float) for v, dof in parts)
    finite = spread > 0
    nu = np.where(finite, total**2 / np.where(finite, spread, 1.0), 1.0)
    return np.where(finite, t.ppf(0.975, nu), Z95)


def combined_std(sandwich: np.ndarray, jackknife: np.ndarray, replicates: np.ndarray, blocks: int,
                 seeds: int) -> tuple[np.ndarray, np.ndarray]:
    """The standard deviation of an estimate and its interval's quantile, from the sandwich's, the
    jackknife's and the parametric bootstrap replicates' deviations
    (:func:`pkmctl.calibrate.fit.replicate_std`).

    The replicates redraw both realisations of the noise the estimate depends on, the log's and the
    model's, so their spread is the whole deviation under the model; the sandwich and the jackknife
    stay as floors (the jackknife also sees what the model misses on a real robot). Each part's
    interval half-width is its deviation times Student's quantile at its degrees of freedom
    (:func:`quantile95`: the replicates' ``seeds``, the jackknife's ``blocks − 1``, the sandwich's
    infinite), and the widest rules — so that a part that grows never narrows the interval, as it
    would if the largest deviation took its own quantile. The standard deviation reported is the
    largest of the three, and the quantile the widest half-width over it.

    Parameters
    ----------
    sandwich, jackknife, replicates : ndarray, shape (m,)
        ``σ_u`` of the sandwich, of the block jackknife and of the replicates.
    blocks : int
        Blocks of the jackknife.
    seeds : int
        Replicates that ran (0: none, and ``replicates`` is not used).

    Returns
    -------
    std, quantile : ndarray, shape (m,)
    """
    parts = [(sandwich, math.inf), (jackknife, float(max(blocks - 1, 1)))]
    if seeds:
        parts.append((replicates, float(seeds)))
    std = np.max([np.asarray(v, dtype=float) for v, _ in parts], axis=0)
    half = np.max([quantile95([(np.asarray(v, dtype=float) ** 2, dof)]) * v for v, dof in parts], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        quantile = np.where(std > 0, half / np.where(std > 0, std, 1.0), Z95)
    return std, quantile
