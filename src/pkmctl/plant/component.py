"""What every simulated plant gives the closed loop (the ``[plant] model`` registry's contract).

A plant builder ``build(robot, q0, config) -> Plant`` takes the **true** robot (payload included),
the initial joint angles and the scenario's ``[plant]`` section, and returns the compiled kernels of
:mod:`pkmctl.kernels` (``PLANT_DERIV``, ``PLANT_SENSE``, ``PLANT_CHECK``) with their parameter vector
and initial state. Every plant state starts with the arm-side ``[q, q̇]`` (2n entries).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Plant"]


@dataclass(frozen=True)
class Plant:
    """A simulated plant, ready for the closed loop.

    Parameters
    ----------
    name : str
        What it is, for reports.
    deriv, sense, check : numba dispatcher
        The compiled kernels (``PLANT_DERIV``, ``PLANT_SENSE``, ``PLANT_CHECK``).
    params : ndarray
        Parameter vector the kernels read.
    state0 : ndarray
        Initial state.
    state_names : tuple of str
        Names of the state entries.
    """

    name: str
    deriv: object
    sense: object
    check: object
    params: np.ndarray
    state0: np.ndarray
    state_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", np.ascontiguousarray(self.params, dtype=float))
        object.__setattr__(self, "state0", np.ascontiguousarray(self.state0, dtype=float))
