"""Modal analysis of the flexible Par2 over the workspace (section 7).

Two boundary conditions bracket what the robot shows:

* ``free``: no control — rotors and arms both move (the frequency the transmission is configured
  by, :class:`~pkmctl.plant.flexible.Transmission`);
* ``motor held``: the rotors held still, as a stiff position loop does at a stop point — the arm
  side rings alone on its springs, ``K_a v = ω² M_a v`` with ``M_a = I_arm·1 + J_mᵀ M_tot J_m``,
  ``K_a = k·1``. This is the frequency the residual vibration has, and the one to shape for.

Both change with the configuration through ``J_mᵀ M_tot J_m``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import eigh

from pkmctl.plant.flexible import natural_frequencies

__all__ = ["held_frequencies", "workspace_map"]


def held_frequencies(robot, q: np.ndarray, k: float) -> np.ndarray:
    """Elastic frequencies (Hz, ascending) with the rotors held, at arm configuration ``q``.

    Parameters
    ----------
    robot : Robot
        A two-joint robot (Par2): its arm inertia ``I_arm`` (kg·m²), ``M_tot`` (kg) and Jacobian.
    q : ndarray, shape (2,)
        Arm-side configuration, rad.
    k : float
        Transmission stiffness, N·m/rad.
    """
    dyn = robot.dynamics
    J = robot.jacobian(np.asarray(q, dtype=float))
    M = dyn.I_arm * np.eye(2) + dyn.M_tot * J.T @ J
    return np.sqrt(eigh(k * np.eye(2), M, eigvals_only=True)) / (2 * math.pi)


def workspace_map(robot, k: float, x: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
    """First and second frequencies (Hz) on the grid ``x × z`` (m), free and with rotors held.

    Parameters
    ----------
    robot : Robot
        A two-joint robot in the x–z plane (Par2).
    k : float
        Transmission stiffness, N·m/rad.
    x, z : ndarray
        The grid's abscissas and depths, m.

    Returns
    -------
    dict
        ``x``, ``z`` and arrays of shape (len(z), len(x)): ``free_1``, ``free_2``, ``held_1``,
        ``held_2`` (NaN where the point is unreachable).
    """
    out = {name: np.full((len(z), len(x)), np.nan) for name in ("free_1", "free_2", "held_1", "held_2")}
    for i, zi in enumerate(z):
        for j, xj in enumerate(x):
            try:
                q = robot.igm([xj, zi])
            except ValueError:
                continue
            out["free_1"][i, j], out["free_2"][i, j] = natural_frequencies(robot, q, k)
            out["held_1"][i, j], out["held_2"][i, j] = held_frequencies(robot, q, k)
    return {"x": np.asarray(x), "z": np.asarray(z), **out}
