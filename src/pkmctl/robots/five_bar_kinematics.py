"""The five-bar's geometry as compiled point kernels: IGM, DGM, Jacobian, ``J̇q̇``, the working and
assembly modes and the singularities (:mod:`pkmctl.robots.five_bar` states the equations).

Working mode ``σ_i = −sign(a_i × u_i)`` (IGM branch), assembly mode ``σ_A = sign(det A)`` (DGM
branch), ``A Ẋ = B q̇`` with ``A = [u_1ᵀ; u_2ᵀ]``, ``B = diag(b_i)``, ``b_i = a_i × u_i``, so ``J = A⁻¹B``,
``J⁻¹ = B⁻¹A`` and ``J̇q̇ = −A⁻¹k``, ``k_i = (u_iᵀa_i) q̇_i² + ‖Ẋ − v_i q̇_i‖²``; type-1 singularities
at ``b_i = 0``, type-2 at ``det A = 0``.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl.compiler import kernel
from pkmctl.robots.base import OK

__all__ = [
    "ASSEMBLY_MODES", "CODE", "FiveBarPacked", "N_PACKED", "OTHER_ASSEMBLY_MODE", "OTHER_WORKING_MODE",
    "PARALLEL_SINGULAR", "SERIAL_SINGULAR", "UNREACHABLE", "WORKING_MODES", "condition_number",
    "configuration", "configuration_status_point", "dgm_point", "igm_point", "jacobian_inverse_point",
    "joint_reference", "kinematics_point", "map_batch", "map_point", "mode_signs_point", "pose_status_point"
]

CODE = 2
"""The five-bar's dispatch code, entry 0 of its packed vector (Par2 is 1)."""

WORKING_MODES = ("++", "+-", "-+", "--")
"""Working modes ``σ_1σ_2`` (IGM branches); ``"+-"`` is elbows out."""

ASSEMBLY_MODES = ("+", "-")
"""Assembly modes ``σ_A`` (DGM branches); ``"+"`` puts the end effector beyond the elbows."""


class FiveBarPacked(IntEnum):
    """Layout of the five-bar's packed parameter vector (:meth:`FiveBar.packed`).

    ``SIGMA_1, SIGMA_2`` are the working mode (±1.0), ``SIGMA_A`` the assembly mode, ``G_PLANE`` the
    gravity in the plane (m/s², 0 in a horizontal plane), ``VERTICAL`` 1.0 in a vertical plane.
    """

    CODE = 0
    L_ARM = 1
    L_FOREARM = 2
    P1X = 3
    P2X = 4
    SIGMA_1 = 5
    SIGMA_2 = 6
    SIGMA_A = 7
    I_A = 8
    M_TOT = 9
    M_G = 10
    F_V = 11
    G_PLANE = 12
    VERTICAL = 13


N_PACKED = len(FiveBarPacked)
_P = FiveBarPacked

# Status codes (1–4 as Par2's).
UNREACHABLE, PARALLEL_SINGULAR, SERIAL_SINGULAR, OTHER_WORKING_MODE, OTHER_ASSEMBLY_MODE = 1, 2, 3, 4, 5
_STATUS_TEXT = {
    UNREACHABLE: "is outside the reachable workspace",
    PARALLEL_SINGULAR: "is at (or beyond) a parallel singularity (type 2, det A = 0)",
    SERIAL_SINGULAR: "is at a serial singularity (type 1, an arm and its forearm aligned)",
    OTHER_WORKING_MODE: "has left the working mode (through a serial singularity)",
    OTHER_ASSEMBLY_MODE: "is in the other assembly mode (beyond a parallel singularity)",
}
_SINGULAR_TOL = 1e-6
"""Regularity threshold on ``|det A|/L²`` and ``|b_i|/(l L)``, the sines of the singular angles, so
about ``cond(J) > 10⁶``. Near a serial singularity the sine grows as the square root of the distance
to it, so at one ulp of the boundary it is already about 1e-8: a smaller threshold would never fire."""
_TWO_PI = 2.0 * math.pi


def _sign(mode: str, allowed: tuple[str, ...], name: str) -> tuple[float, ...]:
    if mode not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {mode!r}")
    return tuple(1.0 if c == "+" else -1.0 for c in mode)


