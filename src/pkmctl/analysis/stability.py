"""Stability analysis of section 5: the function f(‖s‖) (37), its maximum (38)–(41), the inertia
bounds (43) and the residual bound (57) on the Dual Mode sliding variable.

Symbols: ``d_max`` (N·m) bounds the disturbance ``‖d(t)‖``; ``d_bar`` (N·m) is the gain d̄ of the
smooth variable-structure term; ``eps = 1/α`` (rad/s) its boundary-layer width — not the HGO's ε;
``k`` (N·m·s/rad) the stabilising gain ``K = k·1``; ``C_m, C_M`` (kg·m²) the extreme eigenvalues of
the full inertia ``I_eq(q) = I_a·1 + J_mᵀ M_tot J_m``; ``theta_M`` the projection radius ``M_θ``;
``gamma`` the adaptation gain with ``Γ = γP`` and ``λ_m(P)`` the smallest eigenvalue of ``P``
(``P = 1`` in :mod:`pkmctl.control.dual_mode`). ``‖s‖`` is in rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.errors import PkmctlError

__all__ = [
    "FIGURE8", "ResidualBound", "assumptions", "c_of_dbar", "disturbance", "f", "f_max", "figure8_numbers",
    "inertia_bounds", "inertia_bounds_box", "positive_interval", "s_argmax", "sliding_variable"
]


def _check_dbar(d_max: float, d_bar: float) -> None:
    if not d_bar > d_max:
        raise PkmctlError(f"the analysis needs d_bar > d_max (got d_bar = {d_bar:g} N·m, "
                          f"d_max = {d_max:g} N·m)")


def f(s: np.ndarray, d_max: float, d_bar: float, eps: float) -> np.ndarray:
    """``f(‖s‖) = ‖s‖ d_max − d̄ ‖s‖²/(‖s‖ + ε)`` (37), N·m·rad/s.

    Parameters
    ----------
    s : array_like
        ``‖s‖``, rad/s.
    d_max, d_bar : float
        Disturbance bound and gain d̄, N·m.
    eps : float
        ``ε = 1/α``, rad/s.
    """
    s = np.asarray(s, dtype=float)
    return s * d_max - d_bar * s**2 / (s + eps)


def positive_interval(d_max: float, d_bar: float, eps: float) -> tuple[float, float]:
    """The interval ``[0, d_max ε/(d̄ − d_max)]`` (rad/s) where ``f ≥ 0``.

    Parameters
    ----------
    d_max, d_bar : float
        Disturbance bound and gain d̄, N·m (``d_bar > d_max``).
    eps : float
        ``ε = 1/α``, rad/s.
    """
    _check_dbar(d_max, d_bar)
    return 0.0, d_max * eps / (d_bar - d_max)


def s_argmax(d_max: float, d_bar: float, eps: float) -> float:
    """``‖s‖_M = ε(√(d̄/(d̄ − d_max)) − 1)`` (38), rad/s: where ``f`` is largest.

    Parameters
    ----------
    d_max, d_bar : float
        Disturbance bound and gain d̄, N·m (``d_bar > d_max``).
    eps : float
        ``ε = 1/α``, rad/s.
    """
    _check_dbar(d_max, d_bar)
    return eps * (math.sqrt(d_bar / (d_bar - d_max)) - 1.0)


def c_of_dbar(d_max: float, d_bar: float) -> float:
    """``c(d̄) = (r − 1) − d̄ (r − 1)²/(d_max r)``, ``r = √(d̄/(d̄ − d_max))`` (39), dimensionless.

    Parameters
    ----------
    d_max, d_bar : float
        Disturbance bound and gain d̄, N·m (``d_bar > d_max``).
    """
    _check_dbar(d_max, d_bar)
    r = math.sqrt(d_bar / (d_bar - d_max))
    return (r - 1.0) - d_bar * (r - 1.0) ** 2 / (d_max * r)


def f_max(d_max: float, d_bar: float, eps: float) -> float:
    """``f_max = ε d_max c(d̄)`` (40)–(41), N·m·rad/s.

    Parameters
    ----------
    d_max, d_bar : float
        Disturbance bound and gain d̄, N·m (``d_bar > d_max``).
    eps : float
        ``ε = 1/α``, rad/s.
    """
    return eps * d_max * c_of_dbar(d_max, d_bar)


def inertia_bounds(robot, q: np.ndarray) -> tuple[float, float]:
    """``(C_m, C_M)``: extreme eigenvalues of ``I_eq(q)`` over the configurations ``q`` (N, 2), kg·m².

    Parameters
    ----------
    robot : Robot
        The robot whose full-model inertia is bounded.
    q : ndarray, shape (N, n)
        Joint configurations, rad.
    """
    eig = np.linalg.eigvalsh(robot.inertia(np.atleast_2d(q)))
    return float(eig.min()), float(eig.max())


def inertia_bounds_box(robot, x_range: tuple[float, float], z_range: tuple[float, float],
                       n: int = 41) -> tuple[float, float]:
    """``(C_m, C_M)`` over an ``n × n`` grid of the Cartesian box ``x_range × z_range`` (m), kg·m².

    Parameters
    ----------
    robot : Robot
        A robot in the x–z plane (two task axes).
    x_range, z_range : tuple of float
        ``(low, high)`` of the box along x and z, m.
    n : int
        Grid points along each side.
    """
    xs, zs = np.meshgrid(np.linspace(*x_range, n), np.linspace(*z_range, n))
    X = np.column_stack([xs.ravel(), zs.ravel()])
    return inertia_bounds(robot, robot.igm(X))


@dataclass(frozen=True)
class ResidualBound:
    """The bound (57) ``‖s(t)‖ ≤ C‖s(0)‖e^{−mt/2} + k_1/√γ + C√(ε d_max c(d̄)/k)``.

    Parameters
    ----------
    C_m, C_M : float
        Inertia bounds, kg·m².
    k : float
        Stabilising gain, N·m·s/rad.
    gamma : float
        Adaptation gain.
    theta_M : float
        Projection radius.
    eps : float
        ``1/α``, rad/s.
    d_max, d_bar : float
        N·m.
    lambda_m_P : float
        Smallest eigenvalue of ``P`` in ``Γ = γP``.
    """

    C_m: float
    C_M: float
    k: float
    gamma: float
    theta_M: float
    eps: float
    d_max: float
    d_bar: float
    lambda_m_P: float = 1.0

    @property
    def C(self) -> float:
        """``√(C_M/C_m)``."""
        return math.sqrt(self.C_M / self.C_m)

    @property
    def m(self) -> float:
        """Decay rate ``2k/C_M``, 1/s."""
        return 2 * self.k / self.C_M

    @property
    def k1(self) -> float:
        """``4θ_M/√(C_m λ_m(P))``."""
        return 4 * self.theta_M / math.sqrt(self.C_m * self.lambda_m_P)

    @property
    def residual(self) -> float:
        """The bound as ``t → ∞``: ``k_1/√γ + C√(ε d_max c(d̄)/k)``, rad/s."""
        return self.k1 / math.sqrt(self.gamma) + self.C * math.sqrt(
            f_max(self.d_max, self.d_bar, self.eps) / self.k)

    def __call__(self, t: np.ndarray, s0: float) -> np.ndarray:
        """The bound at times ``t`` (s) from ``‖s(0)‖ = s0`` (rad/s)."""
        t = np.asarray(t, dtype=float)
        return self.C * s0 * np.exp(-self.m * t / 2) + self.residual


FIGURE8 = {"d_max": 200.0, "configurations": {"1": {"d_bar": 220.0, "eps": 0.3},
                                              "2": {"d_bar": 260.0, "eps": 0.1}}}
"""The paper's Figure 8: d_max = 200, configuration 1 (d̄ = 220, ε = 0.3), 2 (d̄ = 260, ε = 0.1)."""


