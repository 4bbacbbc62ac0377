"""The drives and transmissions as a real robot has them: torque constant, offset, friction, current loop.

Between the torque the controller sends and the torque that moves the rotor, per motor ``i``::

    τ_a,i = τ_cmd,i                                  (ideal current loop), or
    τ̇_a,i = ω_c (τ_cmd,i − τ_a,i)                    (first-order current loop of bandwidth f_c = ω_c/2π)
    τ_eff,i = (1 + κ_i) τ_a,i + τ_0,i − f_c,i tanh(q̇_m,i / v_s) − f_e,i q̇_m,i

with ``κ_i`` the torque-constant error (relative), ``τ_0,i`` a torque offset, ``f_c,i`` the Coulomb
friction (smoothed over ``v_s`` rad/s so that the fixed-step integrator stays accurate; identification
models it as ``f_c sign(q̇)``) and ``f_e,i`` viscous friction added to the robot's own ``f_v``; ``q̇_m``
is the motor-side rate (the joint rate on the rigid plant, the rotor's on the flexible one). With
every term at its default the block is flagged ideal and ``τ_eff = τ_cmd`` exactly.

The block sits in the plant's parameter vector after the robot's packed vector; its last ``n``
entries are the derivative's working memory (each run has its own parameter vector).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

from pkmctl.errors import ScenarioError

__all__ = [
    "ActuationPacked", "FIELDS", "actuation_block", "effective_torque", "lag_rates", "lag_states",
    "per_motor"
]


class ActuationPacked(IntEnum):
    """Layout of the block: flags, then per motor gain, offset, Coulomb, viscous, scratch (n each)."""

    IDEAL = 0
    OMEGA_C = 1
    V_S = 2
    PER_MOTOR = 3


_A = ActuationPacked
FIELDS = 5
"""Per-motor entries: gain, offset, Coulomb, viscous, scratch."""


def per_motor(values: tuple, n: int, default: float, name: str) -> np.ndarray:
    """A per-motor list from the scenario (empty: ``default`` for every motor; one value: for all).

    Parameters
    ----------
    values : tuple of float
        The scenario's values: none, one, or one per motor.
    n : int
        Motors.
    default : float
        The value of every motor when ``values`` is empty.
    name : str
        The ``[plant]`` key, for the error message.

    Raises
    ------
    ScenarioError
        If it has neither 0, 1 nor ``n`` values.
    """
    return np.asarray(_per_motor(values, n, default, name), dtype=float)


def _per_motor(values: tuple, n: int, default: float, name: str) -> list[float]:
    """:func:`per_motor` as a list of floats."""
    values = tuple(values)
    if not values:
        return [float(default)] * n
    if len(values) == 1:
        return [float(values[0])] * n
    if len(values) != n:
        raise ScenarioError(f"plant.{name} must have 1 or {n} values (one per motor), got {len(values)}")
    return [float(v) for v in values]


def actuation_block(config, n: int) -> np.ndarray:
    """The block of the ``[plant]`` section ``config`` for ``n`` motors (:class:`ActuationPacked`);
    a ``config`` without these keys (a bare transmission) gives the ideal block.

    Parameters
    ----------
    config
        The ``[plant]`` section: ``torque_constant_error`` (relative), ``torque_offset`` (N·m),
        ``coulomb`` (N·m), ``viscous_extra`` (N·m·s/rad), per motor; ``current_loop_hz`` (Hz, 0: ideal
        loop) and ``friction_smoothing`` (rad/s).
    n : int
        Motors.
    """
    def get(name, default):
        return getattr(config, name, default)

    gain = [1.0 + e for e in _per_motor(get("torque_constant_error", ()), n, 0.0, "torque_constant_error")]
    offset = _per_motor(get("torque_offset", ()), n, 0.0, "torque_offset")
    coulomb = _per_motor(get("coulomb", ()), n, 0.0, "coulomb")
    viscous = _per_motor(get("viscous_extra", ()), n, 0.0, "viscous_extra")
    f_c = get("current_loop_hz", 0.0)
    ideal = (f_c == 0.0 and all(g == 1.0 for g in gain) and not any(offset) and not any(coulomb)
             and not any(viscous))  # plain floats (a NaN counts as set, as with numpy's any)
    head = [float(ideal), 2 * math.pi * f_c, get("friction_smoothing", 1e-3)]
    return np.array(head + gain + offset + coulomb + viscous + [0.0] * n, dtype=float)


def lag_states(config) -> int:
    """1 when the plant carries a current-loop state per motor, else 0.

    Parameters
    ----------
    config
        The ``[plant]`` section (its ``current_loop_hz``, Hz: a current loop when positive).
    """
    return 1 if getattr(config, "current_loop_hz", 0.0) > 0.0 else 0


@njit(inline="always")
def effective_torque(pp, a0, x, tau, rate, lag, n):
    """``τ_eff`` into the block's scratch and its offset returned; ``x[rate + i]`` is motor i's rate,
    ``x[lag + i]`` its current-loop state (``lag < 0``: none). Ideal block: ``tau`` itself, offset −1.

    Parameters
    ----------
    pp : ndarray of float64
        The plant's parameter vector; the block starts at ``a0`` and its scratch gets ``τ_eff`` (N·m).
    a0 : int
        Where the block starts in ``pp``.
    x : ndarray of float64
        The plant's state: motor rates (rad/s) from ``rate``, current-loop torques (N·m) from ``lag``.
    tau : ndarray of float64, shape (n,)
        The commanded torques, N·m.
    rate, lag : int
        Where the motor rates and the current-loop states start in ``x`` (``lag < 0``: no current
        loop).
    n : int
        Motors.
    """
    if pp[a0 + _A.IDEAL] > 0.0:
        return -1
    base = a0 + _A.PER_MOTOR
    out = base + 4 * n
    vs = pp[a0 + _A.V_S]
    for i in range(n):
        t = x[lag + i] if lag >= 0 else tau[i]
        v = x[rate + i]
        pp[out + i] = (pp[base + i] * t + pp[base + n + i] - pp[base + 2 * n + i] * math.tanh(v / vs)
                       - pp[base + 3 * n + i] * v)
    return out


@njit(inline="always")
def lag_rates(pp, a0, x, tau, lag, dx, n):
    """``τ̇_a = ω_c (τ_cmd − τ_a)`` into ``dx[lag:lag+n]`` (nothing when there is no current loop).

    Parameters
    ----------
    pp : ndarray of float64
        The plant's parameter vector (the block's ``ω_c``, rad/s, is read).
    a0 : int
        Where the block starts in ``pp``.
    x : ndarray of float64
        The plant's state (the current-loop torques ``τ_a``, N·m, from ``lag``).
    tau : ndarray of float64, shape (n,)
        The commanded torques ``τ_cmd``, N·m.
    lag : int
        Where the current-loop states start in ``x`` and ``dx`` (``lag < 0``: none).
    dx : ndarray of float64
        The state derivative, written at ``lag:lag+n`` (N·m/s).
    n : int
        Motors.
    """
    if lag < 0:
        return
    w = pp[a0 + _A.OMEGA_C]
    for i in range(n):
        dx[lag + i] = w * (tau[i] - x[lag + i])