@kernel
def _wrap(q):
    """``q`` (in (−2π, 2π]) wrapped into (−π/2, 3π/2]."""
    if q <= -0.5 * math.pi:
        return q + _TWO_PI
    if q > 1.5 * math.pi:
        return q - _TWO_PI
    return q


@kernel
def _chain_angle(l, L, px, sigma, x, y):
    """IGM of one chain: ``(q_i, status)``; UNREACHABLE, or SERIAL_SINGULAR for a folded chain."""
    rx, ry = x - px, y
    rho = math.sqrt(rx * rx + ry * ry)
    if rho > l + L or rho < abs(L - l):
        return 0.0, UNREACHABLE
    if rho <= _SINGULAR_TOL * L:
        return 0.0, SERIAL_SINGULAR
    c = min(1.0, max(-1.0, (rho * rho + l * l - L * L) / (2.0 * l * rho)))
    return _wrap(math.atan2(ry, rx) + sigma * math.acos(c)), OK


@kernel
def _igm_raw(p, x, y):
    """Both IGM branches of the working mode, without the regularity checks: ``(q1, q2, status)``."""
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    q1, st = _chain_angle(l, L, p[_P.P1X], p[_P.SIGMA_1], x, y)
    if st != OK:
        return 0.0, 0.0, st
    q2, st = _chain_angle(l, L, p[_P.P2X], p[_P.SIGMA_2], x, y)
    if st != OK:
        return 0.0, 0.0, st
    return q1, q2, OK


@kernel
def _terms(p, c1, s1, c2, s2, x, y):
    """Forearm vectors ``u_i``, ``b_i = a_i × u_i`` and ``det A``: ``(u1x, u1y, u2x, u2y, b1, b2, det)``."""
    l = p[_P.L_ARM]
    u1x, u1y = x - p[_P.P1X] - l * c1, y - l * s1
    u2x, u2y = x - p[_P.P2X] - l * c2, y - l * s2
    b1 = l * (c1 * u1y - s1 * u1x)
    b2 = l * (c2 * u2y - s2 * u2x)
    return u1x, u1y, u2x, u2y, b1, b2, u1x * u2y - u1y * u2x


@kernel
def _singular(p, b1, b2, det):
    """PARALLEL_SINGULAR or SERIAL_SINGULAR if ``det A`` or a ``b_i`` is (relatively) zero, else OK."""
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    if abs(det) < _SINGULAR_TOL * L * L:
        return PARALLEL_SINGULAR
    if abs(b1) < _SINGULAR_TOL * l * L or abs(b2) < _SINGULAR_TOL * l * L:
        return SERIAL_SINGULAR
    return OK


@kernel
def _mode_check(p, b1, b2, det):
    """OTHER_WORKING_MODE if a ``b_i`` has the wrong sign, OTHER_ASSEMBLY_MODE for ``det A``, else OK."""
    if b1 * p[_P.SIGMA_1] > 0.0 or b2 * p[_P.SIGMA_2] > 0.0:
        return OTHER_WORKING_MODE
    if det * p[_P.SIGMA_A] < 0.0:
        return OTHER_ASSEMBLY_MODE
    return OK


@kernel
def igm_point(p, x, y):
    """IGM of one point in the working mode: ``(q1, q2, status)``.

    The status is OK only if the point is regular and in the assembly mode, i.e. ``DGM(IGM(X)) = X``.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    x, y : float
        End-effector position in the plane, m.
    """
    q1, q2, st = _igm_raw(p, x, y)
    if st != OK:
        return 0.0, 0.0, st
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    _, _, _, _, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st == OK:
        st = _mode_check(p, b1, b2, det)
    if st != OK:
        return 0.0, 0.0, st
    return q1, q2, OK


@kernel
def dgm_point(p, q1, q2):
    """DGM of one configuration in the assembly mode: ``(x, y, status)``.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    """
    return _dgm_cs(p, math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2))


@kernel
def _dgm_cs(p, c1, s1, c2, s2):
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    a1x, a1y = p[_P.P1X] + l * c1, l * s1
    a2x, a2y = p[_P.P2X] + l * c2, l * s2
    ex, ey = a2x - a1x, a2y - a1y
    dist = math.sqrt(ex * ex + ey * ey)
    half = 0.5 * dist
    if half >= L:
        return 0.0, 0.0, PARALLEL_SINGULAR
    h = math.sqrt(L * L - half * half)
    if h * dist < _SINGULAR_TOL * L * L:  # |det A| = h·dist
        return 0.0, 0.0, PARALLEL_SINGULAR
    s = p[_P.SIGMA_A] * h / dist
    return 0.5 * (a1x + a2x) - s * ey, 0.5 * (a1y + a2y) + s * ex, OK


