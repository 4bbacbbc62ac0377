"""Whether an identification can serve as a model: physical signs, uncertainty and fit.

An estimate is only as good as the data: a short or slow run, a run the supervisor stopped or a
trajectory that does not excite a parameter gives values that no robot has. Before the estimates
are written as a model (``identified.toml``), they are checked against the physics of the
parameters and against the fit (:func:`plausibility`):

* every estimate and standard deviation is finite;
* an inertia or a mass (``I_a``, ``M_tot``) is positive, and so is the lower end of its 95 %
  interval ``θ − 1.96 σ_θ`` (otherwise the data cannot tell it from zero or a negative value);
* every parameter is determined by the data: the torque it explains is known within
  :data:`TORQUE_SHARE_MAX` of the RMS torque (``1.96 σ_θi rms(W_i) ≤ 0.1 rms(Y)``, whatever the
  value: a friction of 0 that the data pin down passes, a gravity term known within ±500 N does not);
* a friction coefficient or the arms' gravity force (``f_v``, ``f_c``, ``M_g``) is not negative
  beyond its uncertainty (``θ < −1.96 σ_θ``: friction of the wrong sign); a negative estimate
  within it is consistent with zero and written as 0 (the model's keys refuse negative values);
* the identified model predicts the filtered torque of its own data within :data:`FIT_ERROR_MAX`
  (relative RMS over all joints): in simulation the fit is within 0.1 %, on industrial robots the
  IDIM literature reports 2–8 %; a larger error means the model does not describe the data.

A result that fails a check is refused (``pkmctl identify`` exits 2 naming every failure), or
written with the failures in the model file's header and never recommended when forced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pkmctl.identify.regressor import UNITS

__all__ = ["FIT_ERROR_MAX", "NON_NEGATIVE", "POSITIVE", "TORQUE_SHARE_MAX", "Z95", "Plausibility",
           "plausibility"]

POSITIVE = ("I_a", "M_tot")
"""Parameters (by name without the joint number) that are physically positive: inertias, masses."""

NON_NEGATIVE = ("f_v", "f_c", "M_g")
"""Parameters that are physically ≥ 0: viscous and Coulomb friction, the arms' gravity force."""

Z95 = 1.96
"""Half-width of a 95 % interval, standard deviations."""

FIT_ERROR_MAX = 0.10
"""Largest relative RMS error of the model on its own (filtered, decimated) torque."""

TORQUE_SHARE_MAX = 0.10
"""Largest 95 % uncertainty of the torque one parameter explains, as a fraction of the RMS torque."""


@dataclass(frozen=True)
class Plausibility:
    """The checks of one identification.

    Attributes
    ----------
    problems : tuple of str
        Why the model must not be used (empty: usable).
    zeroed : tuple of str
        Parameters estimated negative but consistent with zero, written as 0.
    notes : tuple of str
        One sentence per zeroed parameter, for the user.
    """

    problems: tuple[str, ...] = ()
    zeroed: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def usable(self) -> bool:
        """No check failed."""
        return not self.problems

    def written(self, result) -> np.ndarray:
        """The values to write as the model: ``result.theta`` with the zeroed parameters set to 0.

        Parameters
        ----------
        result : Identification
            The identification checked (its ``names`` and estimate ``theta``, SI units of each parameter).
        """
        return np.where([n in self.zeroed for n in result.names], 0.0, result.theta)


def _base(name: str) -> str:
    return name.rstrip("0123456789") or name


def _value(name: str, theta: float, std: float) -> str:
    unit = UNITS.get(_base(name), "")
    return f"{name} = {theta:.4g} ± {std:.2g} {unit}".rstrip()


def plausibility(result, fit=None) -> Plausibility:
    """Check an identification against the physics of its parameters and its fit (module docstring).

    Parameters
    ----------
    result : Identification
        Estimates and standard deviations.
    fit : CrossValidation, optional
        The model's torque prediction error on its own data.

    Returns
    -------
    Plausibility
    """
    problems, zeroed, notes = [], [], []
    share = result.torque_std if result.torque_std is not None else np.zeros(len(result.names))
    for name, theta, std, part in zip(result.names, result.theta, result.std, share, strict=True):
        base = _base(name)
        if not (math.isfinite(theta) and math.isfinite(std) and math.isfinite(part)):
            problems.append(f"{name} is not finite ({theta!r} ± {std!r})")
        elif Z95 * part > TORQUE_SHARE_MAX:
            problems.append(f"{_value(name, theta, std)} is not determined by these data (the torque it "
                            f"explains is uncertain by ±{100 * Z95 * part:.3g} % of the RMS torque, at most "
                            f"{100 * TORQUE_SHARE_MAX:g} %)")
        elif base in POSITIVE and theta <= 0:
            problems.append(f"{_value(name, theta, std)} is not positive: an inertia or a mass must be")
        elif base in POSITIVE and theta - Z95 * std <= 0:
            problems.append(f"{_value(name, theta, std)} is not determined by these data (its 95 % "
                            f"interval reaches 0)")
        elif base in NON_NEGATIVE and theta < -Z95 * std:
            problems.append(f"{_value(name, theta, std)} is negative beyond its uncertainty (a friction or "
                            f"gravity term of the wrong sign)")
        elif base in NON_NEGATIVE and theta < 0:
            zeroed.append(name)
            notes.append(f"{_value(name, theta, std)} is consistent with 0 and written as 0")
    if fit is not None and not fit.overall <= FIT_ERROR_MAX:
        problems.append(f"the model predicts its own filtered torque within {100 * fit.overall:.3g} % RMS "
                        f"only (at most {100 * FIT_ERROR_MAX:g} %): it does not describe these data")
    return Plausibility(tuple(problems), tuple(zeroed), tuple(notes))
