"""The output-error model: the log's own closed loop simulated with candidate parameter values.

For a log ``j`` with prior scenario ``D_j`` and candidate values ``p``, the model is the scenario
``D_j`` with the parameters set to ``p`` (:func:`pkmctl.calibrate.parameters.apply`) and the
measurement as noisy as the log's but smooth in ``p``: ``sensor.quantize = false`` with the
quantization's ``1/√12`` count added to the encoder noise estimated from the log, drawn with one
fixed seed other than the log's (:func:`noise_settings`). A noise-free model is biased: the
encoder noise that the observer and the controller amplify changes the closed loop's mean response
(measured: the delay came out 11 % and the current loop 27 % off with it); a quantized model
responds to a parameter in steps; and one fixed seed for every candidate (common random numbers)
keeps the residuals smooth in ``p``. The same compiled controller and observer run on the same
reference as on the
robot (DIDIM's closed-loop output error; Gautier, Janot and Vandanjon, IEEE TCST 21(2), 2013).

The residual vector stacks, log after log and signal after signal, ``(y_measured − y_model)/σ`` per
sample and column, with ``σ`` each column's noise level (:mod:`pkmctl.calibrate.noise`). A
candidate whose run fails (invalid, diverged) gets residuals of :data:`FAILED_RESIDUAL` ``(1 + |y|/σ)``
everywhere.

A **replicate** (:meth:`Model.replicate`) is a parametric bootstrap of the whole estimate: every log
simulated at the estimate as it was recorded (quantized, with the encoder noise estimated from it,
drawn from another seed) and fitted by the model with its own noise drawn from another seed too.

Candidates are evaluated in chunks, each chunk one compiled batch (:func:`pkmctl.loop.run_batch`),
mapped over the sweep engine's executors (:func:`pkmctl.sweep.executor`): this process (the batch on
every core through Numba's threads), local processes, or a Dask cluster.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pkmctl.calibrate.parameters import Parameter, apply

__all__ = ["FAILED_RESIDUAL", "MODEL_SETTINGS", "Model", "log_settings", "model_data", "noise_settings"]

MODEL_SETTINGS = (("sensor.quantize", False),)
"""What the model changes besides the parameters (with :func:`noise_settings`): no quantization."""
FAILED_RESIDUAL = 1e3
"""Weighted residual of every sample of a candidate whose run fails."""


def noise_settings(data: dict, noise_counts: float, resolution: float) -> list[tuple[str, object]]:
    """The model's encoder noise: the log's (``noise_counts``, RMS counts) with the quantization's
    ``1/√12`` count added as white noise, drawn with a seed other than the log's.

    Parameters
    ----------
    data : dict
        The log's scenario data.
    noise_counts : float
        The encoders' noise estimated from the log, RMS counts.
    resolution : float
        The log's encoder resolution, rad (0: not quantized).
    """
    quantization = 1.0 / 12.0 if resolution else 0.0
    seed = _seed_after(data, 1)
    return [
        *MODEL_SETTINGS,
        ("sensor.noise_counts", math.sqrt(noise_counts**2 + quantization)),
        ("sensor.seed", seed),
    ]


REPLICA_SEED = 2**20
"""Added to a log's own encoder seed for its replicates (:meth:`Model.replicate`), far from the model's."""


def log_settings(data: dict, noise_counts: float) -> list[tuple[str, object]]:
    """The settings that simulate a log as it was recorded: its scenario's quantization, the encoder
    noise estimated from it, and a seed of the replicates' own (:meth:`Model.replicate`).

    Parameters
    ----------
    data : dict
        The log's scenario data.
    noise_counts : float
        The encoders' noise estimated from the log, RMS counts.
    """
    return [("sensor.noise_counts", float(noise_counts)), ("sensor.seed", _seed_after(data, REPLICA_SEED))]


def _moved(settings: list, offset: int) -> list:
    """Each log's settings with its ``sensor.seed`` moved by ``offset`` (modulo 2³¹).

    Parameters
    ----------
    settings : list of list of (str, object)
        Per log, ``(section.key, value)`` settings.
    offset : int
        Added to the seed.
    """
    return [[(k, (int(v) + offset) % 2**31 if k == "sensor.seed" else v) for k, v in log] for log in settings]


def _seed_after(data: dict, offset: int) -> int:
    """The log's encoder seed moved by ``offset`` (a realisation of the noise other than the log's).

    Parameters
    ----------
    data : dict
        The log's scenario data.
    offset : int
        Added to its ``sensor.seed`` (modulo 2³¹).
    """
    return (int(data.get("sensor", {}).get("seed", 0)) + offset) % 2**31


def model_data(data: dict, params: list[Parameter], values, n_motors: int, *, settings=None) -> dict:
    """The scenario data of the model of one log at ``values``.

    Parameters
    ----------
    data : dict
        The log's prior scenario data.
    params : list of Parameter
        The parameters.
    values : sequence of float
        Their values, in their keys' units.
    n_motors : int
        Motors of the robot.
    settings : list of (str, object), optional
        The model's own settings (:func:`noise_settings`); None: the scenario as it would run.
    """
    from pkmctl.scenario import set_keys

    items = apply(params, values, data, n_motors)
    if settings:
        items += [kv for kv in settings if kv[0] not in dict(items)]
    return set_keys(data, items)[0]


@dataclass
class Model:
    """The weighted residuals of every log at candidate values (picklable: it goes to the workers).

    Parameters
    ----------
    datas : list of dict
        Prior scenario data of each log.
    measured : list of dict
        Each log's fitted signals (``name → (N, columns)``).
    sigmas : list of dict
        Each log's noise levels per signal column.
    params : list of Parameter
        The parameters, in the order of a candidate vector.
    n_motors : int
        Motors of the robot.
    settings : list of list, optional
        Each log's model settings (:func:`noise_settings`).
    recorded : list of list, optional
        Each log's settings as it was recorded (:func:`log_settings`), for :meth:`replicate`.
    """

    datas: list
    measured: list
    sigmas: list
    params: list
    n_motors: int
    settings: list | None = None
    recorded: list | None = None

    @property
    def size(self) -> int:
        """Length of the residual vector."""
        return sum(s.size for m in self.measured for s in m.values())

    def instants(self) -> tuple[np.ndarray, int]:
        """The time instant of each residual (distinct across logs) and their number, for the HAC."""
        lengths = [next(iter(m.values())).shape[0] for m in self.measured]
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        residuals = [sum(s.size for s in m.values()) for m in self.measured]
        return self.samples_in_log() + np.repeat(offsets, residuals), int(sum(lengths))

    def reseeded(self, offset: int) -> Model:
        """The same model with its encoder noise drawn from another seed (each log's ``sensor.seed``
        moved by ``offset``): another realisation of the model's noise.

        Parameters
        ----------
        offset : int
            Added to each log's model seed.
        """
        return dataclasses.replace(self, settings=_moved(self.settings, offset) if self.settings else None)

    def replicate(self, values, offset: int) -> Model | None:
        """A parametric bootstrap replicate at ``values``: every log simulated there as it was
        recorded (:func:`log_settings`, the seed moved by ``offset``), fitted by this model with its
        own noise :meth:`reseeded` by ``offset``.

        Parameters
        ----------
        values : sequence of float
            The estimate, one value per parameter in its key's units.
        offset : int
            Added to the seeds of the logs' and the model's noise (1, 2, …: one replicate each).

        Returns
        -------
        Model or None
            None when a log's replicate does not validate or does not run to its log's length (or the
            logs' settings are not known). A log without an encoder resolution has no noise estimate:
            its replicates carry no encoder noise, as its model does not, and the sandwich and the
            jackknife then rule its intervals.
        """
        from pkmctl.errors import PkmctlError
        from pkmctl.loop import run_batch
        from pkmctl.scenario import scenario_from_dict

        if not self.recorded:
            return None
        moved = _moved(self.recorded, offset)
        try:
            scenarios = [scenario_from_dict(model_data(d, self.params, values, self.n_motors, settings=s))
                         for d, s in zip(self.datas, moved, strict=True)]
        except PkmctlError:
            return None
        runs = run_batch(scenarios)
        measured = []
        for run, logged in zip(runs, self.measured, strict=True):
            if isinstance(run, Exception):
                return None
            signals = {}
            for name, y in logged.items():
                sim = np.asarray(run.signals[name], dtype=float)
                sim = sim[:, None] if sim.ndim == 1 else sim
                if sim.shape[0] < y.shape[0] or sim.shape[1] != y.shape[1]:
                    return None
                signals[name] = sim[: y.shape[0]]
            measured.append(signals)
        return dataclasses.replace(self.reseeded(offset), measured=measured)

    def samples_in_log(self) -> np.ndarray:
        """Each residual's sample within its own log (from 0 in every log): the horizons of
        :func:`pkmctl.calibrate.fit.continued`."""
        return np.concatenate([np.repeat(np.arange(s.shape[0]), s.shape[1])
                               for m in self.measured for s in m.values()])

    def runs(self, values_list) -> list[list]:
        """The model's runs (or the errors that stopped them) per candidate, per log, as one batch.

        Parameters
        ----------
        values_list : list of list of float
            The candidates: one value per parameter, in the keys' units.
        """
        from pkmctl.errors import PkmctlError
        from pkmctl.loop import run_batch
        from pkmctl.scenario import scenario_from_dict

        scenarios, slots = [], []
        for values in values_list:
            row = []
            for j, data in enumerate(self.datas):
                try:
                    settings = self.settings[j] if self.settings else None
                    scenarios.append(
                        scenario_from_dict(
                            model_data(data, self.params, values, self.n_motors, settings=settings)
                        )
                    )
                    row.append(len(scenarios) - 1)
                except PkmctlError as err:
                    row.append(err)
            slots.append(row)
        results = run_batch(scenarios) if scenarios else []
        return [[results[s] if isinstance(s, int) else s for s in row] for row in slots]

    def residuals_of(self, runs: list) -> np.ndarray:
        """The weighted residual vector of one candidate's runs (one per log).

        Parameters
        ----------
        runs : list
            One candidate's runs, one per log (a run, or the error that stopped it).
        """
        parts = []
        for run, measured, sigma in zip(runs, self.measured, self.sigmas, strict=True):
            for name, y in measured.items():
                sim = None if isinstance(run, Exception) else run.signals.get(name)
                parts.append(_weighted(y, sim, sigma[name]).ravel())
        return np.concatenate(parts)

    def __call__(self, chunk) -> list[np.ndarray]:
        """The residual vectors of a chunk of candidate vectors (values in the keys' units)."""
        return [self.residuals_of(runs) for runs in self.runs(chunk)]


def _weighted(y: np.ndarray, sim, sigma: np.ndarray) -> np.ndarray:
    """``(y − sim)/σ`` over the log's samples; where the model has no sample, :data:`FAILED_RESIDUAL`
    times ``1 + |y|/σ`` (worse than any model that runs)."""
    out = FAILED_RESIDUAL * (1.0 + np.abs(y) / sigma)
    if sim is None:
        return out
    sim = np.asarray(sim, dtype=float)
    sim = sim[:, None] if sim.ndim == 1 else sim
    k = min(sim.shape[0], y.shape[0])
    if sim.shape[1] != y.shape[1]:
        return out
    out[:k] = (y[:k] - sim[:k]) / sigma
    return out
