"""Dynamic identification from joint positions and torques: the IDIM by weighted least squares.

The inverse dynamic identification model (IDIM) of Gautier and Khalil is linear in the base
parameters (Gautier & Khalil 1990, "Direct calculation of minimum set of inertial parameters of
serial robots"; Khalil & Dombre 2002, ch. 12). For joint ``j`` of an ``n``-joint robot::

    τ_j = W_j(q, q̇, q̈) θ + f_c,j sign(q̇_j) + τ_off,j

with ``W`` the robot's regressor (:meth:`~pkmctl.robots.base.Robot.regressor`, for Par2
``θ = [I_a1, I_a2, f_v1, f_v2, M_g, M_tot]``), a Coulomb friction column per motor and, optionally,
a torque offset column per motor. Sampling a trajectory and stacking the equations joint by joint
gives the over-determined linear system ``Y = W θ + ρ`` with ``r`` rows and ``c`` columns.

Estimation, following Gautier (1997, "Dynamic identification of robots with power model", ICRA) and
Gautier & Poignet (2001, "Extended Kalman filtering and weighted least squares dynamic
identification of robot", Control Engineering Practice 9):

1.–4. **Bandwidth, derivatives, torque alignment, parallel filtering and decimation**
   (:mod:`pkmctl.identify.filtering`, each step's equations there).
5. **Weighted least squares.** First OLS, ``θ̂ = W⁺ Y``; then each joint's residual standard
   deviation ``σ_j² = ‖Y_j − W_j θ̂‖² / (r_j − c_j)`` (``r_j`` rows and ``c_j`` non-zero columns of
   joint ``j``) and the rows of joint ``j`` divided by ``σ_j``: ``θ̂ = (G W)⁺ G Y``.
6. **Rank.** The column-normalised observation matrix must have full column rank; otherwise the
   parameters that take part in its null space are named in an :class:`IdentificationError`.
7. **Low speed and outliers.** The filter needs uniform sampling, so a raw sample is left out of
   its joint's equation by replacing its torque with the current model's prediction (a zero
   residual) before the torque is filtered again. This is done for samples where the joint is
   almost at rest (``|q̇̂_j| ≤ low_speed``: ``sign(q̇)`` is uncertain there — a rest-to-rest
   periodic trajectory touches ``q̇ = 0`` once a period — and friction at rest is not
   ``f_c sign(q̇)``) and for raw torque outliers, whose residual exceeds ``raw_outlier_sigma``
   robust standard deviations (median absolute deviation); then a decimated row whose residual
   exceeds ``outlier_sigma`` times its joint's ``σ_j`` is removed. A left-out sample's torque is
   the model's own prediction, so the filtered torque is ``Y_0 + M θ`` (``Y_0`` filtered from the
   other samples, ``M`` the filtered regressor of the left-out ones) and each pass solves the fixed
   point ``Wᵀ G² (W − M) θ = Wᵀ G² Y_0`` of the samples and rows it leaves out; the passes end when
   one leaves out the same samples and rows as the one before (at most :data:`PASSES`). The result
   is the least-squares estimate without the left-out samples and rows. (Two passes of a plain
   re-fit, as this module did first, stopped up to 5 standard deviations short of that fixed point
   on Par2 closed-loop runs with Coulomb friction; the trimming of outlier rows takes 8 to 20 passes
   to settle.)
8. **Uncertainty.** Two parts, added in quadrature, ``σ_θi² = σ_rand,i² + σ_proc,i²``:

   * the *random* part, from the weighted residuals ``e = G(Y − W θ̂)``. After parallel filtering
     and decimation the residuals are correlated in time (and between joints at the same instant),
     which the textbook ``σ² (WᵀG²W)⁻¹`` ignores; so the covariance is the heteroscedasticity and
     autocorrelation consistent (HAC) sandwich of Newey & West (1987, Econometrica 55(3)),
     ``Σ = A S A`` with ``A = (WᵀG²W)⁻¹``, ``S = Σ_|l|≤L (1 − |l|/(L+1)) Σ_t u_t u_{t−l}ᵀ``,
     ``u_t`` the sum over joints of the scores ``(G W)_row e_row`` at decimated instant ``t``, and
     ``L = ⌊4 (T/100)^{2/9}⌋`` lags for ``T`` instants, scaled by ``r/(r − c)``;
   * the *processing* part: the estimate's dependence on the choices of steps 2, 4 and 7, which
     leave a bias that no residual shows (the differentiation filter's distortion, the Coulomb
     sign at velocity reversals under encoder noise). The data are identified again with the
     differentiation cut-off ×1.5, the parallel cut-off ×1.5 and ÷1.5, and the low-speed threshold
     ×3 and ÷3 (:data:`PROCESSING_VARIANTS`); ``σ_proc,i`` is the RMS of the five changes of
     ``θ_i``.

   Measured on the simulated Par2 (1 kg payload, Coulomb and extra viscous friction, encoder
   noise, Dual Mode or PD, 2 or 10 periods of the optimised trajectory, 24 noise seeds each; the
   figures are in docs/identification.md): 95 % intervals ``θ̂ ± 1.96 σ_θ`` held the truth 51–93 %
   of the time with two passes and ``σ² (WᵀG²W)⁻¹``, and 88–100 % (pooled 97 %) with both
   changes. The relative standard deviation of ``θ_i`` is ``σ_θi / |θ̂_i|``.

Cross-validation (:func:`pkmctl.identify.identification.prediction_error`) filters another
trajectory's data in the same way and gives the relative RMS of ``Y − W θ̂`` per joint and overall.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pkmctl.errors import IdentificationError
from pkmctl.identify.filtering import default_decimation
from pkmctl.identify.hac import hac_covariance
from pkmctl.identify.identification import Identification
from pkmctl.identify.observations import Experiment, prepare_experiment
from pkmctl.identify.regressor import check_rank, parameter_names
from pkmctl.identify.settings import (
    EDGE_PERIODS,
    LOW_SPEED,
    MAX_CUTOFF,
    MAX_LEFT_OUT,
    FilterSettings,
    check_settings,
    named,
)

__all__ = ["PASSES", "PROCESSING_VARIANTS", "identify"]

PASSES = 50
"""Largest number of low-speed and outlier passes (module docstring, step 7)."""


PROCESSING_VARIANTS = (("cutoff_hz", 1.5), ("decimation_cutoff_hz", 1.5), ("decimation_cutoff_hz", 1 / 1.5),
                       ("low_speed", 3.0), ("low_speed", 1 / 3.0))
"""The re-identifications behind the processing part of the uncertainty: (setting, factor)
(module docstring, step 8)."""


@dataclass(frozen=True, eq=False)
class _Fit:
    theta: np.ndarray
    covariance: np.ndarray         # textbook σ² (WᵀG²W)⁻¹, which the passes' convergence test uses
    sigma_joint: np.ndarray
    rank: int
    condition_normalised: float
    weights: np.ndarray            # G, per row
    inverse: np.ndarray            # (WᵀG²W)⁻¹


def _joint_sigma(res: np.ndarray, W: np.ndarray, joint: np.ndarray, n: int) -> np.ndarray:
    sig = np.empty(n)
    for j in range(n):
        rows = joint == j
        c_j = int(np.count_nonzero(np.any(W[rows] != 0.0, axis=0)))
        dof = int(np.count_nonzero(rows)) - c_j
        if dof <= 0:
            raise IdentificationError(f"joint {j + 1} has {np.count_nonzero(rows)} equations for {c_j} "
                                      f"parameters")
        sig[j] = math.sqrt(float(res[rows] @ res[rows]) / dof)
    return np.maximum(sig, 1e-12 * max(float(sig.max()), 1e-300))


def _fit(Y: np.ndarray, W: np.ndarray, joint: np.ndarray, names, rank_tol: float, n: int,
         M: np.ndarray | None = None) -> _Fit:
    """OLS, per-joint weights from its residuals, WLS and the covariance of the estimate.

    With ``M`` (the filtered regressor of left-out samples, :meth:`Experiment.left_out`), both
    solve the fixed point ``Wᵀ G² (W − M) θ = Wᵀ G² Y`` instead of the normal equations.
    """
    rank, cond_n = check_rank(W, names, rank_tol)
    if M is None:
        theta_ols = np.linalg.lstsq(W, Y, rcond=None)[0]
        g = 1.0 / _joint_sigma(Y - W @ theta_ols, W, joint, n)[joint]
        U, s, Vt = np.linalg.svd(W * g[:, None], full_matrices=False)
        theta = Vt.T @ ((U.T @ (Y * g)) / s)
        inverse = (Vt.T / s**2) @ Vt
        Wm, spread = W, inverse
    else:
        Wm = W - M
        g = 1.0 / _joint_sigma(Y - Wm @ _fixed_point(W, Wm, Y), W, joint, n)[joint]
        gW, gWm = W * g[:, None], Wm * g[:, None]
        theta = _fixed_point(gW, gWm, Y * g)
        inverse = np.linalg.inv(gW.T @ gWm)
        spread = inverse @ (gW.T @ gW) @ inverse.T
    res = g * (Y - Wm @ theta)
    sigma2 = float(res @ res) / (W.shape[0] - W.shape[1])
    return _Fit(theta, spread * sigma2, _joint_sigma(Y - Wm @ theta, W, joint, n), rank, cond_n, g, inverse)


def _fixed_point(W: np.ndarray, Wm: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``θ`` solving ``Wᵀ Wm θ = Wᵀ Y``, columns scaled to unit norm for the conditioning."""
    d = 1.0 / np.maximum(np.linalg.norm(W, axis=0), 1e-300)
    return d * np.linalg.solve((W * d).T @ (Wm * d), (W * d).T @ Y)


