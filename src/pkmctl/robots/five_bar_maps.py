"""Singularity maps of the five-bar (:mod:`pkmctl.robots.five_bar`): reachability, ``det A``, ``cond(J)``
and the type-1 and type-2 singularity loci over a grid, for one working mode.

Type-1 (serial) singularities are ``b_i = a_i × u_i = 0``, the circles ``ρ_i = l + L`` and
``ρ_i = |L − l|`` about each pivot; type-2 (parallel) singularities are ``det A = u_1 × u_2 = 0``, found
by bisecting every grid edge across which the signed ``det A`` changes sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.robots.base import OK
from pkmctl.robots.five_bar import FiveBar, FiveBarGeometry
from pkmctl.robots.five_bar_kinematics import (
    _P,
    OTHER_ASSEMBLY_MODE,
    PARALLEL_SINGULAR,
    UNREACHABLE,
    _igm_raw,
    _terms,
    map_batch,
)

__all__ = ["SingularityMap", "refine_locus_batch", "serial_singularity_curves", "singularity_map"]


@dataclass(frozen=True)
class SingularityMap:
    """Reachability, singularities and conditioning over an x–y grid, for one working mode.

    Arrays are (ny, nx), row ``j`` at ``y[j]``, column ``i`` at ``x[i]``.

    Parameters
    ----------
    x, y : ndarray
        Grid abscissas and ordinates, m.
    reachable : ndarray of bool
        Both chains reach the point (``|L − l| ≤ ρ_i ≤ l + L``).
    in_mode : ndarray of bool
        Regular and in the robot's assembly mode: where the robot can work.
    det_a : ndarray
        Signed normalised ``det A / L²`` at the working mode's IGM (0 where unreachable); its sign is
        the assembly mode, its zeros the type-2 singularities.
    serial_margin : ndarray
        ``min_i |b_i|/(l L)``, the sine of the smaller arm–forearm angle (0 at type-1 singularities
        and where unreachable).
    cond : ndarray
        2-norm condition number of ``J`` (``inf`` where unreachable or singular).
    parallel_locus : ndarray, shape (k, 2)
        Points of the type-2 singularity locus, m: every grid edge across which ``det A`` changes
        sign, bisected to ``|det A|/L² ≤ 1e-12``.
    serial_locus : list of ndarray
        Type-1 singularity curves (circles ``ρ_i = l + L`` and ``ρ_i = |L − l|``), each (k, 2), m.
    working_mode, assembly_mode : str
        The modes mapped.
    """

    x: np.ndarray
    y: np.ndarray
    reachable: np.ndarray
    in_mode: np.ndarray
    det_a: np.ndarray
    serial_margin: np.ndarray
    cond: np.ndarray
    parallel_locus: np.ndarray
    serial_locus: list
    working_mode: str
    assembly_mode: str


def singularity_map(robot: FiveBar, x, y) -> SingularityMap:
    """Map reachability, ``|det A|``, ``cond(J)`` and the singularity loci over a grid.

    Parameters
    ----------
    robot : FiveBar
        Robot whose working mode is mapped (its assembly mode defines :attr:`SingularityMap.in_mode`).
    x, y : array_like, 1-D
        Grid abscissas and ordinates, m.

    Returns
    -------
    SingularityMap
    """
    x, y = _grid_axis(x, "x"), _grid_axis(y, "y")
    p = robot.packed()
    XX, YY = np.meshgrid(x, y)
    pts = np.column_stack([XX.ravel(), YY.ravel()])
    det, cond, margin, status = (a.reshape(XX.shape) for a in map_batch(p, pts))
    locus = _parallel_locus(p, XX, YY, det, status)
    return SingularityMap(
        x=x, y=y, reachable=status != UNREACHABLE, in_mode=status == OK, det_a=det, serial_margin=margin,
        cond=cond, parallel_locus=locus, serial_locus=serial_singularity_curves(robot.geometry),
        working_mode=robot.working_mode, assembly_mode=robot.assembly_mode)


def serial_singularity_curves(geometry: FiveBarGeometry, n: int = 361) -> list[np.ndarray]:
    """Type-1 singularity loci in the plane: circles about each pivot of radii ``l + L`` and ``|L − l|``.

    For ``l = L`` the inner circle is the pivot itself (the folded chain), returned as one point.

    Parameters
    ----------
    geometry : FiveBarGeometry
        Link lengths and spacing.
    n : int
        Points per circle.
    """
    t = np.linspace(0.0, 2 * math.pi, n)
    circle = np.column_stack([np.cos(t), np.sin(t)])
    curves = []
    for px in geometry.pivots:
        centre = np.array([px, 0.0])
        for radius in (geometry.l + geometry.L, abs(geometry.L - geometry.l)):
            curves.append(centre + radius * circle if radius > 0 else centre[None, :])
    return curves


def _grid_axis(a, name: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=float)
    if arr.ndim != 1 or arr.size < 2 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a 1-D array of at least 2 finite values")
    return arr


def _parallel_locus(p, XX, YY, det, status) -> np.ndarray:
    """Bisect every grid edge across which the signed ``det A`` changes sign."""
    regular = (status == OK) | (status == OTHER_ASSEMBLY_MODE)
    starts, ends = [], []
    for axis in (0, 1):
        a = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        b = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        cross = regular[a] & regular[b] & (det[a] * det[b] < 0)
        starts.append(np.column_stack([XX[a][cross], YY[a][cross]]))
        ends.append(np.column_stack([XX[b][cross], YY[b][cross]]))
    A, B = np.concatenate(starts), np.concatenate(ends)
    out = np.empty_like(A)
    found = refine_locus_batch(p, A, B, out)
    on_grid = np.column_stack([XX[status == PARALLEL_SINGULAR], YY[status == PARALLEL_SINGULAR]])
    return np.concatenate([out[found], on_grid])


@kernel
def _signed_det(p, x, y):
    """``(det A/L², ok)`` at the working mode's IGM of ``(x, y)``; ok False if unreachable or folded."""
    q1, q2, st = _igm_raw(p, x, y)
    if st != OK:
        return 0.0, False
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    det = _terms(p, c1, s1, c2, s2, x, y)[6]
    return det / (p[_P.L_FOREARM] * p[_P.L_FOREARM]), True


