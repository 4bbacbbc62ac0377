"""What the task-space controllers share: the robot's task-space quantities and a small linear solver.

The Cartesian controllers (:mod:`~pkmctl.control.computed_torque`, :mod:`~pkmctl.control.cartesian_dual_mode`,
:mod:`~pkmctl.control.dual_space`) compute, every period, the platform position ``X = DGM(q_m)`` from the
measured joints (the paper's task-space errors are computed that way, "from the forward kinematic model
of the robot", section 6.1), the Jacobian
``J_m(q_m)`` and ``J̇_m q̇̂`` with the observer's velocity, through the robot's flat kinematics kernel
(:func:`pkmctl.robots.model.task_kinematics`), into their working memory. The robots here are square
(``m = n``: Par2 and the five-bar 2 × 2, the Delta 3 × 3), so ``J_m⁻¹`` exists away from singularities;
:func:`invert` computes it in place by Gauss–Jordan elimination with partial pivoting.

At build time (NumPy, outside the period): :func:`gravity_vector` (``g_vec``, the gravity acceleration in
task coordinates), :func:`task_inertia` (``Λ = J⁻ᵀ M J⁻¹``, Khatib's operational-space inertia of the
platform) and :func:`centre_scales`, the two numbers the design rules of the task-space gains use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pkmctl.errors import ScenarioError

__all__ = [
    "centre_scales", "check_square", "copy", "gravity_vector", "invert", "platform_mass", "task_inertia"
]


def check_square(robot, kind: str) -> tuple[int, int]:
    """``(n, m)`` of ``robot``; raise ScenarioError unless it has as many task axes as joints.

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    kind : str
        The controller's kind, for the message.
    """
    n, m = robot.n_joints, len(robot.axes)
    if n != m:
        raise ScenarioError(f"controller.kind = {kind!r} needs a robot with as many task axes as joints "
                            f"(J_m square), the {robot.kind} has {m} axes and {n} joints")
    return n, m


def gravity_vector(robot) -> np.ndarray:
    """Gravity acceleration ``g_vec`` in task coordinates (m/s², shape (m,)), from the robot's own model.

    The full model's regressor column of ``M_tot`` is ``J_mᵀ(Ẍ − g_vec)``; at rest (``Ẍ = 0``) it is
    ``−J_mᵀ g_vec``, so ``g_vec = −J_m⁻ᵀ W_Mtot`` at the workspace centre (zero on a horizontal five-bar).

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    """
    q = robot.igm(robot.centre)
    n = robot.n_joints
    column = robot.regressor(q, np.zeros(n), np.zeros(n))[0][:, robot.regressor_names().index("M_tot")]
    g = -np.linalg.solve(robot.jacobian(q).T, column)
    return np.where(np.abs(g) < 1e-12 * max(1.0, float(np.max(np.abs(g)))), 0.0, g)


def platform_mass(robot) -> float:
    """The mass moving with the platform ``M_tot`` of the robot's model, kg.

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    """
    return float(robot.base_parameters()[robot.regressor_names().index("M_tot")])


def task_inertia(robot, q) -> np.ndarray:
    """Operational-space inertia ``Λ(q) = J_m⁻ᵀ M(q) J_m⁻¹`` of the full model at ``q``, kg, (m, m).

    Parameters
    ----------
    robot : Robot
        The robot.
    q : array_like, shape (n,)
        Joint angles, rad.
    """
    Ji = np.linalg.inv(robot.jacobian(q))
    return Ji.T @ robot.inertia(q) @ Ji


def centre_scales(robot) -> dict[str, float]:
    """The workspace-centre numbers the task-space design rules use.

    Parameters
    ----------
    robot : Robot
        The nominal robot.

    Returns
    -------
    dict
        ``joint_inertia`` Ī: mean diagonal of the joint-space inertia ``M(q_c)``, kg·m²;
        ``task_inertia`` Λ̄: mean diagonal of ``Λ(q_c)``, kg; ``jacobian_scale`` c: the RMS singular value
        of ``J_m(q_c)``, ``c² = tr(J_mᵀJ_m)/n``, m/rad (Par2: 0.3817).
    """
    q = robot.igm(robot.centre)
    J = robot.jacobian(q)
    return {"joint_inertia": float(np.mean(np.diag(robot.inertia(q)))),
            "task_inertia": float(np.mean(np.diag(task_inertia(robot, q)))),
            "jacobian_scale": float(np.sqrt(np.trace(J.T @ J) / robot.n_joints))}


@njit(inline="always")
def invert(w, a, inv, n):
    """Inverse of the ``n × n`` row-major matrix at ``w[a:a+n²]`` into ``w[inv:inv+n²]``.

    Gauss–Jordan elimination with partial pivoting, in place (the matrix at ``a`` is destroyed);
    returns False, leaving ``inv`` undefined, if a pivot is exactly zero. Allocation-free.

    Parameters
    ----------
    w : ndarray
        Working memory holding the matrix and receiving its inverse.
    a : int
        Offset of the matrix in ``w`` (destroyed).
    inv : int
        Offset of the inverse in ``w``.
    n : int
        Size of the matrix.
    """
    for i in range(n):
        for j in range(n):
            w[inv + i * n + j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        best = abs(w[a + c * n + c])
        for r in range(c + 1, n):
            v = abs(w[a + r * n + c])
            if v > best:
                best, p = v, r
        if best == 0.0:
            return False
        if p != c:
            for j in range(n):
                t = w[a + c * n + j]
                w[a + c * n + j] = w[a + p * n + j]
                w[a + p * n + j] = t
                t = w[inv + c * n + j]
                w[inv + c * n + j] = w[inv + p * n + j]
                w[inv + p * n + j] = t
        piv = 1.0 / w[a + c * n + c]
        for j in range(n):
            w[a + c * n + j] *= piv
            w[inv + c * n + j] *= piv
        for r in range(n):
            if r != c:
                f = w[a + r * n + c]
                if f != 0.0:
                    for j in range(n):
                        w[a + r * n + j] -= f * w[a + c * n + j]
                        w[inv + r * n + j] -= f * w[inv + c * n + j]
    return True


@njit(inline="always")
def copy(w, src, dst, size):
    """``w[dst:dst+size] = w[src:src+size]`` (no view).

    Parameters
    ----------
    w : ndarray
        Working memory.
    src, dst : int
        Offsets of the source and destination blocks in ``w``.
    size : int
        Entries copied.
    """
    for j in range(size):
        w[dst + j] = w[src + j]
