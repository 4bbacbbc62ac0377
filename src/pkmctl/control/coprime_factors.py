r"""Normalised coprime factors of a shaped plant: their Riccati equations, ``γ_min``, and the
central H∞ loop-shaping controllers, continuous and discrete (the synthesis behind the paper's
section 7.2 piezo damping; the design that uses it is :mod:`pkmctl.control.glover_mcfarlane`).

Sign convention: **positive feedback**, ``u = K y`` (as in McFarlane & Glover). All systems are
:class:`~pkmctl.lti.StateSpace` objects, continuous (``dt = 0``) or discrete (``dt = T_s``).

The synthesis (McFarlane & Glover 1990, *Robust Controller Design Using Normalized Coprime Factor
Plant Descriptions*, LNCIS 138; McFarlane & Glover 1992, IEEE TAC 37(6) 759–769; Zhou, Doyle &
Glover 1996, *Robust and Optimal Control*, ch. 18; Skogestad & Postlethwaite 2005, *Multivariable
Feedback Control*, §9.4), on the shaped plant ``G_s = W_2 G W_1``:

1. With ``G_s = [A, B; C, D]``, ``R = I + D Dᵀ``, ``S = I + DᵀD``, ``A_r = A − B S⁻¹ DᵀC``, the
   stabilising solutions of the two continuous AREs::

       A_rᵀ X + X A_r − X B S⁻¹ Bᵀ X + Cᵀ R⁻¹ C = 0
       A_r Z + Z A_rᵀ − Z Cᵀ R⁻¹ C Z + B S⁻¹ Bᵀ = 0

   give ``γ_min = sqrt(1 + λ_max(XZ))`` and the largest achievable normalised-coprime-factor
   stability margin ``ε_max = 1/γ_min``. Independently, ``γ_min = (1 − ‖[Ñ M̃]‖_H²)^(−1/2)`` with
   the Hankel norm of the normalised left coprime factors ``[Ñ M̃] = [A + HC | B + HD, H ;
   R^(−1/2) C | R^(−1/2) D, R^(−1/2)]``, ``H = −(B Dᵀ + Z Cᵀ) R⁻¹`` (Zhou, Doyle & Glover ch. 13).
2. For ``γ = (1 + margin)·γ_min`` the central controller (positive feedback)::

       F = −S⁻¹ (DᵀC + BᵀX),   L = (1 − γ²) I + X Z
       K_∞ = [A + BF + γ² L⁻ᵀ Z Cᵀ (C + DF) | γ² L⁻ᵀ Z Cᵀ ;  BᵀX | −Dᵀ]

   guarantees ``‖[I; K_∞](I − G_s K_∞)⁻¹ [I, G_s]‖∞ ≤ γ``; the final controller is
   ``K = W_1 K_∞ W_2``.

Discrete time, on ``G_s,zoh = [A, B; C, 0]`` (the method of SLICOT SB10KD; Gu, Petkov &
Konstantinov, *Robust Control Design with MATLAB*, Springer 2005)::

    P = AᵀPA − AᵀPB (I + BᵀPB)⁻¹ BᵀPA + CᵀC,   Q = AQAᵀ − AQCᵀ (I + CQCᵀ)⁻¹ CQAᵀ + BBᵀ
    γ_min = sqrt(1 + λ_max(QP))

then a third, indefinite DARE for the controller (:func:`ncf_controller_discrete`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pkmctl.errors import SynthesisError
from pkmctl.lti import StateSpace, as_state_space

__all__ = [
    "NCFRiccati", "RiccatiReport", "gamma_min_hankel", "hankel_singular_values", "ncf_controller",
    "ncf_controller_discrete", "ncf_riccati", "normalized_left_coprime"
]


@dataclass(frozen=True)
class RiccatiReport:
    """Accuracy of one Riccati solution.

    Parameters
    ----------
    name : str
        Which equation (``"X"``, ``"Z"``, ``"P"``, ``"Q"``, ``"X_inf"``).
    residual : float
        ``‖Ric(X)‖_F`` relative to the sum of the Frobenius norms of its terms.
    condition : float
        2-norm condition number of the solution.
    gap : float
        Distance of the closed-loop spectrum (``A − G X``, or ``A − B K`` in discrete time) to the
        stability boundary: smallest ``−Re λ`` or ``1 − |λ|``. Small means ill-conditioned.
    """

    name: str
    residual: float
    condition: float
    gap: float


@dataclass(frozen=True)
class NCFRiccati:
    """The Riccati solutions of the normalised coprime factors of a shaped plant.

    Parameters
    ----------
    X, Z : ndarray
        Control and filter solutions (continuous ``X, Z``; discrete ``P, Q``).
    gamma_min : float
        ``sqrt(1 + λ_max(XZ))``: the optimal four-block norm, ``ε_max = 1/γ_min``.
    reports : tuple of RiccatiReport
        Residuals and conditioning of each solution.
    """

    X: np.ndarray
    Z: np.ndarray
    gamma_min: float
    reports: tuple[RiccatiReport, ...]

    @property
    def epsilon_max(self) -> float:
        """Largest achievable stability margin ``1/γ_min``."""
        return 1.0 / self.gamma_min


def _care(name: str, A, B, Q, R) -> tuple[np.ndarray, RiccatiReport]:
    """``AᵀX + XA − X B R⁻¹ Bᵀ X + Q = 0`` by SciPy, with its report."""
    try:
        X = sla.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(f"Riccati equation {name} has no stabilising solution: {exc}") from exc
    G = B @ np.linalg.solve(R, B.T)
    terms = (A.T @ X, X @ A, X @ G @ X, Q)
    res = np.linalg.norm(terms[0] + terms[1] - terms[2] + terms[3]) / sum(np.linalg.norm(t) for t in terms)
    gap = -float(np.max(np.linalg.eigvals(A - G @ X).real))
    return X, RiccatiReport(name, float(res), float(np.linalg.cond(X)), gap)


def _dare(name: str, A, B, Q, R, S=None) -> tuple[np.ndarray, RiccatiReport]:
    """``AᵀXA − X − (AᵀXB + S)(R + BᵀXB)⁻¹(BᵀXA + Sᵀ) + Q = 0`` by SciPy, with its report."""
    S0 = np.zeros_like(B) if S is None else S
    try:
        X = sla.solve_discrete_are(A, B, Q, R, s=S)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(f"Riccati equation {name} has no stabilising solution: {exc}") from exc
    W = R + B.T @ X @ B
    Kx = np.linalg.solve(W, B.T @ X @ A + S0.T)
    terms = (A.T @ X @ A, X, (A.T @ X @ B + S0) @ Kx, Q)
    res = np.linalg.norm(terms[0] - terms[1] - terms[2] + terms[3]) / sum(np.linalg.norm(t) for t in terms)
    gap = 1.0 - float(np.max(np.abs(np.linalg.eigvals(A - B @ Kx))))
    return X, RiccatiReport(name, float(res), float(np.linalg.cond(X)), gap)


def _gamma_from(X: np.ndarray, Z: np.ndarray) -> float:
    lam = np.linalg.eigvals(X @ Z).real
    return float(math.sqrt(1.0 + max(float(lam.max()), 0.0)))


def ncf_riccati(shaped) -> NCFRiccati:
    """Solve the normalised-coprime-factor Riccati equations of ``shaped`` (module docstring).

    Continuous time: the ``X`` and ``Z`` AREs with ``R = I + DDᵀ``, ``S = I + DᵀD``. Discrete time
    (``D = 0`` required): the ``P`` and ``Q`` DAREs. In both, ``γ_min = sqrt(1 + λ_max(XZ))``.

    Parameters
    ----------
    shaped : StateSpace
        Shaped plant ``G_s``, stabilisable and detectable.
    """
    Gs = as_state_space(shaped)
    A, B, C, D = Gs.A, Gs.B, Gs.C, Gs.D
    p, m = Gs.shape
    if Gs.is_discrete:
        if np.any(D != 0):
            raise SynthesisError("the discrete Riccati route needs a strictly proper shaped plant (D = 0); "
                                 "use the w-plane route")
        P, rp = _dare("P", A, B, C.T @ C, np.eye(m))
        Q, rq = _dare("Q", A.T, C.T, B @ B.T, np.eye(p))
        return NCFRiccati(P, Q, _gamma_from(Q, P), (rp, rq))
    R, S = np.eye(p) + D @ D.T, np.eye(m) + D.T @ D
    Ar = A - B @ np.linalg.solve(S, D.T @ C)
    X, rx = _care("X", Ar, B, C.T @ np.linalg.solve(R, C), S)
    Z, rz = _care("Z", Ar.T, C.T, B @ np.linalg.solve(S, B.T), R)
    return NCFRiccati(X, Z, _gamma_from(X, Z), (rx, rz))


def normalized_left_coprime(shaped, riccati: NCFRiccati | None = None) -> StateSpace:
    """The normalised left coprime factors ``[Ñ M̃]`` of ``G_s = M̃⁻¹Ñ`` (``ÑÑ* + M̃M̃* = I``).

    Continuous: ``H = −(BDᵀ + ZCᵀ)R⁻¹``, ``[A + HC | B + HD, H; R^(−1/2)C | R^(−1/2)D, R^(−1/2)]``
    (Zhou, Doyle & Glover §13.8). Discrete (``D = 0``): the innovations form of the filter DARE,
    ``H = −AQCᵀ(I + CQCᵀ)⁻¹``, ``[A + HC | B, H; V C | 0, V]``, ``V = (I + CQCᵀ)^(−1/2)``.

    Parameters
    ----------
    shaped : StateSpace
        Shaped plant.
    riccati : NCFRiccati, optional
        Its Riccati solutions, if already computed.
    """
    Gs = as_state_space(shaped)
    ric = riccati or ncf_riccati(Gs)
    A, B, C, D = Gs.A, Gs.B, Gs.C, Gs.D
    p = Gs.shape[0]
    if Gs.is_discrete:
        Rq = np.eye(p) + C @ ric.Z @ C.T
        H = -A @ ric.Z @ C.T @ np.linalg.inv(Rq)
        V = np.real(sla.inv(sla.sqrtm(Rq)))
        return StateSpace(A + H @ C, np.hstack([B, H]), V @ C, np.hstack([np.zeros_like(D), V]), Gs.dt)
    R = np.eye(p) + D @ D.T
    H = -(B @ D.T + ric.Z @ C.T) @ np.linalg.inv(R)
    V = np.real(sla.inv(sla.sqrtm(R)))
    return StateSpace(A + H @ C, np.hstack([B + H @ D, H]), V @ C, np.hstack([V @ D, V]), Gs.dt)


def hankel_singular_values(system) -> np.ndarray:
    """Hankel singular values of a stable system, largest first (from its two Gramians).

    Parameters
    ----------
    system : StateSpace
        Stable continuous or discrete system.
    """
    sys = as_state_space(system)
    if sys.is_discrete:
        Wc = sla.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T, method="bilinear")
        Wo = sla.solve_discrete_lyapunov(sys.A.T, sys.C.T @ sys.C, method="bilinear")
    else:
        Wc = sla.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
        Wo = sla.solve_continuous_lyapunov(sys.A.T, -sys.C.T @ sys.C)
    return np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]


def gamma_min_hankel(shaped) -> float:
    """``γ_min = (1 − ‖[Ñ M̃]‖_H²)^(−1/2)``, from the Hankel norm of the normalised coprime factors.

    An independent check of ``sqrt(1 + λ_max(XZ))`` (Glover & McFarlane 1989, IEEE TAC 34(8)):
    it goes through the factors' Lyapunov Gramians instead of the product of the two Riccati
    solutions.

    Parameters
    ----------
    shaped : StateSpace
        Shaped plant.
    """
    h = hankel_singular_values(normalized_left_coprime(shaped))[0]
    if h >= 1:
        raise SynthesisError(f"Hankel norm of the coprime factors is {h} ≥ 1: the plant is not stabilisable")
    return 1.0 / math.sqrt(1.0 - h * h)


# --------------------------------------------------------------------------------------------
# Central controllers
# --------------------------------------------------------------------------------------------


def _check_gamma(gamma: float, ric: NCFRiccati) -> None:
    if not gamma > ric.gamma_min:
        raise SynthesisError(f"γ = {gamma:.6g} must exceed γ_min = {ric.gamma_min:.6g}")


def ncf_controller(shaped, gamma: float, riccati: NCFRiccati | None = None) -> StateSpace:
    """The continuous central controller ``K_∞`` for ``‖[I; K](I − G_s K)⁻¹[I, G_s]‖∞ ≤ γ``.

    McFarlane & Glover (1990) formulas, positive feedback (module docstring, step 3).

    Parameters
    ----------
    shaped : StateSpace
        Continuous shaped plant ``G_s``.
    gamma : float
        Performance level, ``γ > γ_min``.
    riccati : NCFRiccati, optional
        Solutions of :func:`ncf_riccati` for ``shaped``.
    """
    Gs = as_state_space(shaped)
    ric = riccati or ncf_riccati(Gs)
    _check_gamma(gamma, ric)
    A, B, C, D = Gs.A, Gs.B, Gs.C, Gs.D
    X, Z = ric.X, ric.Z
    S = np.eye(Gs.shape[1]) + D.T @ D
    F = -np.linalg.solve(S, D.T @ C + B.T @ X)
    L = (1 - gamma**2) * np.eye(Gs.n_states) + X @ Z
    LZC = gamma**2 * np.linalg.solve(L.T, Z @ C.T)
    return StateSpace(A + B @ F + LZC @ (C + D @ F), LZC, B.T @ X, -D.T, 0.0)


def ncf_controller_discrete(shaped, gamma: float, riccati: NCFRiccati | None = None
                            ) -> tuple[StateSpace, RiccatiReport]:
    """The discrete loop-shaping controller ``K_∞`` of a strictly proper discrete ``G_s``.

    The method of SLICOT SB10KD (Gu, Petkov & Konstantinov 2013, §5.3), with SciPy's DARE
    solver: from the DAREs ``P`` and ``Q`` of :func:`ncf_riccati`, ``R_q = I + CQCᵀ``,
    ``H = −AQCᵀR_q⁻¹``, the indefinite DARE in ``X`` with ``B_x = [−H R_q^(1/2), B]``,
    ``S_x = [Cᵀ R_q^(1/2), 0]``, ``R_x = diag(R_q − γ²I, I)``, ``Q_x = CᵀC``; then
    ``F = −(R_x + B_xᵀXB_x)⁻¹(S_xᵀ + B_xᵀXA) = [F_1; F_2]``, ``D_k = (I + BᵀXB)⁻¹BᵀXH``,
    ``B_k = −H + BD_k``, ``C_k = F_2 − D_k R_q^(1/2)(F_1 + R_q^(−1/2)C)``, ``A_k = A + HC + BC_k``
    (positive feedback, ``u = K y``).

    Parameters
    ----------
    shaped : StateSpace
        Discrete shaped plant ``[A, B; C, 0]``.
    gamma : float
        Performance level, ``γ > γ_min``.
    riccati : NCFRiccati, optional
        Solutions of :func:`ncf_riccati` for ``shaped``.

    Returns
    -------
    K : StateSpace
        Positive-feedback controller.
    report : RiccatiReport
        Accuracy of the third (``X_inf``) Riccati solution.
    """
    Gs = as_state_space(shaped)
    ric = riccati or ncf_riccati(Gs)
    _check_gamma(gamma, ric)
    A, B, C = Gs.A, Gs.B, Gs.C
    p, m = Gs.shape
    Rq = np.eye(p) + C @ ric.Z @ C.T
    Rh = np.real(sla.sqrtm(Rq))
    H = -A @ ric.Z @ C.T @ np.linalg.inv(Rq)
    Bx = np.hstack([-H @ Rh, B])
    Sx = np.hstack([C.T @ Rh, np.zeros((Gs.n_states, m))])
    Rx = sla.block_diag(Rq - gamma**2 * np.eye(p), np.eye(m))
    X, rep = _dare("X_inf", A, Bx, C.T @ C, Rx, Sx)
    F = -np.linalg.solve(Rx + Bx.T @ X @ Bx, Sx.T + Bx.T @ X @ A)
    Dk = np.linalg.solve(np.eye(m) + B.T @ X @ B, B.T @ X @ H)
    Ck = F[p:] - Dk @ Rh @ (F[:p] + np.linalg.solve(Rh, C))
    return StateSpace(A + H @ C + B @ Ck, -H + B @ Dk, Ck, Dk, Gs.dt), rep