def _raw_outliers(exp: Experiment, theta: np.ndarray, k: float) -> np.ndarray:
    """Raw torque samples beyond ``k`` robust standard deviations of the model's prediction.

    Low-speed samples are neither flagged nor counted in the robust standard deviation.
    """
    res = exp.tau - exp.W_raw @ theta
    flags = np.zeros(res.shape, dtype=bool)
    floor = 1e-9 * np.sqrt(np.mean(exp.tau**2, axis=0)) + 1e-300
    for j in range(res.shape[1]):
        moving = ~exp.slow[:, j]
        if not moving.any():
            continue
        r = res[moving, j]
        centre = np.median(r)
        mad = 1.4826 * np.median(np.abs(r - centre))
        flags[:, j] = moving & (np.abs(res[:, j] - centre) > k * max(mad, floor[j]))
    e = exp.settings.edge
    flags[:e] = flags[flags.shape[0] - e:] = False
    return flags


def _as_truth(truth, names) -> np.ndarray | None:
    if truth is None:
        return None
    if isinstance(truth, dict):
        unknown = set(truth) - set(names)
        if unknown:
            raise IdentificationError(f"truth names unknown parameters {sorted(unknown)}")
        return np.array([float(truth.get(n, math.nan)) for n in names])
    arr = np.asarray(truth, dtype=float)
    if arr.shape != (len(names),):
        raise IdentificationError(f"truth must have {len(names)} entries ({', '.join(names)})")
    return arr


