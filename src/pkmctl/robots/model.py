"""The compiled robot model every component calls: one kernel per contract entry, dispatched on ``p[0]``.

A plant, an observer, a controller or the supervisor calls ``model.forward_dynamics(p, …)`` with the
packed vector of whatever robot the scenario holds; entry 0 of that vector is the robot's code and
selects its kernel (:mod:`pkmctl.robots.base` states the contract). Every kernel here and every robot
kernel it calls is compiled with ``inline="always"``, so the chosen robot's model is inlined into
the calling component, one compiled component serves every robot, and the branch costs a compare.
An unknown code gives the status :data:`UNKNOWN_ROBOT`. Where that branch costs measurably (the rigid
plant's derivative, four times per RK4 step), a kernel specialised to one robot calls its module in
:data:`KERNELS` directly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pkmctl.compiler import kernel
from pkmctl.robots import delta, five_bar, par2

UNKNOWN_ROBOT = 99
"""Status of a packed vector whose code names no robot."""

KERNELS = {par2.CODE: par2, five_bar.CODE: five_bar, delta.CODE: delta}
"""The module of each robot's kernels, by code: what a kernel specialised to one robot calls directly."""


@njit(inline="always")
def igm(p, X, q):
    """Inverse geometric model of ``X`` into ``q``; returns the status."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.igm(p, X, q)
    if c == five_bar.CODE:
        return five_bar.igm(p, X, q)
    if c == delta.CODE:
        return delta.igm(p, X, q)
    return UNKNOWN_ROBOT


@njit(inline="always")
def dgm(p, q, X):
    """Direct geometric model of ``q`` into ``X``; returns the status."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.dgm(p, q, X)
    if c == five_bar.CODE:
        return five_bar.dgm(p, q, X)
    if c == delta.CODE:
        return delta.dgm(p, q, X)
    return UNKNOWN_ROBOT


@njit(inline="always")
def kinematics(p, q, qd, X, J, jdqd):
    """``X = DGM(q)``, ``J`` (m, n) and ``J̇q̇`` at ``(q, q̇)``; returns the status."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.kinematics(p, q, qd, X, J, jdqd)
    if c == five_bar.CODE:
        return five_bar.kinematics(p, q, qd, X, J, jdqd)
    if c == delta.CODE:
        return delta.kinematics(p, q, qd, X, J, jdqd)
    return UNKNOWN_ROBOT


@njit(inline="always")
def forward_dynamics(p, s, so, tau, to, out, oo):
    """Full rigid model: ``q̈`` (rad/s²) into ``out[oo:oo+n]`` from ``q = s[so:so+n]``, ``q̇ = s[so+n:so+2n]``
    and the joint torques ``τ = tau[to:to+n]`` (N·m); returns the status. Offsets, not views: no
    array is created in a caller's per-period path."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.forward_dynamics(p, s, so, tau, to, out, oo)
    if c == five_bar.CODE:
        return five_bar.forward_dynamics(p, s, so, tau, to, out, oo)
    if c == delta.CODE:
        return delta.forward_dynamics(p, s, so, tau, to, out, oo)
    return UNKNOWN_ROBOT


@njit(inline="always")
def inverse_dynamics(p, s, so, acc, ao, out, oo):
    """Full rigid model solved for the torque: ``τ = M(q) q̈ + h(q, q̇)`` (N·m) into ``out[oo:oo+n]`` from
    ``q = s[so:so+n]``, ``q̇ = s[so+n:so+2n]`` and ``q̈ = acc[ao:ao+n]`` (rad/s²); returns the status.
    Offsets, not views, as :func:`forward_dynamics`."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.inverse_dynamics(p, s, so, acc, ao, out, oo)
    if c == five_bar.CODE:
        return five_bar.inverse_dynamics(p, s, so, acc, ao, out, oo)
    if c == delta.CODE:
        return delta.inverse_dynamics(p, s, so, acc, ao, out, oo)
    return UNKNOWN_ROBOT


@njit(inline="always")
def task_kinematics(p, s, so, out, oo):
    """:func:`kinematics` written flat: ``X`` (m), ``J`` row-major (m·n) and ``J̇q̇`` (m) at
    ``q = s[so:so+n]``, ``q̇ = s[so+n:so+2n]`` into ``out[oo:oo+2m+mn]``; returns the status. For a
    caller's per-period working memory, which is one 1-D array (a 2-D view of it would cost a reference
    count per call)."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.task_kinematics(p, s, so, out, oo)
    if c == five_bar.CODE:
        return five_bar.task_kinematics(p, s, so, out, oo)
    if c == delta.CODE:
        return delta.task_kinematics(p, s, so, out, oo)
    return UNKNOWN_ROBOT


