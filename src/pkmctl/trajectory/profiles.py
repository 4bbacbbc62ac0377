"""Rest-to-rest motion profiles on normalised time (the paper's section 6, Figure 10).

A profile is a smooth map ``s: [0, 1] → [0, 1]`` with ``s(0) = 0``, ``s(1) = 1`` and zero velocity
and acceleration at both ends. Along a segment of stroke ``S`` travelled in ``T`` seconds the
Cartesian acceleration is ``S·s''(t/T)/T²``, so its peak is ``S·c/T²`` with ``c = max |s''|``
(:attr:`Profile.peak_acceleration`). For the quintic ``c = 10/√3 ≈ 5.7735``, hence the reference's
``S = a_max T²/5.7735``.

* ``quintic``: minimum-jerk polynomial ``10τ³ − 15τ⁴ + 6τ⁵``;
* ``septic``: ``35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷``, also zero jerk at both ends;
* ``cycloidal``: ``τ − sin(2πτ)/(2π)``, zero acceleration at the ends, finite jerk.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial

from pkmctl.errors import ScenarioError

__all__ = ["PROFILES", "Profile"]


@dataclass(frozen=True)
class Profile:
    """A rest-to-rest normalised profile and its derivatives.

    Parameters
    ----------
    name : str
        Profile name, as used in scenario files.
    """

    name: str

    def __post_init__(self) -> None:
        if self.name not in PROFILES:
            known = ", ".join(sorted(PROFILES))
            raise ScenarioError(f"unknown profile {self.name!r} (known: {known})")

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s, s', s''`` at normalised times ``tau`` (clipped to [0, 1]).

        Parameters
        ----------
        tau : array_like
            Normalised times, 0 at the start and 1 at the end of the motion.
        """
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
        if self.name == "cycloidal":
            w = 2 * math.pi
            return (tau - np.sin(w * tau) / w, 1 - np.cos(w * tau), w * np.sin(w * tau))
        poly, d1, d2 = _DERIVS[self.name]
        return poly(tau), d1(tau), d2(tau)

    @property
    def peak_acceleration(self) -> float:
        """``c = max |s''(τ)|`` over [0, 1], found exactly from the roots of ``s'''``."""
        return _peak_acceleration(self.name)


_POLYS = {
    "quintic": Polynomial([0, 0, 0, 10, -15, 6]),
    "septic": Polynomial([0, 0, 0, 0, 35, -84, 70, -20]),
}
_DERIVS = {name: (p, p.deriv(1), p.deriv(2)) for name, p in _POLYS.items()}
PROFILES = (*_POLYS, "cycloidal")


@functools.cache
def _peak_acceleration(name: str) -> float:
    if name == "cycloidal":
        return 2 * math.pi
    poly = _POLYS[name]
    acc, jerk = poly.deriv(2), poly.deriv(3)
    cands = [0.0, 1.0] + [r.real for r in jerk.roots() if abs(r.imag) < 1e-12 and 0 <= r.real <= 1]
    return float(max(abs(acc(c)) for c in cands))
