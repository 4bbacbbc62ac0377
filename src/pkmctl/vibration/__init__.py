"""Active vibration control (the paper's sections 7.2 and 7.3): the ``[vibration]`` section's kinds.

A kind is a frozen parameter object whose ``build(prepared)`` returns the compiled vibration-control
stage (a :class:`~pkmctl.kernels.Component` whose step has the ``VIBRATION_STEP`` signature of
:mod:`pkmctl.kernels`), run after the controller in every period (:func:`pkmctl.period.
control_period_aux`). ``kind = "none"`` (the default) adds nothing to the loop: the paper's runs.
``"loop_shaping"``: piezo damping by H∞ loop shaping on an identified model (section 7.2,
:mod:`pkmctl.vibration.piezo_damping`);
``"end_point"``: the DM plus feedback of the end-point velocity estimated from the encoders and the
accelerometer (section 7.3, :mod:`pkmctl.vibration.end_point`);
``"composite"``: computed torque plus LQ feedback of the rigid and elastic coordinates, estimated by a
Kalman filter of the flexible robot from the encoders and the accelerometer (section 7.3,
:mod:`pkmctl.vibration.composite`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.kernels import VIBRATION_STEP, Component
from pkmctl.schema import validate


@kernel(VIBRATION_STEP)
def no_vibration_step(rp, vp, state, q_m, vhat, y_aux, ref, tau_prev, tau, u_aux):
    """The stage of ``kind = "none"``: the auxiliary commands stay at zero, the torque untouched.

    Parameters
    ----------
    rp : ndarray
        Unused.
    vp : ndarray
        The stage's parameters: empty.
    state : ndarray
        The stage's state, updated in place: empty.
    q_m : ndarray
        Unused.
    vhat : ndarray
        Unused.
    y_aux : ndarray
        Unused.
    ref : ndarray
        Unused.
    tau_prev : ndarray
        Unused.
    tau : ndarray
        The controller's joint torque (N·m), left untouched.
    u_aux : ndarray
        Output: the auxiliary commands (V), set to zero.
    """
    for j in range(u_aux.shape[0]):
        u_aux[j] = 0.0


NO_VIBRATION = Component("none", no_vibration_step, np.zeros(0), np.zeros(0))
"""The stage of ``kind = "none"`` (the loop does not even call it: ``aux[STAGE] = 0``)."""


@dataclass(frozen=True)
class NoVibrationControl:
    """No active vibration control (the paper's runs)."""

    kind = "none"
    section = "vibration"

    def __post_init__(self) -> None:
        validate(self)

    def build(self, prepared) -> Component:
        """The no-op stage.

        Parameters
        ----------
        prepared : PreparedRun
            The run (unused: the stage is the same for every run).
        """
        return NO_VIBRATION


from pkmctl.vibration.composite import CompositeControl  # noqa: E402 (after the no-op)
from pkmctl.vibration.end_point import EndPointFeedback  # noqa: E402
from pkmctl.vibration.piezo_damping import LoopShapingDamping  # noqa: E402

VIBRATION = {c.kind: c for c in (NoVibrationControl, LoopShapingDamping, EndPointFeedback, CompositeControl)}
"""Vibration controllers by ``[vibration] kind``."""

__all__ = ["NO_VIBRATION", "VIBRATION", "CompositeControl", "EndPointFeedback", "LoopShapingDamping",
           "NoVibrationControl",
           "no_vibration_step"]
