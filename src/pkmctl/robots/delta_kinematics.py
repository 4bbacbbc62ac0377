"""The Delta's packed layout and its kinematics, compiled: the inverse geometric model (each arm's
angle from the platform's position), the direct geometric model (the intersection of the three
forearm spheres), the assembly mode, and the first- and second-order kinematics
(:mod:`pkmctl.robots.delta` holds the robot, its parameters and its dynamics).
"""

from __future__ import annotations

import math
from enum import IntEnum

from pkmctl.compiler import kernel
from pkmctl.robots.linalg3 import cross as _cross
from pkmctl.robots.linalg3 import inverse3 as _inverse3

__all__ = [
    "CODE", "DeltaPacked", "OK", "OTHER_MODE", "PARALLEL_SINGULAR", "SERIAL_SINGULAR", "UNREACHABLE",
    "dgm_point", "igm_point", "kinematics_point",
]

CODE = 3
"""The Delta's dispatch code, entry 0 of its packed vector (Par2 is 1, the five-bar 2)."""


class DeltaPacked(IntEnum):
    """Layout of the Delta's packed parameter vector (:meth:`Delta.packed`)."""

    CODE = 0
    BASE_RADIUS = 1
    PLATFORM_RADIUS = 2
    L_ARM = 3
    L_FOREARM = 4
    I_A = 5
    M_TOT = 6
    M_G = 7
    F_V = 8
    G = 9


_P = DeltaPacked


# Status codes (the same numbering as Par2's).
OK, UNREACHABLE, PARALLEL_SINGULAR, SERIAL_SINGULAR, OTHER_MODE = 0, 1, 2, 3, 4


_SINGULAR_TOL = 1e-9


_SQRT3_2 = math.sqrt(3.0) / 2.0


@kernel
def _axis(i):
    """``(cos φ_i, sin φ_i)`` of actuator ``i``."""
    if i == 0:
        return 1.0, 0.0
    if i == 1:
        return -0.5, _SQRT3_2
    return -0.5, -_SQRT3_2


@kernel
def _igm_arm(p, i, x, y, z):
    """Knees-out joint angle of arm ``i`` reaching ``(x, y, z)``: ``(q_i, status)``."""
    l, L = p[_P.L_ARM], p[_P.L_FOREARM]
    cp, sp = _axis(i)
    a = x * cp + y * sp - (p[_P.BASE_RADIUS] - p[_P.PLATFORM_RADIUS])
    b = -x * sp + y * cp
    rho = math.sqrt(a * a + z * z)
    k = (a * a + b * b + z * z + l * l - L * L) / (2.0 * l)
    if rho == 0.0 or abs(k) > rho:
        return 0.0, UNREACHABLE
    c = k / rho
    if c >= 1.0 - _SINGULAR_TOL or c <= -1.0 + _SINGULAR_TOL:
        return 0.0, SERIAL_SINGULAR
    return math.atan2(z, a) - math.acos(c), OK


@kernel
def igm_point(p, x, y, z):
    """IGM of one point: ``(q1, q2, q3, status)``, knees-out, in the assembly mode of the DGM.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    x, y, z : float
        Platform position, m (z down).
    """
    q1, st = _igm_arm(p, 0, x, y, z)
    if st != OK:
        return 0.0, 0.0, 0.0, st
    q2, st = _igm_arm(p, 1, x, y, z)
    if st != OK:
        return 0.0, 0.0, 0.0, st
    q3, st = _igm_arm(p, 2, x, y, z)
    if st != OK:
        return 0.0, 0.0, 0.0, st
    st = _assembly_mode(p, q1, q2, q3, x, y, z)
    if st != OK:
        return 0.0, 0.0, 0.0, st
    return q1, q2, q3, OK