@kernel
def kinematics_point(p, q1, q2, d1, d2):
    """Position, Jacobian and ``J̇q̇`` at one state.

    Returns ``(x, y, J00, J01, J10, J11, jx, jy, status)`` with ``(jx, jy) = J̇q̇``; zeros unless OK.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    d1, d2 : float
        Joint rates ``q̇``, rad/s.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, y, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, st
    u1x, u1y, u2x, u2y, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return x, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, st
    inv = 1.0 / det
    J00, J01 = u2y * b1 * inv, -u1y * b2 * inv
    J10, J11 = -u2x * b1 * inv, u1x * b2 * inv
    xd, yd = J00 * d1 + J01 * d2, J10 * d1 + J11 * d2
    l = p[_P.L_ARM]
    # k_i = (u_iᵀ a_i) q̇_i² + ‖Ẋ − v_i q̇_i‖²,  J̇q̇ = −A⁻¹ k
    r1x, r1y = xd + l * s1 * d1, yd - l * c1 * d1
    r2x, r2y = xd + l * s2 * d2, yd - l * c2 * d2
    k1 = l * (u1x * c1 + u1y * s1) * d1 * d1 + r1x * r1x + r1y * r1y
    k2 = l * (u2x * c2 + u2y * s2) * d2 * d2 + r2x * r2x + r2y * r2y
    jx = -(u2y * k1 - u1y * k2) * inv
    jy = -(-u2x * k1 + u1x * k2) * inv
    return x, y, J00, J01, J10, J11, jx, jy, OK


@kernel
def jacobian_inverse_point(p, q1, q2):
    """``J⁻¹ = B⁻¹A`` at one configuration: ``(K00, K01, K10, K11, status)``, rad/m.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, y, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return 0.0, 0.0, 0.0, 0.0, st
    u1x, u1y, u2x, u2y, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return 0.0, 0.0, 0.0, 0.0, st
    return u1x / b1, u1y / b1, u2x / b2, u2y / b2, OK


@kernel
def mode_signs_point(p, q1, q2):
    """Working-mode signs ``(σ_1, σ_2, status)`` of configuration ``q`` (end effector from the DGM).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, y, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return 0.0, 0.0, st
    _, _, _, _, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return 0.0, 0.0, st
    return (-1.0 if b1 > 0.0 else 1.0), (-1.0 if b2 > 0.0 else 1.0), OK


@kernel
def configuration_status_point(p, q1, q2):
    """OK if ``q`` is a regular configuration of the working and assembly modes, else a status code.

    ``σ_i b_i < 0`` in the working mode and ``σ_A det A > 0`` in the assembly mode; a sign change means
    the chain went through a serial (``b_i``) or parallel (``det A``) singularity into another mode,
    where the IGM no longer inverts the DGM. Where ``|det A|/L²`` or ``|b_i|/(l L)`` is below 1e-6 the
    status is SERIAL_SINGULAR or PARALLEL_SINGULAR. The DGM keeps the end effector in the assembly
    mode, so from ``q`` alone that mode can only be lost through ``det A = 0``: at the boundary
    ``‖A_1A_2‖ = 2L`` of the joint space (beyond it the loop cannot close) or with coincident elbows,
    both reported as PARALLEL_SINGULAR; :func:`pose_status_point` checks a pose ``(q, X)`` known in
    full.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    x, y, st = _dgm_cs(p, c1, s1, c2, s2)
    if st != OK:
        return st
    _, _, _, _, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return st
    return _mode_check(p, b1, b2, det)


@kernel
def pose_status_point(p, q1, q2, x, y):
    """Status of a full pose ``(q, X)`` (e.g. from a simulator that integrates ``X`` too, or a measurement).

    Unlike :func:`configuration_status_point`, whose end effector comes from the DGM and so is in the
    assembly mode by construction, this checks both signs: OTHER_WORKING_MODE if a ``σ_i b_i > 0``,
    OTHER_ASSEMBLY_MODE if ``σ_A det A < 0``. The pose is assumed to satisfy the closures.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q1, q2 : float
        Joint angles, rad.
    x, y : float
        End-effector position in the plane, m.
    """
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    _, _, _, _, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return st
    return _mode_check(p, b1, b2, det)


