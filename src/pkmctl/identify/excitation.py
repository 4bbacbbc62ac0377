"""Exciting trajectories for identification: optimised finite Fourier series.

Trajectory (Swevers, Ganseman, Tükel, De Schutter & Van Brussel 1997, "Optimal robot excitation and
identification", IEEE Trans. Robotics and Automation 13(5)). Joint ``i`` follows a finite Fourier
series of ``H`` harmonics of the base pulsation ``ω_f = 2π f_f``::

    q_i(t)  = q0_i + Σ_{k=1..H} (a_ik/(ω_f k)) sin(ω_f k t) − (b_ik/(ω_f k)) (cos(ω_f k t) − 1)
    q̇_i(t)  = Σ_k a_ik cos(ω_f k t) + b_ik sin(ω_f k t)
    q̈_i(t)  = Σ_k ω_f k (b_ik cos(ω_f k t) − a_ik sin(ω_f k t))

The constant is chosen so that ``q(0) = q0``; the motion is periodic with period ``1/f_f``, so every
period starts and ends at ``q0``. The optimiser also imposes ``q̇(0) = Σ_k a_ik = 0`` and
``q̈(0) = ω_f Σ_k k b_ik = 0`` (it eliminates ``a_i1`` and ``b_iH``), so that the trajectory starts
and ends at rest and can be tracked from a standstill at ``q0``.

Criterion (Gautier & Khalil 1992, "Exciting trajectories for the identification of base inertial
parameters of robots", Int. J. Robotics Research 11(4); Presse & Gautier 1993): the condition
number of the observation matrix ``W`` stacked from samples of one period, with the robot's
regressor and a Coulomb column per motor (:func:`pkmctl.identify.regressor.observation_matrix`). The
columns are scaled by a priori parameter magnitudes, ``W_s = W diag(|θ_prior|)``: each scaled column is
then the torque its parameter contributes, and since ``σ_θi/|θ_i| = σ √[(W_sᵀW_s)⁻¹]_ii``, a small
``cond(W_s)`` under a bounded torque makes every parameter's relative standard deviation small,
which the unscaled ``cond(W)`` (unit-dependent) does not.

Constraints, on every sample: inside the workspace (the direct geometric model exists, the inverse
geometric model returns the same joints — the working mode is kept —, and the platform stays in an
optional Cartesian box), a singularity margin ``cond(J) ≤ cond_max``, joint velocity and
acceleration limits, and torque limits ``|τ_ID + f_c sign(q̇)| ≤ τ_max`` with the robot's full
inverse dynamics and an a priori Coulomb friction. The coefficients are found by differential
evolution (scipy, seeded) on ``log10 cond(W_s)`` plus a penalty on the relative constraint violations,
then refined by Powell's method from the best point; the limits are tightened by a small margin
during the search and checked afterwards on the trajectory sampled at the controller's period.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution, minimize

from pkmctl.errors import ExcitationError, KinematicsError
from pkmctl.identify.regressor import extended_regressor, observation_matrix
from pkmctl.trajectory.fourier import FourierTrajectory, task_reference_batch

__all__ = [
    "ConstraintCheck", "ExcitationLimits", "ExcitationResult", "MAX_HARMONICS", "MIN_BOX",
    "check_constraints", "observation_condition", "optimize_excitation", "prior_scale"
]

MIN_BOX = 0.01
"""Smallest side of the Cartesian box, m: a smaller box leaves no room for an exciting motion."""

MAX_HARMONICS = 20
"""Most harmonics of a design (each adds two free coefficients per joint to the search)."""


# -- criterion and constraints ---------------------------------------------------------------------


def prior_scale(robot, coulomb: float = 3.0, offsets: bool = False) -> np.ndarray:
    """A priori parameter magnitudes scaling the observation matrix's columns.

    Parameters
    ----------
    robot : Robot
        Its :meth:`~pkmctl.robots.base.Robot.base_parameters` (a zero one counts as 1).
    coulomb : float
        A priori Coulomb friction per motor, N·m.
    offsets : bool
        Whether torque offset columns (scaled by 1 N·m) follow.

    Returns
    -------
    ndarray, shape (c,)
    """
    theta = np.abs(np.asarray(robot.base_parameters(), dtype=float))
    n = robot.n_joints
    parts = [np.where(theta > 0, theta, 1.0), np.full(n, float(coulomb))]
    return np.concatenate(parts + ([np.ones(n)] if offsets else []))


def observation_condition(robot, q, qd, qdd, *, coulomb: float = 3.0, offsets: bool = False,
                          scaled: bool = True) -> float:
    """Condition number of the stacked observation matrix of noise-free samples.

    Parameters
    ----------
    robot : Robot
        Gives the regressor.
    q, qd, qdd : array_like, shape (N, n)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s²), e.g. one period sampled at
        the decimated rate.
    coulomb : float
        A priori Coulomb friction, N·m (the scale of the Coulomb columns).
    offsets : bool
        Include torque offset columns.
    scaled : bool
        Scale the columns by :func:`prior_scale` (default); False gives the raw ``cond(W)``.

    Returns
    -------
    float
    """
    W = observation_matrix(robot, q, qd, qdd, offsets)
    if scaled:
        W = W * prior_scale(robot, coulomb, offsets)
    return float(np.linalg.cond(W))


@dataclass(frozen=True)
class ExcitationLimits:
    """Constraints on an exciting trajectory.

    Parameters
    ----------
    qd_max : float
        Joint speed limit, rad/s.
    qdd_max : float
        Joint acceleration limit, rad/s².
    tau_max : float
        Joint torque limit, N·m, on the inverse dynamics plus the a priori Coulomb friction.
    cond_max : float
        Largest condition number of the Jacobian (singularity margin).
    coulomb : float
        A priori Coulomb friction per motor, N·m (in the torque check and the column scaling).
    X_min, X_max : tuple of float, optional
        Cartesian box the platform must stay in, m (one entry per axis); None for no box.
    """

    qd_max: float = 8.0
    qdd_max: float = 150.0
    tau_max: float = 100.0
    cond_max: float = 3.0
    coulomb: float = 3.0
    X_min: tuple[float, ...] | None = None
    X_max: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("qd_max", "qdd_max", "tau_max"):
            value = getattr(self, name)
            if not (_real(value) and math.isfinite(value) and value > 0):
                raise ExcitationError(f"{name} must be a positive number, got {value!r}")
        if not (_real(self.cond_max) and math.isfinite(self.cond_max) and self.cond_max > 1):
            raise ExcitationError(f"cond_max must be a finite number > 1, got {self.cond_max!r}")
        if not (_real(self.coulomb) and math.isfinite(self.coulomb) and self.coulomb >= 0):
            raise ExcitationError(f"coulomb must be a non-negative number, got {self.coulomb!r}")
        for name in ("X_min", "X_max"):
            box = getattr(self, name)
            if box is not None:
                try:
                    arr = np.asarray(box, dtype=float)
                except (TypeError, ValueError):
                    raise ExcitationError(f"{name} must be a list of coordinates (m), got {box!r}") from None
                if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                    raise ExcitationError(f"{name} must be a list of finite coordinates (m), got {box!r}")
                object.__setattr__(self, name, tuple(float(x) for x in arr))

    def check_box(self, robot, start, labels: dict | None = None) -> None:
        """Check the Cartesian box against the robot and the start of the trajectory.

        Parameters
        ----------
        robot : Robot
            Its task axes give the number of coordinates.
        start : array_like, shape (m,)
            Platform position where the trajectory starts and ends, m.
        labels : dict, optional
            Names of ``X_min`` and ``X_max`` in the messages (e.g. the command line's options).

        Raises
        ------
        ExcitationError
            If a corner has not one coordinate per task axis, the box is reversed or narrower than
            :data:`MIN_BOX` on an axis, or the start lies outside it.
        """
        lo_name, hi_name = ((labels or {}).get(k, k) for k in ("X_min", "X_max"))
        axes = tuple(robot.axes)
        for name, box in ((lo_name, self.X_min), (hi_name, self.X_max)):
            if box is not None and len(box) != len(axes):
                raise ExcitationError(f"{name} must have {len(axes)} coordinates ({', '.join(axes)}) for the "
                                      f"{robot.kind}, got {len(box)}")
        low = self.X_min or (-math.inf,) * len(axes)
        high = self.X_max or (math.inf,) * len(axes)
        for axis, lo, hi in zip(axes, low, high, strict=True):
            if hi - lo < MIN_BOX:
                what = "is reversed" if hi < lo else f"is {1e3 * (hi - lo):.3g} mm wide"
                raise ExcitationError(f"the box {lo_name} … {hi_name} {what} along {axis} "
                                      f"({lo:g} … {hi:g} m): give each axis at least {1e3 * MIN_BOX:g} mm")
        X0, margin = np.asarray(start, dtype=float), _Design.BOX_MARGIN
        outside = [f"{axis} = {x:.4g} m" for axis, x, lo, hi in zip(axes, X0, low, high, strict=True)
                   if not lo + margin <= x <= hi - margin]
        if outside:
            point = ", ".join(f"{x:.4g}" for x in X0)
            raise ExcitationError(
                f"the box {lo_name} … {hi_name} does not contain the start of the trajectory, the workspace "
                f"centre ({point}) m, where it starts and ends ({', '.join(outside)} is not "
                f"{1e3 * margin:g} mm inside the box)")


def _real(value) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


@dataclass(frozen=True)
class ConstraintCheck:
    """Peaks of a trajectory against its limits.

    Attributes
    ----------
    qd_peak, qdd_peak, tau_peak : float
        Largest ``|q̇|`` (rad/s), ``|q̈|`` (rad/s²), ``|τ_ID + f_c sign q̇|`` (N·m) over joints and samples.
    cond_peak : float
        Largest cond(J).
    X_low, X_high : ndarray, shape (m,)
        Smallest and largest platform coordinates, m.
    mode_error : float
        Largest ``|IGM(DGM(q)) − q|``, rad (0 in the working mode).
    reachable : bool
        Every sample has a DGM, a regular Jacobian and an IGM.
    limits : ExcitationLimits
        The limits checked against.
    reason : str
        Why a sample is not reachable (the kinematics error naming it), else empty.
    """

    qd_peak: float
    qdd_peak: float
    tau_peak: float
    cond_peak: float
    X_low: np.ndarray
    X_high: np.ndarray
    mode_error: float
    reachable: bool
    limits: ExcitationLimits
    reason: str = ""

    def violations(self) -> list[str]:
        """Every limit exceeded, as sentences (empty when the trajectory is admissible)."""
        lim, out = self.limits, []
        if not self.reachable:
            return [f"a sample is outside the workspace or singular: {self.reason}"]
        for name, peak, cap, unit in (("|q̇|", self.qd_peak, lim.qd_max, "rad/s"),
                                      ("|q̈|", self.qdd_peak, lim.qdd_max, "rad/s²"),
                                      ("|τ|", self.tau_peak, lim.tau_max, "N·m"),
                                      ("cond(J)", self.cond_peak, lim.cond_max, "")):
            if peak > cap:
                out.append(f"{name} reaches {peak:.4g} {unit} above the limit {cap:.4g} {unit}".rstrip())
        if self.mode_error > 1e-6:
            out.append(f"the working mode is left (IGM(DGM(q)) differs from q by {self.mode_error:.3g} rad)")
        if lim.X_min is not None and np.any(self.X_low < np.asarray(lim.X_min)):
            out.append(f"the platform goes below X_min: {self.X_low} m < {lim.X_min} m")
        if lim.X_max is not None and np.any(self.X_high > np.asarray(lim.X_max)):
            out.append(f"the platform goes above X_max: {self.X_high} m > {lim.X_max} m")
        return out

    @property
    def satisfied(self) -> bool:
        """No limit exceeded."""
        return not self.violations()


def _wrapped(d: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * d)))


def check_constraints(traj: FourierTrajectory, robot, limits: ExcitationLimits,
                      Ts: float = 0.0005) -> ConstraintCheck:
    """Check a trajectory, sampled at ``Ts`` over one period, against ``limits``.

    Parameters
    ----------
    traj : FourierTrajectory
        The trajectory (periodic, so one period is enough).
    robot : Robot
        Gives the geometric models, the Jacobian and the full inverse dynamics.
    limits : ExcitationLimits
        The limits.
    Ts : float
        Sampling period, s.

    Returns
    -------
    ConstraintCheck
    """
    _, q, qd, qdd = traj.sample(Ts, cycles=1)
    peaks = dict(qd_peak=float(np.abs(qd).max()), qdd_peak=float(np.abs(qdd).max()), limits=limits)
    try:
        X = robot.dgm(q)
        cond = robot.condition_number(q)
        mode = float(_wrapped(robot.igm(X) - q).max())
        tau = robot.inverse_dynamics(q, qd, qdd) + limits.coulomb * np.sign(qd)
    except KinematicsError as err:
        m = len(robot.axes)
        return ConstraintCheck(**peaks, tau_peak=math.inf, cond_peak=math.inf, X_low=np.full(m, math.nan),
                               X_high=np.full(m, math.nan), mode_error=math.inf, reachable=False,
                               reason=str(err))
    return ConstraintCheck(**peaks, tau_peak=float(np.abs(tau).max()), cond_peak=float(cond.max()),
                           X_low=X.min(axis=0), X_high=X.max(axis=0), mode_error=mode, reachable=True)


# -- optimisation ----------------------------------------------------------------------------------


class _Design:
    """Free coefficients → one sampled period → penalised criterion, for a whole population at once.

    The free variables are ``a_ik`` for ``k = 2..H`` and ``b_ik`` for ``k = 1..H−1``;
    ``a_i1 = −Σ_{k≥2} a_ik`` and ``b_iH = −Σ_{k<H} k b_ik / H`` put the start at rest. The criterion
    of ``S`` candidates is evaluated in one pass (one compiled configuration check, one regressor
    call and one stacked SVD for all their samples): the differential evolution hands it a whole
    generation (``vectorized=True``), which costs about as much as a few candidates one by one.
    """

    BOX_MARGIN = 0.002  # m, inside the Cartesian box during the search

    def __init__(self, robot, base_hz: float, harmonics: int, q0: np.ndarray, limits: ExcitationLimits,
                 margin: float, samples: int, offsets: bool) -> None:
        self.robot, self.limits, self.margin, self.offsets = robot, limits, margin, offsets
        self.base_hz, self.n, self.H, self.q0 = base_hz, robot.n_joints, harmonics, q0
        self.w = 2.0 * math.pi * base_hz * np.arange(1, harmonics + 1)
        t = np.arange(samples) / (samples * base_hz)
        S, C = np.sin(np.outer(t, self.w)), np.cos(np.outer(t, self.w))
        self.S, self.C = S, C
        self._basis = (S / self.w, (C - 1.0) / self.w, C * self.w, S * self.w)
        self.scale = prior_scale(robot, limits.coulomb, offsets)
        self.theta = np.asarray(robot.base_parameters(), dtype=float)
        self.packed = robot.packed()
        self.evaluations = 0

    @property
    def size(self) -> int:
        """Free variables."""
        return 2 * self.n * (self.H - 1)

    def coefficients(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``a, b`` (n, H) — or (S, n, H) for free variables of shape (S, size)."""
        x = np.asarray(x, dtype=float)
        xa, xb = np.moveaxis(x.reshape(x.shape[:-1] + (2, self.n, self.H - 1)), -3, 0)
        a = np.concatenate([-xa.sum(axis=-1, keepdims=True), xa], axis=-1)
        b_last = -(xb @ np.arange(1, self.H)) / self.H
        return a, np.concatenate([xb, b_last[..., None]], axis=-1)

    def trajectory(self, x: np.ndarray, cycles: int) -> FourierTrajectory:
        """The trajectory of the free variables ``x``."""
        a, b = self.coefficients(x)
        return FourierTrajectory(self.base_hz, tuple(float(v) for v in self.q0), _rows(a), _rows(b), cycles)

    def samples(self, x: np.ndarray):
        """``q, q̇, q̈`` (rad, rad/s, rad/s²) of one period on the search grid: (N, n), or (S, N, n)
        for free variables of shape (S, size)."""
        a, b = self.coefficients(x)
        Sw, Cw, Cm, Sm = self._basis
        q = self.q0 + np.einsum("th,...nh->...tn", Sw, a) - np.einsum("th,...nh->...tn", Cw, b)
        qd = np.einsum("th,...nh->...tn", self.C, a) + np.einsum("th,...nh->...tn", self.S, b)
        qdd = np.einsum("th,...nh->...tn", Cm, b) - np.einsum("th,...nh->...tn", Sm, a)
        return q, qd, qdd

    def cost(self, x: np.ndarray) -> float:
        """The criterion of one candidate (:meth:`costs`)."""
        return float(self.costs(np.asarray(x, dtype=float)[None, :])[0])

    def costs(self, x: np.ndarray) -> np.ndarray:
        """``log10 cond(W_s)`` plus 100 × the relative constraint violations, per candidate.

        A candidate with a sample outside the workspace, in another working or assembly mode or at
        a singularity costs ``10 + 10 × (its fraction of such samples) + 100 × (its speed and
        acceleration violations)`` instead: worse than any reachable one, and lower the fewer bad
        samples it has, which leads the search back into the workspace.

        Parameters
        ----------
        x : ndarray, shape (S, size)
            Free variables of ``S`` candidates.

        Returns
        -------
        ndarray, shape (S,)
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        S = x.shape[0]
        self.evaluations += S
        lim, m, n = self.limits, self.margin, self.n
        q, qd, qdd = self.samples(x)                                        # (S, N, n)
        N = q.shape[1]
        Q, Qd, Qdd = (np.ascontiguousarray(v.reshape(S * N, n)) for v in (q, qd, qdd))
        width = len(self.robot.axes)
        X, Xd, Xdd, cond = (np.empty((S * N, width)), np.empty((S * N, width)), np.empty((S * N, width)),
                            np.zeros(S * N))
        status = task_reference_batch(self.packed, Q, Qd, Qdd, X, Xd, Xdd, cond)
        bad = (status != 0).reshape(S, N)
        kinematic = (np.maximum(0.0, np.abs(qdd).max(axis=(1, 2)) / (m * lim.qdd_max) - 1.0)
                     + np.maximum(0.0, np.abs(qd).max(axis=(1, 2)) / (m * lim.qd_max) - 1.0))
        out = 10.0 + 10.0 * bad.mean(axis=1) + 100.0 * kinematic
        ok = ~bad.any(axis=1)
        if not ok.any():
            return out
        k = int(np.count_nonzero(ok))
        rows = np.repeat(ok, N)
        W = extended_regressor(self.robot, Q[rows], Qd[rows], Qdd[rows], self.offsets)   # (k·N, n, c)
        p = self.theta.size
        tau = (W[:, :, :p] @ self.theta + lim.coulomb * np.sign(Qd[rows])).reshape(k, N, n)
        Ws = (W * self.scale).reshape(k, N, n, -1).transpose(0, 2, 1, 3).reshape(k, n * N, -1)
        sv = np.linalg.svd(Ws, compute_uv=False)
        log_cond = np.log10(sv[:, 0] / np.maximum(sv[:, -1], 1e-300 * sv[:, 0]))
        Xk = X[rows].reshape(k, N, width)
        ratios = (np.maximum(0.0, np.abs(tau).max(axis=(1, 2)) / (m * lim.tau_max) - 1.0)
                  + np.maximum(0.0, (cond[rows].reshape(k, N).max(axis=1) - 1.0)
                               / (m * (lim.cond_max - 1.0)) - 1.0))
        box = np.zeros(k)
        if lim.X_min is not None:
            box = np.maximum(box, np.max(np.asarray(lim.X_min) + self.BOX_MARGIN - Xk.min(axis=1), axis=1))
        if lim.X_max is not None:
            box = np.maximum(box, np.max(Xk.max(axis=1) - np.asarray(lim.X_max) + self.BOX_MARGIN, axis=1))
        out[ok] = log_cond + 100.0 * (kinematic[ok] + ratios + np.maximum(0.0, box) / 0.01)
        return out


def _rows(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(m))


def _polish(design: _Design, x: np.ndarray, bound: float, evaluations: int) -> np.ndarray:
    """Powell's method from the global search's best point; kept only if it lowers the cost."""
    if evaluations <= 0:
        return x
    out = minimize(design.cost, x, method="Powell", bounds=[(-bound, bound)] * x.size,
                   options={"maxfev": evaluations, "xtol": 1e-4, "ftol": 1e-6})
    return out.x if out.fun < design.cost(x) else x


@dataclass(frozen=True)
class ExcitationResult:
    """An optimised exciting trajectory and how it was found.

    Attributes
    ----------
    trajectory : FourierTrajectory
        The trajectory.
    condition : float
        ``cond(W_s)`` (columns scaled by :func:`prior_scale`) over one period sampled at the search's
        grid.
    condition_raw : float
        The unscaled ``cond(W)`` on the same samples.
    check : ConstraintCheck
        Its constraints, checked at the controller's sampling period.
    seconds : float
        Optimisation time, s.
    evaluations : int
        Criterion evaluations.
    message : str
        The optimiser's final message.
    """

    trajectory: FourierTrajectory
    condition: float
    condition_raw: float
    check: ConstraintCheck
    seconds: float
    evaluations: int
    message: str


def optimize_excitation(robot, *, base_hz: float = 0.5, harmonics: int = 5, cycles: int = 10, q0=None,
                        limits: ExcitationLimits | None = None, offsets: bool = False,
                        samples_per_period: int = 100, margin: float = 0.97, seed: int = 0,
                        popsize: int = 10, maxiter: int = 300, time_limit: float = 20.0,
                        polish_evaluations: int = 3000, Ts: float = 0.0005,
                        progress=None) -> ExcitationResult:
    """Fourier coefficients minimising the scaled condition number of the observation matrix.

    Parameters
    ----------
    robot : Robot
        The robot (a priori parameters, geometric models, Jacobian, regressor).
    base_hz : float
        Base frequency ``f_f``, Hz.
    harmonics : int
        Harmonics ``H`` (at least 2: two are spent on starting at rest).
    cycles : int
        Periods of the returned trajectory (the criterion is per period).
    q0 : array_like, optional
        Start (and end) position, rad; default the IGM of the workspace centre.
    limits : ExcitationLimits, optional
        Constraints; default :class:`ExcitationLimits` ().
    offsets : bool
        Include torque offset columns in the criterion.
    samples_per_period : int
        Samples of one period for the criterion and the constraints during the search (at least
        8 per harmonic).
    margin : float
        The search tightens every limit by this factor (the result is checked at ``Ts``).
    seed : int
        Seed of the differential evolution.
    popsize : int
        Population per free variable (scipy's ``popsize``).
    maxiter : int
        Generations at most (a deterministic cap: the same seed and cap give the same trajectory).
    time_limit : float
        Wall-clock budget of the global search, s; it stops at the end of the generation that
        exceeds it (then the result depends on the machine's speed).
    polish_evaluations : int
        Criterion evaluations of the local refinement (Powell's method) that follows (0: none).
    Ts : float
        Sampling period of the final constraint check, s.
    progress : callable, optional
        Called after every generation as ``progress(generation, maxiter, best)`` with ``best`` the
        best criterion so far (``log10 cond(W_s)`` once a candidate satisfies every limit).

    Returns
    -------
    ExcitationResult

    Raises
    ------
    ExcitationError
        If the inputs are invalid or the best trajectory found violates a limit (the message lists
        the violations).
    """
    limits = limits or ExcitationLimits()
    _check_design(base_hz, harmonics, samples_per_period, margin)
    q0 = np.asarray(robot.igm(robot.centre) if q0 is None else q0, dtype=float)
    limits.check_box(robot, robot.dgm(q0[None])[0])
    design = _Design(robot, base_hz, harmonics, q0, limits, margin, samples_per_period, offsets)
    bound = 0.5 * limits.qd_max
    start = time.perf_counter()
    generation = [0]

    def stop(intermediate_result) -> None:
        generation[0] += 1
        if progress is not None:
            progress(generation[0], maxiter, float(intermediate_result.fun))
        if time.perf_counter() - start > time_limit:
            raise StopIteration

    res = differential_evolution(lambda x: design.costs(x.T), [(-bound, bound)] * design.size, seed=seed,
                                 popsize=popsize, maxiter=maxiter, tol=1e-8, atol=0.0, mutation=(0.5, 1.0),
                                 recombination=0.7, init="sobol", polish=False, callback=stop,
                                 vectorized=True, updating="deferred")
    x = _polish(design, res.x, bound, polish_evaluations)
    seconds = time.perf_counter() - start
    traj = design.trajectory(x, cycles)
    check = check_constraints(traj, robot, limits, Ts)
    if not check.satisfied:
        raise ExcitationError("no admissible exciting trajectory found in "
                              f"{seconds:.1f} s: {'; '.join(check.violations())}. Relax the limits, "
                              "move q0 or allow more generations")
    q, qd, qdd = design.samples(x)
    return ExcitationResult(
        trajectory=traj, condition=observation_condition(robot, q, qd, qdd, coulomb=limits.coulomb,
                                                         offsets=offsets),
        condition_raw=observation_condition(robot, q, qd, qdd, offsets=offsets, scaled=False),
        check=check, seconds=seconds, evaluations=design.evaluations, message=str(res.message))


def _check_design(base_hz: float, harmonics: int, samples_per_period: int, margin: float) -> None:
    if not (math.isfinite(base_hz) and base_hz > 0):
        raise ExcitationError(f"base_hz must be a positive number, got {base_hz!r}")
    if not (isinstance(harmonics, int) and 2 <= harmonics <= MAX_HARMONICS):
        raise ExcitationError(f"harmonics must be an integer from 2 (two coefficients put the start at rest) "
                              f"to {MAX_HARMONICS}, got {harmonics!r}")
    if samples_per_period < 8 * harmonics:
        raise ExcitationError(f"samples_per_period = {samples_per_period} resolves the harmonic {harmonics} "
                              f"too coarsely: use at least {8 * harmonics}")
    if not 0 < margin <= 1:
        raise ExcitationError(f"margin must be in (0, 1], got {margin!r}")