def identify(q_m, tau, Ts: float, robot, *, offsets: bool = False, settings: FilterSettings | None = None,
             truth=None, outlier_sigma: float = 3.0, raw_outlier_sigma: float = 5.0, passes: int = PASSES,
             rank_tol: float = 1e-8, low_speed: float = LOW_SPEED, source: str = "",
             processing: bool = True, labels: dict | None = None) -> Identification:
    """Identify the robot's base parameters, per-motor Coulomb friction and optional offsets.

    Parameters
    ----------
    q_m : array_like, shape (N, n)
        Measured (encoder) joint positions sampled at ``Ts``, rad.
    tau : array_like, shape (N, n)
        Applied joint torques at the same instants, N·m.
    Ts : float
        Sampling period, s.
    robot : Robot
        Gives :meth:`~pkmctl.robots.base.Robot.regressor` and its parameter names.
    offsets : bool
        Also identify a constant torque offset per motor.
    settings : FilterSettings, optional
        Filters; by default :func:`filter_settings` of ``q_m`` (cut-off 5 × the bandwidth).
    truth : array_like or dict, optional
        True parameter values (synthetic data), by position or by name.
    outlier_sigma : float
        Decimated rows whose residual exceeds this many ``σ_j`` are removed (at least
        :data:`MIN_OUTLIER_SIGMA`; ``inf``: none).
    raw_outlier_sigma : float
        Raw torque samples whose residual exceeds this many robust standard deviations are replaced
        by the model's prediction (at least :data:`MIN_OUTLIER_SIGMA`; ``inf``: none).
    passes : int
        Most passes of outlier rejection and low-speed replacement after the first estimate; they
        stop at the fixed point (module docstring, step 7). 0: the plain weighted estimate on all the
        data.
    rank_tol : float
        Relative singular-value tolerance of the rank test (:func:`check_rank`).
    low_speed : float
        Samples of joint ``j`` with ``|q̇̂_j| ≤ low_speed`` (rad/s) are left out of its equations:
        ``sign(q̇_j)`` is uncertain there and friction at rest is not ``f_c sign(q̇)``.
    source : str
        Description of the data, kept in the result and its model file.
    processing : bool
        Add the processing part of the uncertainty (module docstring, step 8; five more
        identifications). False: the random part alone.
    labels : dict, optional
        Names of the settings in error messages (e.g. ``{"low_speed": "--low-speed"}``).

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        If the inputs are malformed, too short, a threshold leaves out most of the data, or the
        observation matrix is rank-deficient (the message names the parameters the data cannot
        identify).
    """
    names = parameter_names(robot, offsets)
    check_settings(low_speed=low_speed, outlier_sigma=outlier_sigma, raw_outlier_sigma=raw_outlier_sigma,
                   labels=labels)
    if not (isinstance(passes, int) and passes >= 0):
        raise IdentificationError(f"passes must be an integer ≥ 0, got {passes!r}")
    exp = prepare_experiment(q_m, tau, Ts, robot, offsets, settings, low_speed, labels)
    out = _passes(exp, names, robot.n_joints, outlier_sigma, raw_outlier_sigma, passes, rank_tol, labels)
    fit, keep, replaced, (Y, W, M), joint, used, converged = out
    T = exp.Yd.shape[0]
    g = fit.weights
    cov = hac_covariance(W[keep] * g[:, None], g * (Y[keep] - (W - M)[keep] @ fit.theta),
                         np.tile(np.arange(T), robot.n_joints)[keep], T, inverse=fit.inverse)
    std_random = np.sqrt(np.diag(cov))
    W_used, Y_used = W[keep], Y[keep]
    scale = np.sqrt(np.mean(W_used**2, axis=0)) / max(float(np.sqrt(np.mean(Y_used**2))), 1e-300)
    spread, variants = (_processing_spread(q_m, tau, Ts, robot, offsets, exp.settings, low_speed, fit.theta,
                                           outlier_sigma, raw_outlier_sigma, passes, rank_tol)
                        if processing else (np.zeros(len(names)), 0))
    std = np.sqrt(std_random**2 + spread**2)
    return Identification(
        names=names, theta=fit.theta, std=std, covariance=cov,
        truth=_as_truth(truth, names), settings=exp.settings, sigma_joint=fit.sigma_joint, rank=fit.rank,
        condition=float(np.linalg.cond(W_used)), condition_normalised=fit.condition_normalised,
        rows=int(np.count_nonzero(keep)), rows_removed=int(np.count_nonzero(~keep)),
        raw_replaced=int(np.count_nonzero(replaced)), low_speed_samples=int(np.count_nonzero(exp.slow)),
        samples=exp.tau.shape[0], offsets=offsets, robot_kind=str(robot.kind), source=source,
        std_random=std_random, std_processing=spread, variants=variants, passes=used, converged=converged,
        torque_std=std * scale)


