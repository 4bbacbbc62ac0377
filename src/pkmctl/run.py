"""The result of one simulation or robot experiment: named signals at the sampling rate, metadata, metrics.

Signals (time along the first axis, SI units: s, m, rad, N·m):

``t``; reference ``X_d, Xdot_d, Xddot_d, q_d, qdot_d, qddot_d``; plant ``q, qdot`` (true joints)
and ``x`` (full plant state); sensor ``q_m`` (quantized); observer ``qdot_hat``; actuator
``tau_cmd`` (controller output) and ``tau`` (saturated, applied); ``controller_state`` (e.g. θ̂),
``observer_state``; ``supervisor_mode`` (0 run, 1 stopping, 2 stopped); task space
``X_measured, X_true`` (DGM of ``q_m`` and ``q``) and the errors ``e_X_measured = X_d − X_measured``,
``e_X_true = X_d − X_true``. A robot's log (``pkmctl rt``) has no ground truth (no ``x, q, qdot,
X_true, e_X_true``) and adds the timing ``timing_lateness_s, timing_compute_s, timing_io_s``.

Named, unit-carrying exports (one naming rule, :meth:`Run.channels`): :meth:`Run.to_pandas` (wide,
indexed by time, columns ``signal.component`` such as ``X_d.x``, ``q_m.q1``, ``tau.q2``,
``observer_state.qdot_hat1``, units in ``attrs["units"]``) and :meth:`Run.to_dataframe` (the same
columns with the time as the first column ``t``, one row per sample). :meth:`Run.plot` draws the tracking
errors, torques and velocity-estimation error; :meth:`Run.animate` the robot moving
(:mod:`pkmctl.animate`). See ``docs/runs.md``.

A Run is assembled here from a prepared run's raw logs (:func:`assemble_run`), whether the compiled
loop simulated them or a robot session recorded them, so the runtime builds its Run without the
simulation loop: the task-space signals are the compiled DGM of the logged joints
(:func:`task_positions`), the metadata every Run carries is :func:`run_meta`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.columns import (  # noqa: F401 - the naming rule, named here for the Run's users
    AXIS_SIGNALS,
    JOINT_SIGNALS,
    SCALAR_UNITS,
    STATE_SIGNALS,
    VELOCITY_ERROR,
    Channel,
    channels,
    joint_names,
    state_unit,
    task_axes,
)
from pkmctl.compiler import kernel
from pkmctl.metrics import run_metrics
from pkmctl.output import finite_json

__all__ = [
    "FLAGGED_SIGNALS", "Run", "assemble_run", "finite_signals", "measured_positions", "run_meta",
    "stop_reason", "supervisor_outcome", "task_positions"
]


@dataclass
class Run:
    """Signals and metadata of one closed-loop simulation or robot experiment.

    Parameters
    ----------
    signals : dict of str to ndarray
        See the module docstring.
    meta : dict
        JSON-ready description: scenario, component names, gain reading, requested and measured peak
        acceleration, stop windows.
    """

    signals: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def stop_windows(self) -> np.ndarray:
        """Stop-point windows, s, shape (M, 2)."""
        return np.asarray(self.meta["stop_windows"], dtype=float)

    @property
    def axes(self) -> tuple[str, ...]:
        """Names of the task axes (``("x", "z")`` for Par2, ``("x", "y", "z")`` for a Delta)."""
        return task_axes(self.signals, self.meta)

    @property
    def joints(self) -> tuple[str, ...]:
        """Names of the actuated joints, ``("q1", …, "qn")``."""
        return joint_names(self.signals)

    @property
    def has_truth(self) -> bool:
        """Whether the run has the true plant state (a simulation; not a real robot's log)."""
        return "e_X_true" in self.signals

    def metrics(self) -> dict:
        """The paper's metrics of this run (:func:`pkmctl.metrics.run_metrics`), plus run facts."""
        dwells = self.meta.get("dwell_windows")
        tau_max = self.meta.get("tau_max")
        m = run_metrics(self.signals, self.stop_windows, None if dwells is None else np.asarray(dwells),
                        None if tau_max is None else np.asarray(tau_max),
                        flexible=str(self.meta.get("plant", "")).startswith(("flexible", "bending")),
                        axes=self.axes)
        m["peak_g_requested"] = self.meta["peak_g_requested"]
        m["peak_g_reference"] = self.meta["peak_g_sampled"]
        m["gains_at"] = self.meta.get("gains_at")
        m["supervisor"] = supervisor_outcome(self.meta.get("safety"))
        if isinstance(self.meta.get("timing"), dict):  # a robot's run: how well it kept time
            m["timing"] = self.meta["timing"]
        return m

    # -- named tables -------------------------------------------------------------------------
    def channels(self, signals=None) -> list[Channel]:
        """Every scalar channel of the run, in signal order (:func:`pkmctl.columns.channels`).

        Parameters
        ----------
        signals : iterable of str, optional
            Signal names to include (default: every signal but ``t``, which is the time index).

        Returns
        -------
        list of Channel
        """
        return channels(self.signals, self.meta, signals)

    def to_pandas(self, signals=None):
        """The signals as a wide pandas DataFrame indexed by time, one named column per channel.

        Parameters
        ----------
        signals : iterable of str, optional
            Signal names to include (default: all).

        Returns
        -------
        pandas.DataFrame
            Index ``t`` (s); flat columns ``signal.component`` (:meth:`channels`), e.g. ``X_d.x``,
            ``e_X_measured.z``, ``q_m.q1``, ``tau.q2``, ``observer_state.qdot_hat1``; float64
            values in SI units. ``attrs["units"]`` maps every column (and ``"t"``) to its unit;
            ``attrs`` also holds ``name``, ``robot``, ``axes``, ``joints`` and ``source``
            (``"simulation"`` or ``"robot"``). The frame owns its data: changing it never changes
            the run. ``df.columns.str.split(".", n=1, expand=True)`` gives a two-level column
            index (signal, component).
        """
        import pandas as pd

        chans = self.channels(signals)
        t = np.array(self.signals["t"], dtype=float)
        block = np.empty((t.size, len(chans)))
        for j, c in enumerate(chans):
            value = self.signals[c.signal]
            block[:, j] = value if c.index is None else value[:, c.index]
        df = pd.DataFrame(block, index=pd.Index(t, name="t"), columns=[c.column for c in chans], copy=False)
        df.attrs = {"units": {"t": "s", **{c.column: c.unit for c in chans}},
                    "name": self.meta.get("name"), "robot": self.meta.get("robot"),
                    "axes": list(self.axes), "joints": list(self.joints),
                    "source": self.meta.get("source", "simulation")}
        return df

    def to_dataframe(self, signals=None):
        """The signals as a flat table: one row per sample, time as the column ``t``.

        The same columns, names and units as :meth:`to_pandas` (one naming rule,
        :meth:`channels`), with the time moved from the index into the first column and a plain
        ``0 … N−1`` row index: the form for writing CSV or Parquet, for joining on ``t``, or for
        stacking runs (``pandas.concat(..., keys=names)``).

        Parameters
        ----------
        signals : iterable of str, optional
            Signal names to include (default: all).

        Returns
        -------
        pandas.DataFrame
            Columns ``t`` (s), then ``signal.component`` (e.g. ``q_m.q1``, ``e_X_measured.z``),
            float64 in SI units; ``attrs`` as :meth:`to_pandas`'s (``attrs["units"]`` names every
            column's unit). Its own copy of the data.
        """
        wide = self.to_pandas(signals)
        flat = wide.reset_index()
        flat.attrs = dict(wide.attrs)
        return flat

    # -- figures --------------------------------------------------------------------------------
    def plot(self, path: str | Path | None = None, *, dpi: int = 130):
        """Tracking errors (mm), torques (N·m) and, with ground truth, the velocity-estimation error.

        Parameters
        ----------
        path : str or Path, optional
            Also save the figure there (``.png``, ``.svg`` or ``.pdf``), atomically.
        dpi : int
            Resolution of a saved raster figure, dots per inch.

        Returns
        -------
        matplotlib.figure.Figure
            Not attached to pyplot (pkmctl never changes the matplotlib backend): display it in a
            notebook by evaluating it, or save it with ``fig.savefig``.
        """
        from pkmctl.plotting import subplots

        rows = 3 if "qdot" in self.signals and "qdot_hat" in self.signals else 2
        fig, axes = subplots(rows, 1, figsize=(8, 2.6 * rows + 0.6), sharex=True)
        self._plot_errors(axes[0])
        self._plot_torques(axes[1])
        if rows == 3:
            self._plot_velocity_error(axes[2])
        axes[-1].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.suptitle(self._title())
        fig.tight_layout()
        if path is not None:
            _save_figure(fig, Path(path), dpi)
        return fig

    def _title(self) -> str:
        parts = [self.meta.get("name", "run"), self.meta.get("robot"), self.meta.get("controller"),
                 self.meta.get("observer"), "robot log" if self.meta.get("source") == "robot" else None]
        return ", ".join(str(p) for p in parts if p)

    def _plot_errors(self, ax) -> None:
        t = self.signals["t"]
        for i, axis in enumerate(self.axes):
            if self.has_truth:  # underneath, wide and pale: the two are often within a line width
                ax.plot(t, 1e3 * self.signals["e_X_true"][:, i], color=f"C{i}", lw=4, alpha=0.3,
                        label=f"{axis}: from the true joints")
            ax.plot(t, 1e3 * self.signals["e_X_measured"][:, i], color=f"C{i}", lw=1.2,
                    label=f"{axis}: from the measured joints")
        ax.set(ylabel="X_d − X [mm]", title="Tracking error per task axis")

    def _plot_torques(self, ax) -> None:
        t = self.signals["t"]
        for j, joint in enumerate(self.joints):
            ax.plot(t, self.signals["tau"][:, j], color=f"C{j}", label=f"τ on {joint} (applied)")
        tau_max = self.meta.get("tau_max")
        if tau_max is not None:
            limit = float(np.max(tau_max))
            for sign in (1, -1):
                ax.axhline(sign * limit, color="r", ls="--", lw=1,
                           label=f"±τ_max = {limit:g} N·m" if sign > 0 else None)
        ax.set(ylabel="τ [N·m]", title="Joint torques")

    def _plot_velocity_error(self, ax) -> None:
        t, err = self.signals["t"], self.signals["qdot_hat"] - self.signals["qdot"]
        for j, joint in enumerate(self.joints):
            ax.plot(t, err[:, j], color=f"C{j}", label=f"{joint}: {VELOCITY_ERROR}")
        ax.set(ylabel=f"{VELOCITY_ERROR} [rad/s]", title="Velocity-estimation error (observer − true)")

    def animate(self, path: str | Path, **options) -> Path:
        """Draw the robot moving through this run into ``path`` (``.gif``, or ``.mp4`` with ffmpeg).

        Parameters
        ----------
        path : str or Path
            The animation file, written atomically.
        **options
            ``magnify``, ``fps``, ``every``, ``duration``, ``slowdown``, ``start``, ``end``, ``dpi``,
            ``view``, ``progress``: see :func:`pkmctl.animate.animate`.

        Returns
        -------
        Path
            The file written.
        """
        from pkmctl.animate import animate

        return animate(self, path, **options)

    # -- files ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write signals and metadata to ``path`` (``.npz``), atomically; returns the path.

        Parameters
        ----------
        path : str or Path
            The file; its suffix, if any, is replaced by ``.npz`` (``path.with_suffix``).

        Raises
        ------
        OutputError
            If a signal has non-finite values (nothing is written).
        """
        path = Path(path).with_suffix(".npz")
        tmp = path.with_name(path.name + ".part")
        try:
            with open(tmp, "wb") as fh:
                self.write_npz(fh)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    def write_npz(self, fh) -> None:
        """Write signals and metadata as a compressed ``.npz`` into the binary file object ``fh``.

        Parameters
        ----------
        fh : binary file object
            Open for writing (a file, or ``io.BytesIO``); the metadata go in as ``__meta__`` (JSON).

        Raises
        ------
        OutputError
            If a signal has non-finite values (nothing is written).
        """
        self.check_finite()
        np.savez_compressed(fh, __meta__=np.array(self.meta_json()), **self.signals)

    def check_finite(self) -> None:
        """Refuse to save a run with a non-finite signal (no file ever holds a NaN).

        Raises
        ------
        OutputError
            Naming the signal.
        """
        from pkmctl.errors import OutputError

        for name, value in self.signals.items():
            if not np.all(np.isfinite(value)):
                raise OutputError(f"signal {name} has non-finite values; not saved")

    def meta_json(self) -> str:
        """The metadata as the JSON text a saved run holds (non-finite numbers as null)."""
        return json.dumps(finite_json(self.meta), allow_nan=False)

    @classmethod
    def load(cls, path: str | Path, *, experiment: bool = False, signals: tuple[str, ...] = (),
             purpose: str = "to use here", scenario: bool = False) -> Run:
        """Read a run written by :meth:`save` (``.npz``) or saved as ``.mcap``, validated where it enters
        (:func:`pkmctl.telemetry.runfile.checked_run`).

        Parameters
        ----------
        path : str or Path
            An ``.npz`` or ``.mcap`` run file.
        experiment : bool
            Also check what an experiment's metrics, report and animation read.
        signals : tuple of str
            Signals that must be there besides (e.g. ``q_m``, ``tau`` to identify from).
        purpose : str
            What the file is for, in the message when one of ``signals`` is missing.
        scenario : bool
            Also check that its metadata hold a valid scenario.

        Raises
        ------
        RunFileError
            Naming the file and the problem.
        """
        from pkmctl.telemetry.runfile import checked_run

        data, meta = checked_run(path, experiment=experiment, signals=signals, purpose=purpose,
                                 scenario=scenario)
        return cls(data, meta)


def _save_figure(fig, path: Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` in the format its suffix names, through a temporary file beside it."""
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg", "pdf"):
        raise ValueError(f"cannot save a figure as {path.name!r}: use .png, .svg or .pdf")
    tmp = path.with_name(f".{path.name}.part")
    try:
        fig.savefig(tmp, dpi=dpi, format=fmt)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def supervisor_outcome(safety: dict | None) -> dict:
    """What the safety supervisor did in a run, from its ``safety`` metadata.

    Parameters
    ----------
    safety : dict or None
        ``{"mode": "monitor" | "act" | "off", "trip": trip report or None}``
        (:func:`pkmctl.supervisor.trip_report`).

    Returns
    -------
    dict
        ``mode``; ``tripped`` (bool); ``acted`` (the run was stopped by it); ``reason``, ``t`` (s),
        ``period``, ``category`` of the first trip (None without one); ``text``: one phrase.
    """
    mode = (safety or {}).get("mode", "off")
    trip = (safety or {}).get("trip")
    if not trip:
        return {"mode": mode, "tripped": False, "acted": False, "reason": None, "t": None, "period": None,
                "category": None, "text": "no trip" if mode != "off" else "not checked"}
    acted = mode == "act"
    what = f"{trip['reason']} at t = {trip['t']:.4f} s"
    off = trip.get("torque_off")
    if acted:
        text = f"stopped by {what}" + (f", then torque off ({off['reason']})" if off else "")
    else:
        text = f"would have tripped: {what}"
    return {"mode": mode, "tripped": True, "acted": acted, "reason": trip["reason"], "t": trip["t"],
            "period": trip["period"], "category": trip.get("category"), "text": text}


def stop_reason(meta: dict) -> str:
    """Why a saved run ended before its trajectory, in words; empty if it did not. Its data then end in
    a stop, which neither a model of the dynamics (``identify``) nor a simulation of the same run
    (``calibrate``) can be fitted to.

    Parameters
    ----------
    meta : dict
        The run's metadata: its ``safety`` (:func:`supervisor_outcome`) and, for a robot session, its
        ``outcome``.
    """
    safety = meta.get("safety")
    trip = safety.get("trip") if isinstance(safety, dict) else None
    if isinstance(safety, dict) and safety.get("mode") == "act" and isinstance(trip, dict):
        when = trip.get("t")
        at = f" at t = {when:g} s" if isinstance(when, int | float) else ""
        return f"the supervisor stopped this run{at} ({trip.get('text') or trip.get('reason') or 'a trip'})"
    outcome = meta.get("outcome")
    if isinstance(outcome, str) and outcome != "completed":
        return f"this robot session did not complete (outcome {outcome!r})"
    return ""


FLAGGED_SIGNALS = ("q_m", "qdot_hat", "tau_cmd", "tau", "observer_state", "controller_state")
"""The signals whose non-finite values a run keeps as 0 with a flag (bit ``i`` of ``nonfinite`` for the
``i``-th of these)."""


def finite_signals(signals: dict) -> dict:
    """``signals`` with every non-finite value of :data:`FLAGGED_SIGNALS` set to 0 and a ``nonfinite``
    signal flagging, per row, which had one: a run keeps what happened (a controller's NaN torque)
    without a NaN in its file. Unchanged (no ``nonfinite``) when every value is finite.

    Parameters
    ----------
    signals : dict of ndarray
        A run's signals (rows first).
    """
    present = [name for name in FLAGGED_SIGNALS if name in signals]
    if all(np.isfinite(np.sum(signals[name])) for name in present):  # one sum per signal: NaN propagates
        return signals
    rows = next(iter(signals.values())).shape[0]
    flags = np.zeros(rows, dtype=np.int64)
    out = dict(signals)
    for bit, name in enumerate(FLAGGED_SIGNALS):
        if name not in signals:
            continue
        a = np.asarray(signals[name], dtype=float)
        bad = ~np.isfinite(a)
        if bad.any():
            flags |= np.where(bad.reshape(rows, -1).any(axis=1), 1 << bit, 0)
            out[name] = np.where(bad, 0.0, a)
    out["nonfinite"] = flags.astype(float)
    return out


# --------------------------------------------------------------------------------------------
# A Run from a prepared run's logs, simulated or from a robot
# --------------------------------------------------------------------------------------------


def _task_positions(robot, q: np.ndarray) -> np.ndarray:
    from pkmctl.errors import KinematicsError
    from pkmctl.robots import model

    X = np.empty((q.shape[0], len(robot.axes)))
    status = model.dgm_batch(robot.packed(), q, X)
    bad = np.flatnonzero(status)
    if bad.size:
        raise KinematicsError(f"configuration q = {tuple(np.round(q[bad[0]], 6))} rad "
                              f"{robot.status_text(status[bad[0]])}", index=int(bad[0]))
    return X


def run_meta(prepared, ref=None) -> dict:
    """The JSON-ready description every Run of ``prepared`` carries, simulated or from a robot.

    Parameters
    ----------
    prepared : PreparedRun
        The run's scenario, robot, components and limits (:func:`pkmctl.loop.prepare`).
    ref : Reference, optional
        The reference of the samples the Run holds (default: the prepared run's whole reference).
    """
    scenario, robot = prepared.scenario, prepared.robot
    ref = prepared.reference if ref is None else ref
    ctrl, obs = scenario.controller, scenario.observer
    return {
        "scenario": scenario.to_dict(), "name": scenario.name, "robot": robot.kind,
        "controller": prepared.controller.name, "observer": prepared.observer.name,
        "controller_state_names": list(prepared.controller.state_names),
        "observer_state_names": list(prepared.observer.state_names),
        "plant_state_names": list(prepared.plant.state_names),
        "vibration": prepared.vibration.name, "vibration_state_names": list(prepared.vibration.state_names),
        "gains_at": getattr(ctrl, "gains_at", None), "oracle_velocity": bool(obs.oracle),
        "peak_g_requested": ref.peak_g_requested, "peak_g_sampled": ref.peak_g_sampled,
        "peak_g_analytic": ref.peak_g_analytic, "max_condition": ref.max_condition,
        "stop_windows": ref.stop_windows.tolist(), "encoder_resolution_rad": prepared.delta,
        "dwell_windows": ref.dwell_windows.tolist(),
        "plant": prepared.plant.name, "tau_max": prepared.tau_max.tolist(), "axes": list(robot.axes),
        "Ts": scenario.simulation.Ts, "substeps": scenario.plant.substeps,
        "cycle_time": ref.cycle_time,
    }


def task_positions(robot, q: np.ndarray) -> np.ndarray:
    """DGM of every row of ``q`` (N, n), m; KinematicsError naming the first singular row.

    Parameters
    ----------
    robot : Robot
        The robot whose compiled DGM is used.
    q : ndarray, shape (N, n)
        Joint angles, rad.
    """
    return _task_positions(robot, q)


def measured_positions(prepared, logs: dict) -> np.ndarray:
    """``DGM(q_m)`` of every period, m: the loop's log of the supervisor's own evaluation when it
    checked every period of the run and never tripped (then every configuration was regular), else
    computed again from the logged joints (raising KinematicsError at the first singular one).
    Either way the same compiled DGM on the same angles: the same numbers.

    Parameters
    ----------
    prepared : PreparedRun
        The run (its robot and supervisor parameters).
    logs : dict of str to ndarray
        Its raw logs: ``q_m`` (rad), and ``X_measured`` (m) and ``supervisor_state`` when the loop wrote them.
    """
    from pkmctl.supervisor import RUN, SupervisorPacked, SupervisorState

    sp, sst = prepared.supervisor[0], logs.get("supervisor_state")
    if ("X_measured" in logs and sst is not None and sp[SupervisorPacked.ENABLED] > 0.0
            and sst[SupervisorState.MODE] == RUN and sst[SupervisorState.TRIPS_SEEN] == 0.0):
        return logs["X_measured"]
    return _task_positions(prepared.robot, logs["q_m"])


@kernel
def _column_block(a, lo, hi):
    """Columns ``lo:hi`` of the 2-D ``a`` as a new C-contiguous array (numpy's strided copy of a few
    columns costs five times as much)."""
    out = np.empty((a.shape[0], hi - lo))
    for k in range(a.shape[0]):
        for j in range(lo, hi):
            out[k, j - lo] = a[k, j]
    return out


def assemble_run(prepared, logs: dict[str, np.ndarray]):
    """Turn raw logs into a :class:`~pkmctl.run.Run` with task-space signals and metadata.

    Parameters
    ----------
    prepared : PreparedRun
        The run the logs are of (:func:`pkmctl.loop.prepare`).
    logs : dict of str to ndarray
        Its raw logs (:meth:`pkmctl.loop.PreparedRun.logs`, with ``periods`` and ``supervisor_state``
        as :func:`pkmctl.loop.run_compiled` adds them); cut to the ``periods`` that ran.
    """
    from pkmctl.supervisor import trip_report
    from pkmctl.vibration.stage import aux_signals

    scenario, robot, ref = prepared.scenario, prepared.robot, prepared.reference.head(logs["periods"])
    logs = {k: v[:logs["periods"]] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == prepared.periods
            else v for k, v in logs.items()}
    n = robot.n_joints
    x = logs["x"]
    q, qdot = _column_block(x, 0, n), _column_block(x, n, 2 * n)
    X_measured = measured_positions(prepared, logs)
    X_true = _task_positions(robot, q)
    signals = {
        "t": ref.t, "X_d": ref.X, "Xdot_d": ref.Xd, "Xddot_d": ref.Xdd,
        "q_d": ref.q, "qdot_d": ref.qd, "qddot_d": ref.qdd,
        "x": x, "q": q, "qdot": qdot, "q_m": logs["q_m"], "qdot_hat": logs["qdot_hat"],
        "tau_cmd": _column_block(logs["tau_all"], 0, n), "tau": _column_block(logs["tau_all"], n, 2 * n),
        "controller_state": logs["controller_state"], "observer_state": logs["observer_state"],
        "supervisor_mode": logs["supervisor_mode"], "X_measured": X_measured, "X_true": X_true,
        "e_X_measured": ref.X - X_measured, "e_X_true": ref.X - X_true,
    }
    if x.shape[1] >= 4 * n:  # a flexible plant: the motor side after the arm side
        signals["theta_m"] = _column_block(x, 2 * n, 3 * n)
        signals["theta_m_dot"] = _column_block(x, 3 * n, 4 * n)
    signals.update(aux_signals(prepared, logs))  # auxiliary channels; a bending plant's motor side
    signals = finite_signals(signals)  # a NaN command the supervisor stopped: kept as 0, flagged
    meta = run_meta(prepared, ref)
    meta["vibration"] = prepared.vibration.name
    meta["safety"] = {"mode": scenario.safety.in_simulation,
                      "trip": trip_report(logs["supervisor_state"], scenario.simulation.Ts)}
    return Run(signals, meta)