def figure8_numbers() -> dict:
    """(38)–(41) for Figure 8's two configurations."""
    d_max = FIGURE8["d_max"]
    out = {}
    for name, cfg in FIGURE8["configurations"].items():
        d_bar, eps = cfg["d_bar"], cfg["eps"]
        out[name] = {"d_max": d_max, "d_bar": d_bar, "eps": eps,
                     "positive_interval_end": positive_interval(d_max, d_bar, eps)[1],
                     "s_M": s_argmax(d_max, d_bar, eps), "c_dbar": c_of_dbar(d_max, d_bar),
                     "f_max": f_max(d_max, d_bar, eps)}
    return out


def sliding_variable(run, lam: float, estimated: bool = True) -> np.ndarray:
    """``s = ė + λe`` (5) along a run, rad/s, shape (N, n); ``ė`` from the estimate or the truth.

    Parameters
    ----------
    run : mapping of str to ndarray
        A recorded run: ``q_d``, ``q_m`` (rad), ``qdot_d`` and ``qdot_hat`` or ``qdot`` (rad/s), rows (N, n).
    lam : float
        Sliding-surface slope ``λ``, 1/s.
    estimated : bool
        Take ``ė`` from the observer's estimate ``qdot_hat`` (default) or from the true ``qdot``.
    """
    e = run["q_d"] - run["q_m"]
    v = run["qdot_hat"] if estimated else run["qdot"]
    return (run["qdot_d"] - v) + lam * e


