"""The IDIM's linear model and its observation matrix (Gautier & Khalil 1990; Khalil & Dombre 2002,
ch. 12). For joint ``j`` of an ``n``-joint robot::

    τ_j = W_j(q, q̇, q̈) θ + f_c,j sign(q̇_j) + τ_off,j

with ``W`` the robot's regressor (:meth:`~pkmctl.robots.base.Robot.regressor`), a Coulomb column per
motor (zero within a velocity dead-band) and, optionally, a torque-offset column per motor; the
equations stacked joint by joint give ``Y = W θ + ρ`` (:func:`stack`). Step 6 of
:mod:`pkmctl.identify.idim`: the column-normalised observation matrix must have full column rank, or
the parameters in its null space are named (:func:`check_rank`).
"""

from __future__ import annotations

import numpy as np

from pkmctl.errors import IdentificationError

__all__ = ["UNITS", "check_rank", "extended_regressor", "observation_matrix", "parameter_names", "stack"]

UNITS = {"I_a": "kg·m²", "f_v": "N·m·s/rad", "f_c": "N·m", "M_g": "N", "M_tot": "kg", "tau_offset": "N·m"}
"""Units of the identified parameters, by name without the joint number."""


def parameter_names(robot, offsets: bool = False) -> tuple[str, ...]:
    """Names of the identified parameters: the robot's, then ``f_c1…f_cn``, then ``tau_offset1…``.

    Parameters
    ----------
    robot : Robot
        Gives :meth:`~pkmctl.robots.base.Robot.regressor_names` and ``n_joints``.
    offsets : bool
        Whether torque offsets are identified.

    Returns
    -------
    tuple of str
    """
    n = robot.n_joints
    names = tuple(robot.regressor_names()) + tuple(f"f_c{j + 1}" for j in range(n))
    return names + (tuple(f"tau_offset{j + 1}" for j in range(n)) if offsets else ())


def extended_regressor(robot, q, qd, qdd, offsets: bool = False, deadband: float = 0.0) -> np.ndarray:
    """The robot's regressor with Coulomb (and optionally offset) columns per motor.

    Parameters
    ----------
    robot : Robot
        Gives :meth:`~pkmctl.robots.base.Robot.regressor`.
    q, qd, qdd : array_like, shape (N, n)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s²).
    offsets : bool
        Append a constant column per motor (a torque offset, N·m).
    deadband : float
        Velocities with ``|q̇_j| ≤ deadband`` (rad/s) give ``sign(q̇_j) = 0``, so that a joint at rest
        does not turn the rounding noise of its velocity into a Coulomb column.

    Returns
    -------
    ndarray, shape (N, n, c)
        ``τ = W θ`` with ``θ`` in :func:`parameter_names` order.
    """
    W = robot.regressor(q, qd, qdd)
    eye = np.eye(robot.n_joints)[None]
    qd = np.asarray(qd, dtype=float)
    parts = [W, (np.sign(qd) * (np.abs(qd) > deadband))[:, :, None] * eye]
    if offsets:
        parts.append(np.broadcast_to(eye, (W.shape[0],) + eye.shape[1:]))
    return np.concatenate(parts, axis=2)


def stack(Y: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stack joint by joint: ``(N, n)`` and ``(N, n, c)`` become ``(n·N,)`` and ``(n·N, c)``.

    Parameters
    ----------
    Y : ndarray, shape (N, n)
        Torques, N·m.
    W : ndarray, shape (N, n, c)
        Regressor.

    Returns
    -------
    Y, W : ndarray, shapes (n·N,) and (n·N, c)
        All rows of joint 1, then of joint 2, …
    """
    return Y.T.reshape(-1), W.transpose(1, 0, 2).reshape(-1, W.shape[2])


def observation_matrix(robot, q, qd, qdd, offsets: bool = False) -> np.ndarray:
    """Stacked observation matrix of noise-free samples, Coulomb columns included.

    Parameters
    ----------
    robot : Robot
        Gives the regressor.
    q, qd, qdd : array_like, shape (N, n)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s²).
    offsets : bool
        Append the torque offset columns.

    Returns
    -------
    ndarray, shape (n·N, c)
        Rows of joint 1, then of joint 2, …; columns in :func:`parameter_names` order.
    """
    W = extended_regressor(robot, q, qd, qdd, offsets)
    return stack(np.zeros(W.shape[:2]), W)[1]


def check_rank(W: np.ndarray, names, rank_tol: float = 1e-8) -> tuple[int, float]:
    """Rank and condition number of the column-normalised observation matrix.

    Parameters
    ----------
    W : ndarray, shape (r, c)
        Observation matrix.
    names : sequence of str
        Parameter of each column.
    rank_tol : float
        Singular values below ``rank_tol`` times the largest count as zero; a column whose norm is
        below ``1e-9`` times the largest column norm counts as zero.

    Returns
    -------
    rank : int
    condition : float
        2-norm condition number of ``W`` with unit-norm columns.

    Raises
    ------
    IdentificationError
        If the rank is below ``c``, naming the parameters in the null space and its combinations.
    """
    if W.shape[0] < W.shape[1]:
        raise IdentificationError(f"{W.shape[0]} equations are too few for {W.shape[1]} parameters")
    norms = np.linalg.norm(W, axis=0)
    zero = norms <= 1e-9 * norms.max()
    Wn = np.where(zero, 0.0, W / np.where(zero, 1.0, norms))
    _, s, Vt = np.linalg.svd(Wn, full_matrices=False)
    null = s <= rank_tol * s[0]
    rank = int(np.count_nonzero(~null))
    if rank < W.shape[1]:
        raise IdentificationError(_rank_message(rank, Vt[null], zero, names))
    return rank, float(s[0] / s[-1])


def _rank_message(rank: int, null: np.ndarray, zero: np.ndarray, names) -> str:
    involved = np.linalg.norm(null, axis=0) > 0.1
    bad = [n for n, b in zip(names, involved | zero, strict=True) if b]
    combos = []
    for v in null:
        v = v / v[np.argmax(np.abs(v))]
        terms = [f"{x:+.3g}·{n}" for x, n in zip(v, names, strict=True) if abs(x) > 0.05]
        combos.append(" ".join(terms))
    return (f"the observation matrix has rank {rank} < {len(names)} parameters: these data do not identify "
            f"{', '.join(bad)} (unobservable combinations: {'; '.join(combos)}). Use a trajectory that "
            f"excites them (pkmctl.identify.optimize_excitation) or remove them from the model")