@njit(inline="always")
def simplified_dynamics(p, s, so, tau, to, out, oo):
    """The paper's simplified model (12)–(13): ``q̈`` (rad/s²) into ``out[oo:oo+n]`` from
    ``q = s[so:so+n]``, ``q̇ = s[so+n:so+2n]`` and the joint torques ``τ = tau[to:to+n]`` (N·m); returns
    the status. Offsets, not views: no array is created in a caller's per-period path."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.simplified_dynamics(p, s, so, tau, to, out, oo)
    if c == five_bar.CODE:
        return five_bar.simplified_dynamics(p, s, so, tau, to, out, oo)
    if c == delta.CODE:
        return delta.simplified_dynamics(p, s, so, tau, to, out, oo)
    return UNKNOWN_ROBOT


@njit(inline="always")
def configuration_status(p, q):
    """0 inside the working and assembly modes away from singularities, else a status code."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.configuration_status(p, q)
    if c == five_bar.CODE:
        return five_bar.configuration_status(p, q)
    if c == delta.CODE:
        return delta.configuration_status(p, q)
    return UNKNOWN_ROBOT


@njit(inline="always")
def arm_gravity(p, q, i):
    """Gravity column of the simplified regressor for joint ``i`` (per unit ``M_g``), m."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.arm_gravity(p, q, i)
    if c == five_bar.CODE:
        return five_bar.arm_gravity(p, q, i)
    return delta.arm_gravity(p, q, i)


@njit(inline="always")
def condition_number(p, q):
    """``(status, cond(J))`` at ``q``: the 2-norm condition number of the Jacobian."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.condition_number(p, q)
    if c == five_bar.CODE:
        return five_bar.condition_number(p, q)
    if c == delta.CODE:
        return delta.condition_number(p, q)
    return UNKNOWN_ROBOT, np.inf


@njit(inline="always")
def configuration(p, q, X):
    """``(status, cond(J))`` at ``q``, and ``X = DGM(q)`` into ``X``: the configuration checks of
    :func:`configuration_status`, :func:`condition_number` and :func:`dgm` in one evaluation."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.configuration(p, q, X)
    if c == five_bar.CODE:
        return five_bar.configuration(p, q, X)
    if c == delta.CODE:
        return delta.configuration(p, q, X)
    return UNKNOWN_ROBOT, np.inf


@njit(inline="always")
def joint_reference(p, X, Xd, Xdd, q, qd, qdd):
    """Joint reference of one Cartesian sample; returns ``(status, cond(J))``."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.joint_reference(p, X, Xd, Xdd, q, qd, qdd)
    if c == five_bar.CODE:
        return five_bar.joint_reference(p, X, Xd, Xdd, q, qd, qdd)
    if c == delta.CODE:
        return delta.joint_reference(p, X, Xd, Xdd, q, qd, qdd)
    return UNKNOWN_ROBOT, 0.0


@kernel
def joint_reference_batch(p, X, Xd, Xdd, Q, Qd, Qdd, cond):
    """Joint references of every row (``q = IGM(X)``, ``q̇ = J⁻¹Ẋ``, ``q̈ = J⁻¹(Ẍ − J̇q̇)``) and
    cond(J) into ``cond``; returns the row statuses."""
    status = np.zeros(X.shape[0], dtype=np.int64)
    for k in range(X.shape[0]):
        status[k], cond[k] = joint_reference(p, X[k], Xd[k], Xdd[k], Q[k], Qd[k], Qdd[k])
    return status


@kernel
def dgm_batch(p, Q, X):
    """DGM of every row of ``Q`` into ``X``; returns the row statuses (the robot's own batch, chosen
    once: a choice per row costs a third of the DGM)."""
    c = int(p[0])
    if c == par2.CODE:
        return par2.dgm_batch(p, Q, X)
    if c == five_bar.CODE:
        return five_bar.dgm_batch(p, Q, X)
    if c == delta.CODE:
        return delta.dgm_batch(p, Q, X)
    return np.full(Q.shape[0], UNKNOWN_ROBOT, dtype=np.int64)