@kernel
def _assembly_mode(p, q1, q2, q3, x, y, z):
    """OK if ``X`` is below the plane of the sphere centres (the DGM's solution), else a status.

    With ``n = (S_2 − S_1) × (S_3 − S_1)``, ``det A = (X − S_1)·n``: the DGM's solution has
    ``det A · n_z > 0``; the mirror solution (platform above the centres) is outside the workspace
    of that assembly mode.
    """
    c1, s1, c2, s2, c3, s3 = _cos_sin3(q1, q2, q3)
    s1x, s1y, s1z = _sphere_centre(p, 0, c1, s1)
    s2x, s2y, s2z = _sphere_centre(p, 1, c2, s2)
    s3x, s3y, s3z = _sphere_centre(p, 2, c3, s3)
    nx, ny, nz = _cross(s2x - s1x, s2y - s1y, s2z - s1z, s3x - s1x, s3y - s1y, s3z - s1z)
    det = (x - s1x) * nx + (y - s1y) * ny + (z - s1z) * nz
    L = p[_P.L_FOREARM]
    if abs(det) < _SINGULAR_TOL * L * L * L:
        return PARALLEL_SINGULAR
    if det * nz < 0.0 or (nz == 0.0 and det < 0.0):
        return UNREACHABLE
    return OK


@kernel
def _sphere_centre(p, i, c, s):
    """Centre ``S_i = A_i − r e_i`` of forearm ``i``'s sphere for ``cos q_i = c, sin q_i = s``."""
    cp, sp = _axis(i)
    rad = p[_P.BASE_RADIUS] - p[_P.PLATFORM_RADIUS] + p[_P.L_ARM] * c
    return rad * cp, rad * sp, p[_P.L_ARM] * s


@kernel
def _trilaterate(s1x, s1y, s1z, s2x, s2y, s2z, s3x, s3y, s3z, L):
    """Lower intersection of three spheres of radius ``L``: ``(x, y, z, status)``."""
    dx, dy, dz = s2x - s1x, s2y - s1y, s2z - s1z
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d < _SINGULAR_TOL * L:
        return 0.0, 0.0, 0.0, PARALLEL_SINGULAR
    exx, exy, exz = dx / d, dy / d, dz / d
    fx, fy, fz = s3x - s1x, s3y - s1y, s3z - s1z
    i = exx * fx + exy * fy + exz * fz
    gx, gy, gz = fx - i * exx, fy - i * exy, fz - i * exz
    j = math.sqrt(gx * gx + gy * gy + gz * gz)
    if j < _SINGULAR_TOL * L:
        return 0.0, 0.0, 0.0, PARALLEL_SINGULAR
    eyx, eyy, eyz = gx / j, gy / j, gz / j
    ezx, ezy, ezz = _cross(exx, exy, exz, eyx, eyy, eyz)
    u = 0.5 * d
    v = (i * i + j * j - 2.0 * i * u) / (2.0 * j)
    h2 = L * L - u * u - v * v
    if h2 <= 2.0 * _SINGULAR_TOL * L * L:
        return 0.0, 0.0, 0.0, PARALLEL_SINGULAR
    h = math.sqrt(h2) if ezz >= 0.0 else -math.sqrt(h2)
    return (s1x + u * exx + v * eyx + h * ezx, s1y + u * exy + v * eyy + h * ezy,
            s1z + u * exz + v * eyz + h * ezz, OK)


@kernel
def _dgm_cs(p, c1, s1, c2, s2, c3, s3):
    s1x, s1y, s1z = _sphere_centre(p, 0, c1, s1)
    s2x, s2y, s2z = _sphere_centre(p, 1, c2, s2)
    s3x, s3y, s3z = _sphere_centre(p, 2, c3, s3)
    return _trilaterate(s1x, s1y, s1z, s2x, s2y, s2z, s3x, s3y, s3z, p[_P.L_FOREARM])


@kernel
def _cos_sin3(q1, q2, q3):
    return math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3)


@kernel
def dgm_point(p, q1, q2, q3):
    """DGM of one configuration: ``(x, y, z, status)``.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    """
    c1, s1, c2, s2, c3, s3 = _cos_sin3(q1, q2, q3)
    return _dgm_cs(p, c1, s1, c2, s2, c3, s3)


