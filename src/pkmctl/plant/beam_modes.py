"""The assumed modes of a flexible arm, clamped at its hub with a mass at its tip: the characteristic
equation of the clamped–mass Euler–Bernoulli beam and its mode shapes (:func:`clamped_mass_modes`),
the modal integrals of mass and stiffness by 96-point Gauss–Legendre quadrature
(:func:`modal_integrals`), the rigid–flexible mass matrix of a robot held at ``q``, and its bending
frequencies, held or free (the plant that integrates them is :mod:`pkmctl.plant.bending`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import brentq

__all__ = [
    "BeamModes", "ModalIntegrals", "arm_inertia", "clamped_mass_modes",
    "held_bending_frequencies", "mass_matrix", "modal_integrals", "tip_mass",
]


_GAUSS = np.polynomial.legendre.leggauss(96)


def _characteristic(x: float, mu: float) -> float:
    """``(1 + cos x cosh x + μx(cos x sinh x − sin x cosh x))·e^{−x}`` (scaled against overflow)."""
    e = math.exp(-x)
    ch, sh = 0.5 * (1 + e * e), 0.5 * (1 - e * e)  # cosh·e^{−x}, sinh·e^{−x}
    return e + math.cos(x) * ch + mu * x * (math.cos(x) * sh - math.sin(x) * ch)


@dataclass(frozen=True)
class BeamModes:
    """The first ``r`` modes of a uniform clamped beam carrying a tip mass, on ``ξ = x/l ∈ [0, 1]``.

    Parameters
    ----------
    mu : float
        Tip mass over beam mass, ``m_t/(ρl)``.
    beta_l : ndarray
        Roots ``βl`` of the frequency equation (module docstring), ascending.
    sigma : ndarray
        Shape coefficients ``σ``.
    scale : ndarray
        Factors making ``max |φ| = 1``.
    """

    mu: float
    beta_l: np.ndarray
    sigma: np.ndarray
    scale: np.ndarray

    @property
    def count(self) -> int:
        """Number of modes ``r``."""
        return self.beta_l.size

    def _terms(self, xi, derivative: int) -> np.ndarray:
        b = self.beta_l[:, None]
        x = b * np.atleast_1d(np.asarray(xi, dtype=float))[None, :]
        ch, c, sh, s = np.cosh(x), np.cos(x), np.sinh(x), np.sin(x)
        shapes = [(ch - c, sh - s), (sh + s, ch - c), (ch + c, sh + s)]
        a, bb = shapes[derivative]
        return self.scale[:, None] * b**derivative * (a - self.sigma[:, None] * bb)

    def shape(self, xi) -> np.ndarray:
        """``φ_j(ξ)``, shape ``(r, len(ξ))``.

        Parameters
        ----------
        xi : float or array_like
            Abscissas along the beam over its length, ``ξ = x/l`` (dimensionless, 0 at the clamp).
        """
        return self._terms(xi, 0)

    def slope(self, xi) -> np.ndarray:
        """``dφ_j/dξ``, shape ``(r, len(ξ))``.

        Parameters
        ----------
        xi : float or array_like
            Abscissas along the beam over its length, ``ξ = x/l`` (dimensionless, 0 at the clamp).
        """
        return self._terms(xi, 1)

    def curvature(self, xi) -> np.ndarray:
        """``d²φ_j/dξ²``, shape ``(r, len(ξ))``.

        Parameters
        ----------
        xi : float or array_like
            Abscissas along the beam over its length, ``ξ = x/l`` (dimensionless, 0 at the clamp).
        """
        return self._terms(xi, 2)


@functools.lru_cache(maxsize=64)
def clamped_mass_modes(mu: float, r: int) -> BeamModes:
    """The first ``r`` modes of a clamped beam with tip mass ratio ``mu`` (module docstring).

    Parameters
    ----------
    mu : float
        ``m_t/(ρl)`` ≥ 0.
    r : int
        Number of modes (1 or 2 used).
    """
    if not (mu >= 0 and math.isfinite(mu)) or r < 1:
        raise ValueError(f"need μ ≥ 0 and r ≥ 1, got μ = {mu}, r = {r}")
    roots, x = [], 1e-6
    while len(roots) < r:  # one root per sign change on a fine grid
        y = x + 0.05
        if _characteristic(x, mu) * _characteristic(y, mu) < 0:
            roots.append(brentq(_characteristic, x, y, args=(mu,), xtol=1e-15, rtol=1e-15))
        x = y
    b = np.array(roots)
    sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    raw = BeamModes(mu, b, sigma, np.ones(r))
    xi = np.linspace(0, 1, 2001)
    return BeamModes(mu, b, sigma, 1.0 / np.max(np.abs(raw.shape(xi)), axis=1))


@dataclass(frozen=True)
class ModalIntegrals:
    """The assumed-mode coefficients of one arm (module docstring), per unit ``EI`` for ``K``.

    Parameters
    ----------
    c : ndarray, shape (r,)
        ``φ_j(1)/l``: tip angle per modal coordinate, rad/m.
    s : ndarray, shape (r,)
        ``ρl² ∫ ξ ψ_j``: coupling of the tip rate with the modal rates, kg·m.
    m : ndarray, shape (r, r)
        ``ρl ∫ ψ_j ψ_k``: modal mass relative to the chord, kg.
    kappa : ndarray, shape (r, r)
        ``(1/l³) ∫ φ_j'' φ_k''``: stiffness per unit ``EI``, 1/m³.
    """

    c: np.ndarray
    s: np.ndarray
    m: np.ndarray
    kappa: np.ndarray


def modal_integrals(modes: BeamModes, length: float, rho: float) -> ModalIntegrals:
    """The coefficients of :class:`ModalIntegrals` by 96-point Gauss–Legendre quadrature.

    Parameters
    ----------
    modes : BeamModes
        The shapes.
    length : float
        Beam length ``l``, m.
    rho : float
        Mass per unit length, kg/m.
    """
    nodes, weights = _GAUSS
    xi, w = 0.5 * (nodes + 1), 0.5 * weights
    phi, curv = modes.shape(xi), modes.curvature(xi)
    tip = modes.shape([1.0])[:, 0]
    psi = phi - tip[:, None] * xi[None, :]
    return ModalIntegrals(c=tip / length, s=rho * length**2 * (psi * xi * w).sum(axis=1),
                          m=rho * length * (psi * w) @ psi.T, kappa=(curv * w) @ curv.T / length**3)


def arm_inertia(robot) -> float:
    """The arm's own inertia about its hub, kg·m²: the simplified model's ``I_a`` less ``I_mot``.

    Parameters
    ----------
    robot
        The robot (its nominal parameters and the motor inertia ``I_mot``, kg·m²).
    """
    return float(robot.nominal_parameters()[0] - robot.dynamics.I_mot)


def tip_mass(robot) -> float:
    """What the elbow carries at the workspace centre, kg: ``mean_i (M_arm(q_c) − I_arm)_ii / l²``.

    Parameters
    ----------
    robot
        The robot (its inertia matrix at the workspace centre and its arm length ``l``, m).
    """
    q = robot.igm(robot.centre)
    inertia = robot.with_dynamics(I_mot=0.0, f_v=0.0).inertia(q)
    return float(np.mean(np.diag(inertia) - arm_inertia(robot)) / robot.geometry.l**2)


def mass_matrix(robot, q, mi: ModalIntegrals, I_h: float) -> tuple[np.ndarray, np.ndarray]:
    """The mass matrix in ``(q, η)`` (module docstring) and ``C`` (n × nr).

    Parameters
    ----------
    robot : Robot
        Geometry and masses.
    q : ndarray, shape (n,)
        Tip angles, rad.
    mi : ModalIntegrals
        The arms' modal coefficients.
    I_h : float
        Hub inertia, kg·m² (the rotor's with a rigid transmission, 0 behind a compliant one).

    Returns
    -------
    M : ndarray, shape (n + nr, n + nr)
        ``[[𝒜, ℬ], [ℬᵀ, 𝒟]]``, kg·m² / kg·m / kg.
    C : ndarray, shape (n, nr)
        Tip angle per modal coordinate, rad/m.
    """
    n = robot.n_joints
    A = robot.with_dynamics(I_mot=0.0, f_v=0.0).inertia(np.asarray(q, dtype=float)) + I_h * np.eye(n)
    C = np.kron(np.eye(n), mi.c[None, :])
    B = np.kron(np.eye(n), (mi.s - I_h * mi.c)[None, :])
    D = np.kron(np.eye(n), mi.m + I_h * np.outer(mi.c, mi.c))
    return np.block([[A, B], [B.T, D]]), C


def held_bending_frequencies(robot, q, mi: ModalIntegrals, EI: float) -> np.ndarray:
    """Bending frequencies (Hz, ascending) with the hubs held, linearised at tip angles ``q``.

    Parameters
    ----------
    robot : Robot
        Geometry and masses.
    q : ndarray, shape (n,)
        Tip angles, rad.
    mi : ModalIntegrals
        The arms' modal coefficients.
    EI : float
        Bending rigidity, N·m².
    """
    n, r = robot.n_joints, mi.c.size
    M, C = mass_matrix(robot, q, mi, 0.0)
    T = np.vstack([C, np.eye(n * r)])  # θ held: q = Cη
    K = np.kron(np.eye(n), EI * mi.kappa)
    return np.sqrt(np.clip(eigh(K, T.T @ M @ T, eigvals_only=True), 0, None)) / (2 * math.pi)
