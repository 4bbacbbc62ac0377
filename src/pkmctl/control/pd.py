"""Proportional–derivative control, the paper's (3)–(4): ``τ = K_p e + K_d ė``.

``e = q_d − q_m`` uses the measured joints and ``ė = q̇_d − q̇̂`` the observer's velocity estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pkmctl.kernels import CONTROLLER_STEP, Component


@dataclass(frozen=True)
class PD:
    """PD gains (Table 3).

    Parameters
    ----------
    K_p : float
        Proportional gain, N·m/rad at the side named by ``gains_at``.
    K_d : float
        Derivative gain, N·m·s/rad at the side named by ``gains_at``.
    gains_at : str
        ``"motor"``: the printed gains act on the motor side of the gearbox, so the joint-side gains
        are multiplied by the gear ratio; ``"joint"``: they are joint-side as printed.
    """

    K_p: float = field(default=94.5, metadata={"min": 0.0})
    K_d: float = field(default=2.1, metadata={"min": 0.0})
    gains_at: str = field(default="motor", metadata={"choices": ("motor", "joint")})

    kind = "pd"

    def build(self, robot, Ts: float, gear_ratio: float) -> Component:
        """The compiled controller for ``robot`` sampled at ``Ts`` s."""
        k = gear_ratio if self.gains_at == "motor" else 1.0
        return Component("pd", pd_step, np.array([k * self.K_p, k * self.K_d]), np.zeros(0))


@njit(CONTROLLER_STEP, cache=True)
def pd_step(cp, state, q_m, vhat, ref, tau):
    """``τ = K_p (q_d − q_m) + K_d (q̇_d − q̇̂)``."""
    n = q_m.shape[0]
    for i in range(n):
        tau[i] = cp[0] * (ref[i] - q_m[i]) + cp[1] * (ref[n + i] - vhat[i])