def disturbance(run, plant_robot, lam: float) -> np.ndarray:
    """The disturbance (62) ``d = J_mᵀ M_tot J_m q̈_r + J_mᵀ M_tot J̇_m q̇_r`` along a run, N·m.

    ``M_tot`` is the plant's (the mass the Dual Mode model leaves out); ``J̇_m`` is the time
    derivative of ``J_m(q(t))`` along the run (central differences at the sampling rate).

    Parameters
    ----------
    run : mapping of str to ndarray
        A recorded run: ``t`` (s), ``q``, ``q_d``, ``q_m`` (rad), ``qdot_d``, ``qdot_hat`` (rad/s) and
        ``qddot_d`` (rad/s²), rows (N, n).
    plant_robot : Robot
        The plant's robot (its ``M_tot``, kg, and Jacobian ``J_m``).
    lam : float
        Sliding-surface slope ``λ``, 1/s.
    """
    q = np.ascontiguousarray(run["q"])
    e = run["q_d"] - run["q_m"]
    edot = run["qdot_d"] - run["qdot_hat"]
    qdr = run["qdot_d"] + lam * e
    qddr = run["qddot_d"] + lam * edot
    J = plant_robot.jacobian(q)
    Jdot = np.gradient(J, run["t"], axis=0)
    Mt = plant_robot.dynamics.M_tot
    JT = np.swapaxes(J, 1, 2)
    return Mt * (np.einsum("nij,njk,nk->ni", JT, J, qddr) + np.einsum("nij,njk,nk->ni", JT, Jdot, qdr))


def assumptions(run, plant_robot, nominal_robot, controller_params: dict, upsilon: float = 0.05) -> dict:
    """Check Proposition 1's assumptions on a simulated Dual Mode run.

    Parameters
    ----------
    run : Run
        A Dual Mode run.
    plant_robot, nominal_robot : Par2
        The true robot (for ``d(t)``) and the controller's (for the Jacobian along the path).
    controller_params : dict
        Effective joint-side ``lambda, k, d_bar, alpha, M_theta, theta0``.
    upsilon : float
        Required lower bound on the smallest singular value of ``J_m`` along the path, m/rad.
    """
    lam = controller_params["lambda"]
    d = disturbance(run, plant_robot, lam)
    d_norm = np.linalg.norm(d, axis=1)
    sv = np.linalg.svd(nominal_robot.jacobian(run["q_d"]), compute_uv=False)
    d_bar = controller_params["d_bar"]
    theta0 = float(np.linalg.norm(controller_params["theta0"]))
    checks = {
        "d_bar_above_d_max": {"holds": bool(d_bar > d_norm.max()), "d_bar_Nm": d_bar,
                              "d_max_Nm": float(d_norm.max()),
                              "t_of_d_max_s": float(run["t"][int(np.argmax(d_norm))])},
        "theta0_in_ball": {"holds": bool(theta0 <= controller_params["M_theta"]),
                           "norm_theta0": theta0, "M_theta": controller_params["M_theta"]},
        "jacobian_far_from_singular": {"holds": bool(sv.min() > upsilon),
                                       "min_singular_value_m_per_rad": float(sv.min()),
                                       "upsilon": upsilon},
        "bounded_references": {"holds": bool(all(np.all(np.isfinite(run[k]))
                                                  for k in ("q_d", "qdot_d", "qddot_d"))),
                               "max_abs_qdot_d_rad_s": float(np.abs(run["qdot_d"]).max()),
                               "max_abs_qddot_d_rad_s2": float(np.abs(run["qddot_d"]).max())},
    }
    return {"checks": checks, "all_hold": all(c["holds"] for c in checks.values()),
            "d_norm": d_norm}