@kernel
def _forearm(p, i, c, s, x, y, z):
    """Forearm vector ``u_i = X − S_i``, ``b_i = u_iᵀv_i`` and ``u_iᵀw_i`` of arm ``i``.

    Returns ``(ux, uy, uz, b, uw, vx, vy, vz)`` with ``v_i = ∂A_i/∂q_i``.
    """
    l = p[_P.L_ARM]
    cp, sp = _axis(i)
    sx, sy, sz = _sphere_centre(p, i, c, s)
    ux, uy, uz = x - sx, y - sy, z - sz
    vx, vy, vz = -l * s * cp, -l * s * sp, l * c
    b = ux * vx + uy * vy + uz * vz
    uw = l * (c * (ux * cp + uy * sp) + s * uz)
    return ux, uy, uz, b, uw, vx, vy, vz


@kernel
def kinematics_point(p, q1, q2, q3, d1, d2, d3):
    """Position, Jacobian and ``J̇q̇`` at one state.

    Returns ``(x, y, z, J00, J01, J02, J10, J11, J12, J20, J21, J22, jx, jy, jz, status)``.

    Parameters
    ----------
    p : ndarray
        The Delta's packed parameter vector (:class:`DeltaPacked`).
    q1, q2, q3 : float
        Joint angles, rad.
    d1, d2, d3 : float
        Joint rates ``q̇``, rad/s.
    """
    c1, s1, c2, s2, c3, s3 = _cos_sin3(q1, q2, q3)
    x, y, z, st = _dgm_cs(p, c1, s1, c2, s2, c3, s3)
    if st != OK:
        return (x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, st)
    u1x, u1y, u1z, b1, w1, v1x, v1y, v1z = _forearm(p, 0, c1, s1, x, y, z)
    u2x, u2y, u2z, b2, w2, v2x, v2y, v2z = _forearm(p, 1, c2, s2, x, y, z)
    u3x, u3y, u3z, b3, w3, v3x, v3y, v3z = _forearm(p, 2, c3, s3, x, y, z)
    det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inverse3(
        u1x, u1y, u1z, u2x, u2y, u2z, u3x, u3y, u3z)
    L, l = p[_P.L_FOREARM], p[_P.L_ARM]
    st = OK
    if abs(det) < _SINGULAR_TOL * L * L * L:
        st = PARALLEL_SINGULAR
    elif min(abs(b1), abs(b2), abs(b3)) < _SINGULAR_TOL * l * L:
        st = SERIAL_SINGULAR
    if st != OK:
        return (x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, st)
    J00, J01, J02 = i00 * b1, i01 * b2, i02 * b3
    J10, J11, J12 = i10 * b1, i11 * b2, i12 * b3
    J20, J21, J22 = i20 * b1, i21 * b2, i22 * b3
    xd = J00 * d1 + J01 * d2 + J02 * d3
    yd = J10 * d1 + J11 * d2 + J12 * d3
    zd = J20 * d1 + J21 * d2 + J22 * d3
    # c_i = ‖Ẋ − v_i q̇_i‖² + (u_iᵀ w_i) q̇_i²,  J̇q̇ = −A⁻¹ c
    k1 = (xd - v1x * d1) ** 2 + (yd - v1y * d1) ** 2 + (zd - v1z * d1) ** 2 + w1 * d1 * d1
    k2 = (xd - v2x * d2) ** 2 + (yd - v2y * d2) ** 2 + (zd - v2z * d2) ** 2 + w2 * d2 * d2
    k3 = (xd - v3x * d3) ** 2 + (yd - v3y * d3) ** 2 + (zd - v3z * d3) ** 2 + w3 * d3 * d3
    jx = -(i00 * k1 + i01 * k2 + i02 * k3)
    jy = -(i10 * k1 + i11 * k2 + i12 * k3)
    jz = -(i20 * k1 + i21 * k2 + i22 * k3)
    return (x, y, z, J00, J01, J02, J10, J11, J12, J20, J21, J22, jx, jy, jz, OK)