def _passes(exp: Experiment, names, n: int, outlier_sigma: float, raw_outlier_sigma: float, passes: int,
            rank_tol: float, labels: dict | None, start: np.ndarray | None = None):
    """The first estimate, then low-speed and outlier passes until the fixed point (step 7).

    Each pass flags the raw outliers and the decimated outlier rows of the current estimate and
    solves the fixed point of those left out exactly; the passes end when a pass leaves out the
    same samples and rows as the one before. Returns the fit, the rows kept, the raw samples
    replaced, the stacked ``Y_0, W, M``, the joint of each row, the passes made and whether they
    converged.
    """
    Y, W, joint = exp.stacked()
    M = np.zeros_like(W)
    keep = np.ones(Y.shape[0], dtype=bool)
    fit = _fit(Y, W, joint, names, rank_tol, n)
    if start is not None and passes > 0:
        fit = dataclasses.replace(fit, theta=np.asarray(start, dtype=float))
    replaced = np.zeros(exp.tau.shape, dtype=bool)
    converged, used = passes == 0, 0
    for used in range(1, passes + 1):
        flags = _raw_outliers(exp, fit.theta, raw_outlier_sigma)
        if used == 1 or not np.array_equal(flags, replaced):
            Y, M = exp.left_out(flags | exp.slow)
        new_keep = np.abs(Y - (W - M) @ fit.theta) <= outlier_sigma * fit.sigma_joint[joint]
        _check_removed(new_keep, joint, n, outlier_sigma, labels)
        if used > 1 and np.array_equal(flags, replaced) and np.array_equal(new_keep, keep):
            converged = True
            break
        replaced, keep = flags, new_keep
        fit = _fit(Y[keep], W[keep], joint[keep], names, rank_tol, n, M[keep])
    return fit, keep, replaced, (Y, W, M), joint, used, converged


