"""What a real-time session leaves: its result (:class:`RuntimeResult`), the experiment's Run and the
session's own log (:func:`experiment_run`, :func:`session_run`), and the one line that says why it
stopped (:func:`describe_trip`: the first reflex the supervisor latched, the stop's category 1 or 0,
the robot's CiA 402 error code 0x603F in words).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pkmctl.supervisor import NON_FINITE_SIGNALS

__all__ = ["RuntimeResult", "describe_trip", "experiment_run", "finite_torques", "plain_statistics",
           "session_run"]

PHASES = ("soft start", "experiment", "return")
"""The session's phases, in order (the session log's ``phase`` column holds their index)."""


@dataclass
class RuntimeResult:
    """What a session did.

    Attributes
    ----------
    outcome : str
        ``"completed"``, ``"stopped"`` (the supervisor tripped), ``"interrupted"`` (Ctrl-C, SIGTERM)
        or ``"failed"`` (the robot reported a fault, refused a command, did not answer, or this
        process failed).
    message : str
        One line saying what happened: the first reflex latched (its words, period, time and value),
        the stop's category, the robot's error code in words.
    experiment : Run or None
        The experiment's Run (to where it stopped, the stop included).
    session : Run
        Every period of the session, with its phase.
    trip : dict or None
        The supervisor's latched trip (:func:`pkmctl.supervisor.trip_report`).
    timing : dict
        The experiment's timing summary (:func:`pkmctl.runtime.timing.timing_summary`).
    warnings : list of str
        What was not granted (real-time privileges) and other things the user should know.
    signal : int or None
        The signal that interrupted the session (SIGINT, SIGTERM), if any.
    """

    outcome: str
    message: str
    experiment: object
    session: object
    trip: dict | None
    timing: dict
    warnings: list[str] = field(default_factory=list)
    signal: int | None = None


def experiment_run(session, logs: dict, exp, timing: dict, outcome: str, trip: dict | None):
    """The experiment's :class:`~pkmctl.run.Run` from a session's logs: the experiment's periods, the
    task-space signals by the compiled DGM, a simulated robot's truth where it sent it, and the
    metadata of a robot log (source, hardware, outcome, timing, the robot's statistics, the trip).

    Parameters
    ----------
    session : Session
        The session that ran (its prepared run, robot, joint count).
    logs : dict
        Its logs, cut to the periods it ran.
    exp : ndarray of bool
        The experiment's periods.
    timing : dict
        The experiment's timing summary.
    outcome : str
        How the session ended.
    trip : dict or None
        The supervisor's latched trip.
    """
    from pkmctl.run import Run, run_meta, task_positions

    prep = session.prepared
    k = int(exp.sum())
    ref = prep.reference.head(k)
    n = session.n
    q_m = np.ascontiguousarray(logs["q_m"][exp])
    X_m = task_positions(prep.robot, q_m)
    signals = {
        "t": ref.t[:k],
        "X_d": ref.X,
        "Xdot_d": ref.Xd,
        "Xddot_d": ref.Xdd,
        "q_d": ref.q,
        "qdot_d": ref.qd,
        "qddot_d": ref.qdd,
        "q_m": q_m,
        "qdot_hat": logs["qdot_hat"][exp],
        "tau_cmd": logs["tau_all"][exp][:, :n],
        "tau": logs["tau_all"][exp][:, n:],
        "controller_state": logs["controller_state"][exp][:, : prep.controller.logged],
        "observer_state": logs["observer_state"][exp][:, : prep.observer.logged],
        "supervisor_mode": logs["supervisor_mode"][exp],
        "X_measured": X_m,
        "e_X_measured": ref.X - X_m,
        "timing_lateness_s": logs["lateness"][exp],
        "timing_compute_s": logs["compute"][exp],
        "timing_io_s": logs["io"][exp],
    }
    if "x" in logs:  # a simulated robot: its truth, as a simulation has it
        x = logs["x"][exp]
        X_t = task_positions(prep.robot, np.ascontiguousarray(x[:, :n]))
        signals.update(
            {
                "x": x,
                "q": x[:, :n].copy(),
                "qdot": x[:, n : 2 * n].copy(),
                "X_true": X_t,
                "e_X_true": ref.X - X_t,
            }
        )
    meta = run_meta(prep, ref)
    meta.update(
        {
            "source": "robot",
            "hardware": type(session.robot).__name__,
            "outcome": outcome,
            "timing": timing,
            "hardware_statistics": session.robot.statistics(),
            "safety": {"mode": "act", "trip": trip},
        }
    )
    return Run(signals, meta)


def session_run(session, logs: dict, timing: dict, outcome: str, message: str, trip: dict | None):
    """The session's own :class:`~pkmctl.run.Run`: every period with its phase, and what happened.

    Parameters
    ----------
    session : Session
        The session that ran.
    logs : dict
        Its logs, cut to the periods it ran.
    timing : dict
        The experiment's timing summary.
    outcome, message : str
        How the session ended, in one word and in one line.
    trip : dict or None
        The supervisor's latched trip.
    """
    from pkmctl.run import Run

    signals = {k: np.asarray(v, dtype=float) for k, v in logs.items()}
    signals["t"] = np.arange(signals["q_m"].shape[0]) * session.Ts
    meta = {
        "name": f"{session.scenario.name}_session",
        "phases": list(PHASES),
        "outcome": outcome,
        "message": message,
        "timing": timing,
        "Ts": session.Ts,
        "trip": trip,
        "scenario": session.scenario.to_dict(),
        "hardware": type(session.robot).__name__,
        "hardware_statistics": plain_statistics(session.robot.statistics()),
        "command_delay": session.command_delay,
        "preflight": session.rate_check.as_dict() if session.rate_check is not None else None,
        "supervisor": session.supervisor_meta(),
        "failure": session.failure,
    }
    return Run(signals, meta)


def plain_statistics(stats: dict) -> dict:
    """Statistics as JSON-able data (numbers, strings, lists, dicts).

    Parameters
    ----------
    stats : dict
        The statistics; values JSON cannot hold are turned into their ``str``.
    """
    import json

    return json.loads(json.dumps(stats, default=str))


def finite_torques(logs: dict, n: int) -> dict:
    """The logs with non-finite values kept as 0 and flagged (:func:`pkmctl.run.finite_signals`): the
    command and the torque sent checked apart, then joined again as ``tau_all``.

    Parameters
    ----------
    logs : dict
        The session's logs; ``tau_all`` (shape (N, 2n)) holds the command then the torque sent (N·m).
    n : int
        Joints: the width of each half of ``tau_all``.
    """
    from pkmctl.run import finite_signals

    tau = logs["tau_all"]
    split = {**logs, "tau_cmd": tau[:, :n], "tau": tau[:, n:]}
    del split["tau_all"]
    clean = finite_signals(split)
    clean["tau_all"] = np.hstack([clean.pop("tau_cmd"), clean.pop("tau")])
    if "nonfinite" not in clean:
        clean["nonfinite"] = np.zeros(tau.shape[0])
    return clean


def describe_trip(trip: dict, phase: str, robot_code: int | None = None, failure: str | None = None) -> str:
    """The one line of a stop: the first reflex latched (its words, period, time and value), what the
    stop became, the robot's error code in words.

    Parameters
    ----------
    trip : dict
        :func:`pkmctl.supervisor.trip_report`.
    phase : str
        The phase it happened in.
    robot_code : int, optional
        The robot's error code (0x603F), if it reported one.
    failure : str, optional
        What failed in the controller's process (for a ``software_fault``).
    """
    from pkmctl.hardware.cia402 import describe_error_code

    joint = f", joint {trip['joint']}" if trip["joint"] else ""
    reason = trip["reason"]
    if reason == "operator":
        head = "operator stop"
    elif reason == "robot_fault":
        head = f"the robot reported a fault ({describe_error_code(int(trip['value']) or robot_code)})"
    elif reason == "software_fault":
        head = failure or "an error in the controller's process"
    elif reason == "non_finite":
        head = f"{NON_FINITE_SIGNALS.get(int(trip['value']), 'a signal')} became non-finite{joint}"
    else:
        head = f"{trip['text']}{joint} (value {trip['value']:.4g}, limit {trip['limit']:.4g})"
    text = f"{head} at period {trip['period']} of the {phase} (t = {trip['t']:.4f} s)"
    off = trip.get("torque_off")
    if off is not None and off["reason"] not in ("robot_fault", "software_fault"):
        text += (f"; category 0 at period {off['period']}: {off['text']} (value {off['value']:.4g}, limit "
                 f"{off['limit']:.4g}), the drives told to brake")
    elif trip["category"] == 1:
        text += "; controlled stop (category 1) to standstill, then torque off"
    elif trip["category"] == 0:
        text += "; torque off at once (category 0), the drives told to brake"
    if robot_code and reason != "robot_fault":
        text += f"; robot error {describe_error_code(robot_code)}"
    return text