@kernel
def _cond2(a, b, c, d):
    """2-norm condition number of ``[[a, b], [c, d]]``."""
    s = a * a + b * b + c * c + d * d
    det = a * d - b * c
    root = math.sqrt(max(s * s - 4.0 * det * det, 0.0))
    return math.sqrt((s + root) / max(s - root, 1e-300))


@kernel
def map_point(p, x, y):
    """Singularity-map values at one point: ``(det A/L², cond(J), min |b_i|/(l L), status)``.

    ``det A`` is signed (its sign is the assembly mode); the status is that of :func:`igm_point`.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    x, y : float
        End-effector position in the plane, m.
    """
    q1, q2, st = _igm_raw(p, x, y)
    if st != OK:
        return 0.0, math.inf, 0.0, st
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    u1x, u1y, u2x, u2y, b1, b2, det = _terms(p, c1, s1, c2, s2, x, y)
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    margin = min(abs(b1), abs(b2)) / (l * L)
    st = _singular(p, b1, b2, det)
    if st != OK:
        return det / (L * L), math.inf, margin, st
    inv = 1.0 / det
    cond = _cond2(u2y * b1 * inv, -u1y * b2 * inv, -u2x * b1 * inv, u1x * b2 * inv)
    return det / (L * L), cond, margin, _mode_check(p, b1, b2, det)


@kernel
def map_batch(p, X):
    """:func:`map_point` of every row of ``X``: arrays ``(det A/L², cond, margin, status)``.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    X : ndarray, shape (N, 2)
        End-effector positions, one per row, m.
    """
    n = X.shape[0]
    det, cond, margin = np.empty(n), np.empty(n), np.empty(n)
    status = np.zeros(n, dtype=np.int64)
    for k in range(n):
        det[k], cond[k], margin[k], status[k] = map_point(p, X[k, 0], X[k, 1])
    return det, cond, margin, status


@njit(inline="always")
def joint_reference(p, X, Xd, Xdd, q, qd, qdd):
    """Joint reference of one sample: ``q = IGM(X)``, ``q̇ = J⁻¹Ẋ``, ``q̈ = J⁻¹(Ẍ − J̇q̇)``; returns
    ``(status, cond(J))``.

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    X, Xd, Xdd : ndarray, shape (2,)
        End-effector position (m), velocity (m/s) and acceleration (m/s²).
    q, qd, qdd : ndarray, shape (2,)
        Written: the joint angles (rad), rates (rad/s) and accelerations (rad/s²).
    """
    q1, q2, st = igm_point(p, X[0], X[1])
    if st == OK:
        a, b, c, d, st = jacobian_inverse_point(p, q1, q2)
    if st != OK:
        return st, 0.0
    d1 = a * Xd[0] + b * Xd[1]
    d2 = c * Xd[0] + d * Xd[1]
    jx, jy = kinematics_point(p, q1, q2, d1, d2)[6:8]
    rx, ry = Xdd[0] - jx, Xdd[1] - jy
    q[0], q[1], qd[0], qd[1] = q1, q2, d1, d2
    qdd[0], qdd[1] = a * rx + b * ry, c * rx + d * ry
    return OK, _cond2(a, b, c, d)  # cond(J⁻¹) = cond(J)


@njit(inline="always")
def condition_number(p, q):
    """``(status, cond(J))`` at ``q`` (computed on ``J⁻¹``, whose condition number is the same).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    """
    a, b, c, d, st = jacobian_inverse_point(p, q[0], q[1])
    if st != OK:
        return st, math.inf
    return OK, _cond2(a, b, c, d)


@njit(inline="always")
def configuration(p, q, X):
    """``(status, cond(J))`` at ``q`` and ``X = DGM(q)`` into ``X`` (what the supervisor checks).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`FiveBarPacked`).
    q : ndarray, shape (2,)
        Joint angles, rad.
    X : ndarray, shape (2,)
        Written: the end-effector position ``DGM(q)``, m.
    """
    st = configuration_status_point(p, q[0], q[1])
    X[0], X[1], _ = dgm_point(p, q[0], q[1])
    if st != OK:
        return st, math.inf
    return condition_number(p, q)
