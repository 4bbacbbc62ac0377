"""3×3 linear algebra written out for the compiled kernels: cross product, adjugate inverse, and the
2-norm condition number from the extreme eigenvalues of ``JᵀJ`` by cyclic Jacobi rotations (Golub and
Van Loan, *Matrix Computations*, §8.5), on scalars, allocation-free (the Delta's kinematics).
"""

from __future__ import annotations

import math

from pkmctl.compiler import kernel

__all__ = ["condition_number_point", "cross", "inverse3", "jacobi_rotation", "sym3_extreme_eigenvalues"]


@kernel
def cross(ax, ay, az, bx, by, bz):
    """Cross product ``a × b`` of two 3-vectors given by their components.

    Parameters
    ----------
    ax, ay, az : float
        Components of ``a``.
    bx, by, bz : float
        Components of ``b``.
    """
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@kernel
def inverse3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """Determinant and inverse (row-major) of a 3×3 matrix, by the adjugate.

    Parameters
    ----------
    a00, a01, a02, a10, a11, a12, a20, a21, a22 : float
        The matrix's entries, row-major (``a_ij`` in row ``i``, column ``j``).
    """
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0:
        return det, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    inv = 1.0 / det
    return (det, c00 * inv, (a02 * a21 - a01 * a22) * inv, (a01 * a12 - a02 * a11) * inv,
            c01 * inv, (a00 * a22 - a02 * a20) * inv, (a02 * a10 - a00 * a12) * inv,
            c02 * inv, (a01 * a20 - a00 * a21) * inv, (a00 * a11 - a01 * a10) * inv)


@kernel
def condition_number_point(J00, J01, J02, J10, J11, J12, J20, J21, J22):
    """2-norm condition number of a 3×3 matrix from the extreme eigenvalues of ``JᵀJ``.

    Parameters
    ----------
    J00, J01, J02, J10, J11, J12, J20, J21, J22 : float
        The matrix's entries, row-major (for a Jacobian, m/rad).
    """
    a = J00 * J00 + J10 * J10 + J20 * J20
    b = J01 * J01 + J11 * J11 + J21 * J21
    c = J02 * J02 + J12 * J12 + J22 * J22
    d = J00 * J01 + J10 * J11 + J20 * J21
    e = J01 * J02 + J11 * J12 + J21 * J22
    f = J00 * J02 + J10 * J12 + J20 * J22
    lo, hi = sym3_extreme_eigenvalues(a, b, c, d, e, f)
    return math.sqrt(hi / lo) if lo > 0.0 else math.inf


@kernel
def sym3_extreme_eigenvalues(a, b, c, d, e, f):
    """Smallest and largest eigenvalues of ``[[a, d, f], [d, b, e], [f, e, c]]`` (cyclic Jacobi).

    Jacobi rotations keep full accuracy on repeated eigenvalues, which the Delta has at every
    point of its axis of symmetry (the closed-form trigonometric solution loses half the digits).

    Parameters
    ----------
    a, b, c : float
        The diagonal entries.
    d, e, f : float
        The off-diagonal entries ``(0, 1)``, ``(1, 2)`` and ``(0, 2)``.
    """
    for _ in range(30):
        if d * d + e * e + f * f <= 1e-32 * (a * a + b * b + c * c):
            break
        a, b, d, f, e = jacobi_rotation(a, b, d, f, e)  # pair (0, 1), third index 2
        a, c, f, d, e = jacobi_rotation(a, c, f, d, e)  # pair (0, 2), third index 1
        b, c, e, d, f = jacobi_rotation(b, c, e, d, f)  # pair (1, 2), third index 0
    return min(a, b, c), max(a, b, c)


@kernel
def jacobi_rotation(app, aqq, apq, arp, arq):
    """One Jacobi rotation zeroing ``a_pq``: new ``(a_pp, a_qq, a_pq, a_rp, a_rq)``.

    Parameters
    ----------
    app, aqq : float
        The diagonal entries ``a_pp`` and ``a_qq`` of the pair rotated.
    apq : float
        The off-diagonal entry ``a_pq`` zeroed.
    arp, arq : float
        The entries ``a_rp`` and ``a_rq`` of the third index ``r``.
    """
    if apq == 0.0:
        return app, aqq, apq, arp, arq
    theta = (aqq - app) / (2.0 * apq)
    if abs(theta) > 1e150:
        t = 0.5 / theta
    else:
        t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
        t = t if theta >= 0.0 else -t
    cs = 1.0 / math.sqrt(t * t + 1.0)
    sn = t * cs
    return app - t * apq, aqq + t * apq, 0.0, cs * arp - sn * arq, sn * arp + cs * arq
