"""The result of an identification (:func:`pkmctl.identify.idim.identify`): the estimates, their
standard deviations (step 8 of :mod:`pkmctl.identify.idim`: random HAC part and processing part in
quadrature), the table, the model file, and cross-validation: another trajectory's data filtered
in the same way and the relative RMS of ``Y − W θ̂`` per joint and overall (:func:`prediction_error`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from pkmctl.errors import IdentificationError
from pkmctl.identify.filtering import filter_settings
from pkmctl.identify.observations import check_inputs, prepare_experiment
from pkmctl.identify.regressor import UNITS, parameter_names
from pkmctl.identify.settings import LOW_SPEED, FilterSettings

__all__ = ["CrossValidation", "Identification", "prediction_error"]


def _group(names, values, n: int) -> dict:
    """``{"I_a": [v1, v2], "M_g": v}`` from per-joint names ``I_a1, I_a2`` and scalar ones."""
    out: dict = {}
    for name, value in zip(names, values, strict=True):
        m = re.fullmatch(r"(.*?)(\d+)", name)
        if m and 1 <= int(m.group(2)) <= n:
            out.setdefault(m.group(1), [math.nan] * n)[int(m.group(2)) - 1] = float(value)
        else:
            out[name] = float(value)
    return out


def _toml_float(x: float) -> str:
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return repr(float(f"{x:.9g}"))


def _toml_value(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_toml_float(x) for x in v) + "]"
    return _toml_float(v)


def _percent(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{100 * x:.3g} %" for x in v) + "]"
    return f"{100 * v:.3g} %"


@dataclass(frozen=True)
class CrossValidation:
    """Torque prediction error of a model on one trajectory's (filtered, decimated) data.

    Attributes
    ----------
    relative_rms : ndarray, shape (n,)
        ``rms(Y_j − W_j θ) / rms(Y_j)`` per joint.
    overall : float
        ``‖Y − W θ‖ / ‖Y‖`` over all joints.
    rms : ndarray, shape (n,)
        ``rms(Y_j − W_j θ)`` per joint, N·m.
    rows : int
        Decimated samples per joint.
    t : ndarray, shape (rows,)
        Times of the decimated samples, s from the start of the data.
    measured, predicted : ndarray, shape (rows, n)
        The filtered, decimated torque ``Y`` and the model's ``W θ``, N·m.
    """

    relative_rms: np.ndarray
    overall: float
    rms: np.ndarray
    rows: int
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    measured: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    predicted: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __str__(self) -> str:
        joints = ", ".join(f"{100 * e:.3g} %" for e in self.relative_rms)
        return f"torque prediction error: {joints} per joint, {100 * self.overall:.3g} % overall"


def prediction_error(robot, theta, q_m, tau, Ts: float, *, offsets: bool = False,
                     settings: FilterSettings | None = None, low_speed: float = LOW_SPEED) -> CrossValidation:
    """Cross-validation: how well parameters ``theta`` predict another trajectory's torques.

    Parameters
    ----------
    robot : Robot
        Gives the regressor.
    theta : array_like, shape (c,)
        Parameters in :func:`parameter_names` order (with ``offsets``).
    q_m, tau : array_like, shape (N, n)
        Measured joint positions (rad) and applied torques (N·m) of the validation trajectory.
    Ts : float
        Sampling period, s.
    offsets : bool
        Whether ``theta`` ends with torque offsets.
    settings : FilterSettings, optional
        Filters; by default chosen from this trajectory's bandwidth like :func:`identify` does.
    low_speed : float
        Velocity dead-band of the Coulomb columns, rad/s: below it the friction is predicted as 0,
        as :func:`identify` models it.

    Returns
    -------
    CrossValidation
    """
    theta = np.asarray(theta, dtype=float)
    c = len(parameter_names(robot, offsets))
    if theta.shape != (c,):
        names = ", ".join(parameter_names(robot, offsets))
        raise IdentificationError(f"theta must have {c} entries ({names}), got shape {theta.shape}")
    exp = prepare_experiment(q_m, tau, Ts, robot, offsets, settings, low_speed)
    predicted = exp.Wd @ theta
    err = exp.Yd - predicted
    rms = np.sqrt(np.mean(err**2, axis=0))
    s = exp.settings
    t = (s.edge + s.decimation * np.arange(exp.Yd.shape[0])) * s.Ts
    return CrossValidation(rms / np.sqrt(np.mean(exp.Yd**2, axis=0)),
                           float(np.linalg.norm(err) / np.linalg.norm(exp.Yd)), rms, exp.Yd.shape[0],
                           t, exp.Yd, predicted)


@dataclass(frozen=True, eq=False)
class Identification:
    """Identified parameters, their uncertainty, and how they were obtained.

    Attributes
    ----------
    names : tuple of str
        Parameters (:func:`parameter_names`).
    theta : ndarray, shape (c,)
        Estimates (SI units: kg·m², N·m·s/rad, N·m, N, kg).
    std : ndarray, shape (c,)
        Standard deviations ``σ_θi = √(σ_rand,i² + σ_proc,i²)`` (:mod:`pkmctl.identify.idim`, step 8).
    covariance : ndarray, shape (c, c)
        Covariance of the random part (Newey–West, :func:`pkmctl.identify.hac.hac_covariance`).
    truth : ndarray or None
        True values when known (synthetic data), ``nan`` where unknown.
    settings : FilterSettings
        Filters used.
    sigma_joint : ndarray, shape (n,)
        Residual standard deviation of each joint's decimated equation, N·m.
    rank : int
        Rank of the observation matrix.
    condition : float
        Condition number of the (unweighted) observation matrix.
    condition_normalised : float
        Condition number of the observation matrix with unit-norm columns.
    rows, rows_removed : int
        Equations used, and removed as outliers.
    raw_replaced : int
        Raw torque samples (after the torque alignment, which spreads a logged spike over two samples
        for a fractional delay) replaced by the model's prediction as outliers.
    low_speed_samples : int
        Raw samples (all joints) left out because the joint was almost at rest.
    samples : int
        Samples per joint in the data.
    offsets : bool
        Whether torque offsets were identified.
    robot_kind : str
        The robot's kind.
    source : str
        Description of the data (file, run), written to the model file.
    std_random : ndarray, shape (c,)
        ``σ_rand``: the square roots of the covariance's diagonal.
    std_processing : ndarray, shape (c,)
        ``σ_proc``: RMS change of the estimate over the re-identifications of
        :data:`PROCESSING_VARIANTS` (zeros when they were not run).
    variants : int
        Re-identifications behind ``std_processing`` (a variant the data cannot support is skipped).
    passes : int
        Low-speed and outlier passes made.
    converged : bool
        Whether the passes reached their fixed point (a pass left out the same samples and rows as
        the one before) within the allowed number.
    torque_std : ndarray, shape (c,) or None
        Standard deviation of the torque each parameter explains, ``σ_θi rms(W_i) / rms(Y)``: a
        fraction of the RMS (filtered) torque, which says whether the data determine the parameter
        whatever its value (a friction of 0 is determined if this is small).
    """

    names: tuple[str, ...]
    theta: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    truth: np.ndarray | None
    settings: FilterSettings
    sigma_joint: np.ndarray
    rank: int
    condition: float
    condition_normalised: float
    rows: int
    rows_removed: int
    raw_replaced: int
    low_speed_samples: int
    samples: int
    offsets: bool
    robot_kind: str
    source: str = field(default="")
    std_random: np.ndarray | None = None
    std_processing: np.ndarray | None = None
    variants: int = 0
    passes: int = 0
    converged: bool = True
    torque_std: np.ndarray | None = None

    @property
    def relative_std(self) -> np.ndarray:
        """``σ_θi / |θ̂_i|`` (a fraction)."""
        return self.std / np.abs(self.theta)

    @property
    def relative_error(self) -> np.ndarray | None:
        """``(θ̂_i − θ_i) / |θ_i|`` against the truth (a fraction; ``nan`` where the truth is 0 or
        unknown), or None without a truth."""
        if self.truth is None:
            return None
        scale = np.abs(self.truth)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(scale > 0, (self.theta - self.truth) / np.where(scale > 0, scale, 1.0), math.nan)

    def __getitem__(self, name: str) -> float:
        """The estimate of parameter ``name``."""
        return float(self.theta[self.names.index(name)])

    def table(self) -> str:
        """A Markdown table: parameter, truth, estimate, relative std, relative error."""
        lines = ["| parameter | truth | estimate | rel. std | rel. error |", "|---|---|---|---|---|"]
        err = self.relative_error
        for i, name in enumerate(self.names):
            t = "" if self.truth is None else f"{self.truth[i]:.6g}"
            e = "" if err is None else ("—" if math.isnan(err[i]) else f"{100 * err[i]:+.3f} %")
            lines.append(f"| {name} | {t} | {self.theta[i]:.6g} | {100 * self.relative_std[i]:.3f} % | {e} |")
        return "\n".join(lines)

    def model(self, theta=None) -> dict:
        """The ``[model]`` table: lists per joint (``I_a``, ``f_v``, ``f_c``, ``tau_offset``), scalars.

        Parameters
        ----------
        theta : array_like, optional
            Values to write instead of the estimates (e.g. with a negative friction set to 0).
        """
        return _group(self.names, self.theta if theta is None else theta, len(self.sigma_joint))

    def to_toml(self, path=None, *, theta=None, warnings=()) -> str:
        """An identified-model file: a ``[model]`` section, comments with the stds and the data.

        Parameters
        ----------
        path : str or Path, optional
            Where to write it (UTF-8); the text is returned in every case.
        theta : array_like, optional
            Values to write instead of the estimates (:meth:`model`).
        warnings : sequence of str
            Lines heading the file (e.g. why the model must not be used).

        Returns
        -------
        str
        """
        rel = _group(self.names, self.relative_std, len(self.sigma_joint))
        body = ["", "[model]"]
        for key, value in self.model(theta).items():
            unit = UNITS.get(key, "")
            body.append(f"{key} = {_toml_value(value)}   # {unit + ', ' if unit else ''}"
                        f"relative std {_percent(rel[key])}")
        head = [f"# {w}" for w in warnings] + self._toml_header(rel)
        text = "\n".join(head + body) + "\n"
        if path is not None:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        return text

    def _toml_header(self, rel: dict) -> list[str]:
        s = self.settings
        head = [f"# Identified dynamic model of {self.robot_kind} (IDIM, weighted least squares)",
                f"# data: {self.source or 'unnamed'}; {self.samples} samples per joint at Ts = {s.Ts:g} s "
                f"({self.samples * s.Ts:.4g} s)",
                f"# {s.describe()}",
                f"# {self.rows} equations used, {self.rows_removed} removed as outliers, "
                f"{self.raw_replaced} raw torque samples replaced as outliers, {self.low_speed_samples} "
                f"left out at low speed ({self.passes} passes{'' if self.converged else ', not converged'}); "
                f"rank {self.rank}, cond(W) = {self.condition:.4g}, "
                f"normalised {self.condition_normalised:.4g}",
                "# residual std per joint: " + ", ".join(f"{x:.4g} N·m" for x in self.sigma_joint),
                "# relative standard deviations σ_θ/|θ| (random and processing parts in quadrature, "
                f"{self.variants} re-identifications):"]
        return head + [f"#   {k} = {_percent(v)}" for k, v in rel.items()]

    def cross_validate(self, q_m, tau, Ts: float, robot, settings: FilterSettings | None = None,
                       low_speed: float = LOW_SPEED) -> CrossValidation:
        """Torque prediction error of these estimates on another trajectory (:func:`prediction_error`).

        Parameters
        ----------
        q_m, tau : array_like, shape (N, n)
            Measured joint positions (rad) and applied torques (N·m) of the validation trajectory.
        Ts : float
            Its sampling period, s.
        robot : Robot
            Gives the regressor.
        settings : FilterSettings, optional
            Filters; by default chosen from the validation trajectory's own bandwidth, with the
            torque delay of the identification.
        low_speed : float
            Velocity dead-band of the Coulomb columns, rad/s.

        Returns
        -------
        CrossValidation
        """
        if settings is None:
            q_m, _ = check_inputs(q_m, tau, Ts, robot.n_joints)
            settings = filter_settings(q_m, Ts, torque_delay=self.settings.torque_delay)
        return prediction_error(robot, self.theta, q_m, tau, Ts, offsets=self.offsets, settings=settings,
                                low_speed=low_speed)