@kernel
def refine_locus_batch(p, A, B, out):
    """Bisect each segment ``A_k B_k`` (``det A`` of opposite signs) to a zero of ``det A`` into ``out``.

    Returns whether each segment gave a point with ``|det A|/L² ≤ 1e-12`` (False if the segment leaves
    the reachable set).

    Parameters
    ----------
    p : ndarray
        The five-bar's packed parameter vector (:class:`~pkmctl.robots.five_bar_kinematics.FiveBarPacked`).
    A, B : ndarray, shape (N, 2)
        The segments' end points, one segment per row, m.
    out : ndarray, shape (N, 2)
        Written: the point found on each segment, m.
    """
    found = np.zeros(A.shape[0], dtype=np.bool_)
    for k in range(A.shape[0]):
        ax, ay, bx, by = A[k, 0], A[k, 1], B[k, 0], B[k, 1]
        da = _signed_det(p, ax, ay)[0]
        ok = True
        for _ in range(80):
            mx, my = 0.5 * (ax + bx), 0.5 * (ay + by)
            dm, ok = _signed_det(p, mx, my)
            if not ok or dm == 0.0:
                break
            if (dm > 0.0) == (da > 0.0):
                ax, ay, da = mx, my, dm
            else:
                bx, by = mx, my
        out[k, 0], out[k, 1] = 0.5 * (ax + bx), 0.5 * (ay + by)
        found[k] = ok and abs(_signed_det(p, out[k, 0], out[k, 1])[0]) <= 1e-12
    return found