def _check_removed(keep: np.ndarray, joint: np.ndarray, n: int, outlier_sigma: float, labels) -> None:
    """Refuse an outlier threshold that removes most of a joint's equations."""
    for j in range(n):
        rows = joint == j
        lost = 1.0 - float(np.mean(keep[rows]))
        if lost > MAX_LEFT_OUT:
            raise IdentificationError(
                f"{named(labels, 'outlier_sigma')} = {outlier_sigma:g} removes {100 * lost:.0f} % of joint "
                f"{j + 1}'s equations (at most {100 * MAX_LEFT_OUT:.0f} %): the model does not fit these "
                f"data, or the threshold is too tight")


def _variant_settings(settings: FilterSettings, low_speed: float):
    """The (settings, low speed) of each re-identification of :data:`PROCESSING_VARIANTS`."""
    s, cap = settings, MAX_CUTOFF / settings.Ts
    base_low = low_speed if low_speed > 0 else LOW_SPEED
    out = []
    for name, factor in PROCESSING_VARIANTS:
        if name == "low_speed":
            out.append((s, base_low * factor))
            continue
        if name == "cutoff_hz":
            f_c = s.cutoff_hz * factor if s.cutoff_hz * factor <= cap else s.cutoff_hz / factor
            if f_c >= s.decimation_cutoff_hz:
                out.append((dataclasses.replace(s, cutoff_hz=f_c), low_speed))
            continue
        f_d = s.decimation_cutoff_hz * factor
        if f_d > cap or f_d > s.cutoff_hz:
            continue
        k = (default_decimation(s.Ts, f_d) if s.decimation == default_decimation(s.Ts, s.decimation_cutoff_hz)
             else s.decimation)
        out.append((dataclasses.replace(s, decimation_cutoff_hz=f_d, decimation=k,
                                        edge=int(math.ceil(EDGE_PERIODS / (f_d * s.Ts)))), low_speed))
    return out


def _processing_spread(q_m, tau, Ts, robot, offsets, settings, low_speed, theta, outlier_sigma,
                       raw_outlier_sigma, passes, rank_tol) -> tuple[np.ndarray, int]:
    """RMS change of the estimate over the re-identifications of :data:`PROCESSING_VARIANTS`, and
    their number (a variant the data cannot support is skipped)."""
    names = parameter_names(robot, offsets)
    changes = []
    for s, low in _variant_settings(settings, low_speed):
        try:
            exp = prepare_experiment(q_m, tau, Ts, robot, offsets, s, low)
            fit = _passes(exp, names, robot.n_joints, outlier_sigma, raw_outlier_sigma, passes, rank_tol,
                          None, start=theta)[0]
        except IdentificationError:
            continue
        changes.append(fit.theta - theta)
    if not changes:
        return np.zeros(len(names)), 0
    return np.sqrt(np.mean(np.square(changes), axis=0)), len(changes)
