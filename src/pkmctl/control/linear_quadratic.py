r"""Linear-quadratic design on a plant linearised about an operating point: the discrete LQ regulator and
the steady-state Kalman filter (the gains of section 7.3's flexibility-aware controller,
:mod:`pkmctl.vibration.composite`).

* **Linearisation** of a compiled plant ``ẋ = f(x, u)`` (``PLANT_DERIV``) by central differences,
  ``A = ∂f/∂x``, ``B = ∂f/∂u`` at ``(x₀, u₀)``, each column stepped by ``ε·max(1, |x₀ⱼ|)``.
* **Zero-order hold** at the period ``T``: ``[Φ Γ; 0 1] = exp([A B; 0 0] T)`` (Franklin, Powell &
  Workman 1998, *Digital Control of Dynamic Systems*, §4.3.3).
* **LQ regulator**: ``u_k = −K x_k`` minimising ``Σ xᵀQx + uᵀRu`` on ``(Φ, Γ)``,
  ``K = (R + ΓᵀPΓ)⁻¹ΓᵀPΦ``, ``P`` the stabilising solution of the discrete algebraic Riccati
  equation (ibid. §9.3). The weights follow Bryson's rule: ``Q = diag(1/x_max²)``,
  ``R = diag(1/u_max²)`` (Bryson & Ho 1975, §5.4).
* **Steady-state Kalman filter** (the filter form, correction then prediction) of
  ``x_{k+1} = Φx_k + Γu_k + w_k``, ``y_k = Cx_k + v_k``, ``cov w = W``, ``cov v = V``: the prior
  covariance ``P`` solves the dual Riccati equation and the gain is ``L = PCᵀ(CPCᵀ + V)⁻¹``
  (Anderson & Moore 1979, *Optimal Filtering*, §4.4).

Every gain is checked: the closed loop ``Φ − ΓK`` and the estimator ``(I − LC)Φ`` must have every
eigenvalue inside the unit circle, else :class:`~pkmctl.errors.ScenarioError` names the design.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from pkmctl.errors import ScenarioError

__all__ = [
    "estimator_radius", "kalman_gain", "linearise", "lq_gain", "regulator_radius", "spectral_radius",
    "zero_order_hold"
]


def linearise(deriv, pp: np.ndarray, x0: np.ndarray, u0: np.ndarray, eps: float = 1e-6
              ) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the compiled plant derivative ``deriv`` at ``(x0, u0)``, by central differences.

    Parameters
    ----------
    deriv : PLANT_DERIV
        The plant's derivative kernel.
    pp : ndarray
        Its parameters (working memory included: a copy is used).
    x0 : ndarray, shape (nx,)
        Operating state.
    u0 : ndarray, shape (nu,)
        Operating input (N·m, V, …).
    eps : float
        Relative step.
    """
    pp = np.array(pp, dtype=float)
    x0, u0 = np.asarray(x0, dtype=float), np.asarray(u0, dtype=float)

    def f(x, u):
        dx = np.zeros(x0.size)
        deriv(pp, np.ascontiguousarray(x), np.ascontiguousarray(u), dx)
        return dx

    def columns(v0, at):
        out = np.empty((x0.size, v0.size))
        for j in range(v0.size):
            h = eps * max(1.0, abs(v0[j]))
            up, dn = v0.copy(), v0.copy()
            up[j] += h
            dn[j] -= h
            out[:, j] = (at(up) - at(dn)) / (2 * h)
        return out

    return columns(x0, lambda x: f(x, u0)), columns(u0, lambda u: f(x0, u))


def zero_order_hold(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Φ, Γ)``: the exact discretisation of ``ẋ = Ax + Bu`` with ``u`` held over ``T`` s.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix of the continuous model (1/s).
    B : ndarray, shape (n, m)
        Input matrix of the continuous model.
    T : float
        Hold period (s).
    """
    n, m = B.shape
    M = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * T)
    return M[:n, :n], M[:n, n:]


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue modulus of ``M`` (0 for an empty matrix); a NaN entry gives NaN.

    Parameters
    ----------
    M : ndarray, shape (n, n)
        Square matrix (may be empty).
    """
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def regulator_radius(Phi: np.ndarray, Gam: np.ndarray, K: np.ndarray) -> float:
    """Spectral radius of the regulated loop ``Φ − ΓK``.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
        Discrete state-transition matrix ``Φ``.
    Gam : ndarray, shape (n, m)
        Discrete input matrix ``Γ``.
    K : ndarray, shape (m, n)
        State-feedback gain, ``u = −Kx``.
    """
    return spectral_radius(Phi - Gam @ K)


def estimator_radius(Phi: np.ndarray, C: np.ndarray, L: np.ndarray) -> float:
    """Spectral radius of the filter-form estimator's error dynamics ``(I − LC)Φ``.

    Parameters
    ----------
    Phi : ndarray, shape (n, n)
        Discrete state-transition matrix ``Φ``.
    C : ndarray, shape (p, n)
        Output matrix.
    L : ndarray, shape (n, p)
        Filter-form estimator gain, ``x̂ ← x̂⁻ + L(y − C x̂⁻)``.
    """
    return spectral_radius((np.eye(Phi.shape[0]) - L @ C) @ Phi)


def lq_gain(Phi: np.ndarray, Gam: np.ndarray, Q: np.ndarray, R: np.ndarray, what: str = "LQ design"
            ) -> np.ndarray:
    """The discrete LQ regulator gain ``K`` (nu, nx) of ``(Φ, Γ)`` with weights ``Q``, ``R``.

    Parameters
    ----------
    Phi, Gam : ndarray
        The discrete model.
    Q, R : ndarray
        State and input weights (symmetric, ``Q ⪰ 0``, ``R ≻ 0``).
    what : str
        Names the design in the error.

    Raises
    ------
    ScenarioError
        If the Riccati equation has no stabilising solution or the closed loop is not stable.
    """
    try:
        P = solve_discrete_are(Phi, Gam, Q, R)
        K = np.linalg.solve(R + Gam.T @ P @ Gam, Gam.T @ P @ Phi)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ScenarioError(f"{what}: the Riccati equation has no stabilising solution ({exc})") from None
    rho = regulator_radius(Phi, Gam, K)
    if not np.all(np.isfinite(K)) or not rho < 1.0:
        raise ScenarioError(f"{what}: the closed loop is not stable (spectral radius {rho:.4f})")
    return K


def kalman_gain(Phi: np.ndarray, C: np.ndarray, W: np.ndarray, V: np.ndarray, what: str = "Kalman filter"
                ) -> np.ndarray:
    """The steady-state Kalman gain ``L`` (nx, ny) of the filter form (module docstring).

    Parameters
    ----------
    Phi : ndarray, shape (nx, nx)
        State transition.
    C : ndarray, shape (ny, nx)
        Measurement matrix.
    W, V : ndarray
        Process and measurement noise covariances.
    what : str
        Names the design in the error.

    Raises
    ------
    ScenarioError
        If the Riccati equation has no stabilising solution or the estimator is not stable.
    """
    try:
        P = solve_discrete_are(Phi.T, C.T, W, V)
        L = np.linalg.solve(C @ P @ C.T + V, C @ P).T
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ScenarioError(f"{what}: the Riccati equation has no stabilising solution ({exc})") from None
    rho = estimator_radius(Phi, C, L)
    if not np.all(np.isfinite(L)) or not rho < 1.0:
        raise ScenarioError(f"{what}: the estimator is not stable (spectral radius {rho:.4f})")
    return L
