"""The compiled interfaces every component of the closed loop implements.

A component is a frozen parameter vector, an explicit state vector and a Numba-compiled ``step``
with one of the signatures below (all arrays float64, 1-D, contiguous). The closed loop
(:mod:`pkmctl.loop`) receives the steps as first-class function values of these exact types, so
it is compiled once, cached on disk, and runs any combination of plant, observer and controller
without recompiling — including ones a user writes. (Passing Numba dispatchers of arbitrary type
instead would specialise the loop per combination and defeat the on-disk cache: measured, every
new process recompiled it.)

``PLANT_DERIV(pp, x, tau, dx)``
    writes ``ẋ`` of the plant state ``x`` under the applied joint torque ``tau`` into ``dx``. Every
    plant's state starts with the arm-side joints ``[q, q̇]`` (2n entries); a plant may add more
    after them (the flexible plant: the motor side ``[θ_m, θ̇_m]``).
``PLANT_SENSE(pp, x, y)``
    writes the encoder-side joint positions (``y[:n]``) and their true rates (``y[n:]``, read only
    by the oracle velocity source) into ``y``.
``PLANT_CHECK(pp, x) -> int``
    0 while ``x`` is a valid configuration, else a robot status code (singular, unreachable).
``OBSERVER_STEP(rp, op, state, q_m, tau_prev, ref, vhat)``
    updates ``state`` with the quantized measurement ``q_m`` and the saturated torque of the previous
    period, reading the reference row ``ref`` (:data:`REFERENCE_ROW`); writes the velocity estimate.
``CONTROLLER_STEP(rp, cp, state, q_m, vhat, ref, tau)``
    writes the commanded torque ``tau`` and advances the controller state by one period.
``VIBRATION_STEP(rp, vp, state, q_m, vhat, y_aux, ref, tau_prev, tau, u_aux)``
    the vibration-control stage, after the controller: reads the auxiliary measurements ``y_aux``
    and the torque sent in the previous period ``tau_prev`` (as the observer does)
    (the platform accelerometer, :mod:`pkmctl.plant.auxiliary`), may add to the controller's torque
    ``tau`` (feedback of the elastic coordinates) and writes the auxiliary commands ``u_aux`` (the
    piezo amplifiers' input voltages); advances its state by one period.

Auxiliary channels: a plant's input may be ``[τ (n), u_aux (p)]`` and its sensed vector
``[q (n), q̇ (n), y_aux (a)]`` (:mod:`pkmctl.plant.auxiliary`); without them (``p = a = 0``) every
vector is as above.

``rp`` is the packed vector of the **nominal** robot (what the controller and the observer believe;
never the plant's truth), for model-based components to pass to :mod:`pkmctl.robots.model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import types

__all__ = [
    "CONTROLLER_STEP", "Component", "OBSERVER_STEP", "PLANT_CHECK", "PLANT_DERIV", "PLANT_SENSE",
    "REFERENCE_ROW", "VIBRATION_STEP"
]

_V = types.float64[::1]

PLANT_DERIV = types.void(_V, _V, _V, _V)
PLANT_SENSE = types.void(_V, _V, _V)
PLANT_CHECK = types.int64(_V, _V)
OBSERVER_STEP = types.void(_V, _V, _V, _V, _V, _V, _V)
CONTROLLER_STEP = types.void(_V, _V, _V, _V, _V, _V, _V)
VIBRATION_STEP = types.void(_V, _V, _V, _V, _V, _V, _V, _V, _V, _V)

REFERENCE_ROW = "q_d (n), q̇_d (n), q̈_d (n), X_d (m), Ẋ_d (m), Ẍ_d (m)"
"""What one reference row holds, in order: the joint reference (rad, rad/s, rad/s²), then the task-space
reference (m, m/s, m/s²); a component reads what it needs."""


@dataclass(frozen=True)
class Component:
    """A compiled step with its parameters and initial state, ready for the closed loop.

    Parameters
    ----------
    name : str
        What the component is, for reports (e.g. ``"dual_mode"``).
    step : numba dispatcher
        The compiled step, with the signature of its role.
    params : ndarray
        Parameter vector the step reads.
    state0 : ndarray
        Initial state.
    state_names : tuple of str
        Names of the state entries, for logs.
    scratch : int
        Entries at the end of the state that are working memory of the step (not logged).
    """

    name: str
    step: object
    params: np.ndarray
    state0: np.ndarray
    state_names: tuple[str, ...] = ()
    scratch: int = 0

    @property
    def logged(self) -> int:
        """How many leading state entries the loop logs."""
        return self.state0.size - self.scratch

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", np.ascontiguousarray(self.params, dtype=float))
        object.__setattr__(self, "state0", np.ascontiguousarray(self.state0, dtype=float))
