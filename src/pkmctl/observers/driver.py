"""Run one observer open loop over a recorded or synthetic signal, compiled.

Used by the observer analysis (frequency responses, encoder-resolution study) and the tests: the
observer sees exactly what it sees in the closed loop — the measurement at ``t_k``, the torque of
the previous period and the reference row — and, as in :mod:`pkmctl.loop`, it is not stepped at
k = 0, where the estimate is its initial one.
"""

from __future__ import annotations

import numpy as np
from numba import types

from pkmctl.compiler import kernel
from pkmctl.kernels import OBSERVER_STEP

__all__ = ["observe"]

_V = types.float64[::1]
_M = types.float64[:, ::1]


@kernel(types.void(types.FunctionType(OBSERVER_STEP), _V, _V, _V, _M, _M, _M, _V, _M))
def _observe(step, rp, op, state, q_m, tau, ref, vhat0, out):
    vhat = vhat0.copy()
    out[0] = vhat
    for k in range(1, q_m.shape[0]):
        step(rp, op, state, q_m[k], tau[k - 1], ref[k], vhat)
        out[k] = vhat


def observe(component, robot, vhat0, q_m, tau=None, ref=None, state0=None) -> np.ndarray:
    """Velocity estimates of ``component`` for measurements ``q_m`` (N, n).

    Parameters
    ----------
    component : Component
        A built observer.
    robot : Robot
        The nominal robot the observer was built for (its model, for model-based observers).
    vhat0 : ndarray
        Estimate at k = 0, rad/s.
    q_m : ndarray, shape (N, n)
        Measurements, rad.
    tau : ndarray, shape (N, n), optional
        Applied torques (model-based observers), N·m; zeros by default.
    ref : ndarray, shape (N, 3n), optional
        Reference rows; zeros by default.
    state0 : ndarray, optional
        Initial state instead of ``component.state0`` (e.g. a wrong one).

    Returns
    -------
    ndarray, shape (N, n)
        Estimates, rad/s.
    """
    q_m = np.ascontiguousarray(q_m, dtype=float)
    N, n = q_m.shape
    tau = np.zeros((N, n)) if tau is None else np.ascontiguousarray(tau, dtype=float)
    ref = np.zeros((N, 3 * n)) if ref is None else np.ascontiguousarray(ref, dtype=float)
    state = np.array(component.state0 if state0 is None else state0, dtype=float)
    out = np.empty((N, n))
    _observe(component.step, robot.packed(), component.params, state, q_m, tau, ref,
             np.ascontiguousarray(vhat0, dtype=float), out)
    return out
