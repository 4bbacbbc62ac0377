"""The real-time runtime: pacing, phases (soft start, experiment, return), the supervisor, timing.

:func:`connect` turns a robot URL into a backend; :class:`~pkmctl.runtime.session.Session` runs a
scenario on it; :func:`write_outputs` saves what a session did.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pkmctl.hardware.interface import HardwareError, HardwareInfo

__all__ = ["URL_FORMS", "connect", "start_position", "write_outputs"]

URL_FORMS = "local, shm://NAME, udp://HOST:PORT or ethercat://IFACE"


def connect(url: str, scenario, *, rated_torque: float | None = None, q_start=None, paced: bool = False):
    """The backend a robot URL names, every option checked before anything is connected.

    Parameters
    ----------
    url : str
        ``local``, ``shm://NAME``, ``udp://HOST:PORT`` or ``ethercat://IFACE``.
    scenario : Scenario
        The robot's encoders and gearbox come from its ``[sensor]`` and ``[robot]`` sections; a
        simulated robot process must simulate the same robot (checked in its handshake).
    rated_torque : float, optional
        The motors' rated torque (EtherCAT drives' 0x6076), N·m on the motor side.
    q_start : array_like, optional
        ``local`` only: where the simulated robot starts, rad.
    paced : bool
        ``local`` only: pace it on the wall clock.

    Raises
    ------
    HardwareError
        For an URL of no known form, an invalid port, options that do not apply to the robot, or a
        start position that is not the robot's (count, finite, a valid configuration).
    """
    robot = scenario.robot.robot()
    if rated_torque is not None and not (math.isfinite(rated_torque) and rated_torque > 0):
        raise HardwareError(f"--rated-torque must be a positive number of N·m, got {rated_torque!r}")
    scheme, _, rest = url.partition("://")
    if url != "local" and (q_start is not None or paced):
        raise HardwareError(f"--start and --paced set the local robot; {url} starts where it is")
    if url == "local":
        from pkmctl.hardware.local import LocalRobot

        return LocalRobot(HardwareInfo.of(scenario),
                          q_start=None if q_start is None else start_position(robot, q_start), paced=paced)
    if scheme == "shm" and rest:
        from pkmctl.hardware.shm import ShmRobot
        from pkmctl.hardware.sim_ports import check_shm_name

        return ShmRobot(HardwareInfo.of(scenario, check_shm_name(rest), rated_torque))
    if scheme == "udp" and rest:
        from pkmctl.hardware.udp import UdpRobot, parse_address

        parse_address(rest, least_port=1, whose="the robot's UDP port (udp://HOST:PORT)")
        return UdpRobot(HardwareInfo.of(scenario, rest, rated_torque))
    if scheme == "ethercat" and rest:
        from pkmctl.hardware.ethercat import EtherCATRobot

        return EtherCATRobot(HardwareInfo.of(scenario, rest, rated_torque))
    raise HardwareError(f"--robot must be {URL_FORMS}, got {url!r}")


def start_position(robot, q_start) -> np.ndarray:
    """``q_start`` as the robot's start position: ``n`` finite joint angles (rad) of a configuration
    in the working mode, away from singularities.

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    q_start : array_like
        Joint angles, rad.

    Raises
    ------
    HardwareError
        Naming what is wrong.
    """
    from pkmctl.robots import model

    n = robot.n_joints
    try:
        q = np.asarray(q_start, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise HardwareError(f"--start takes {n} joint angles in rad, got {q_start!r}") from None
    if q.size != n:
        raise HardwareError(f"--start takes {n} joint angles in rad (one per joint of the {robot.kind}), got "
                            f"{q.size}")
    if not np.all(np.isfinite(q)):
        raise HardwareError(f"--start takes finite joint angles, got {q.tolist()}")
    status = int(model.configuration_status(robot.packed(), np.ascontiguousarray(q)))
    if status != 0:
        where = ",".join(f"{v:g}" for v in q)
        raise HardwareError(f"--start {where} is not a configuration the {robot.kind} can be in"
                            f" (status {status}: outside the working mode, unreachable or singular)")
    return q


def write_outputs(result, out: Path, name: str, formats=("npz",)) -> list[Path]:
    """Save a session into the staging folder ``out``: the whole session (``NAME_session.npz``), the
    timing (``NAME_timing.json``, ``NAME_timing.png``), and the experiment's Run (``NAME.npz``), its
    metrics (``NAME_metrics.json``) and the tracking-error figure. The session's log is written
    first and whatever the experiment's files make of a run that ended early, it stays: a file that
    cannot be made is said in the timing JSON's ``not_written`` instead.

    Parameters
    ----------
    result : RuntimeResult
        What the session did.
    out : Path
        The staging folder.
    name : str
        The scenario's name, the files' stem.
    formats : tuple of str
        The logs' formats, ``npz`` and/or ``mcap`` (:func:`pkmctl.telemetry.runfile.save_run`).
    """
    from pkmctl import figures
    from pkmctl.output import write_json
    from pkmctl.runtime.timing import timing_figure
    from pkmctl.telemetry.runfile import save_run

    files = save_run(result.session, out / f"{name}_session.npz", formats)
    not_written = []
    s = result.session
    exp = s["phase"] == 1

    def attempt(what, make):
        try:
            return list(make())
        except Exception as err:  # noqa: BLE001 - a figure or a metric of an odd run: the log stays
            not_written.append(f"{what}: {type(err).__name__}: {err}")
            return []

    files += attempt("timing figure", lambda: timing_figure(
        s["lateness"][exp], s["compute"][exp], s["io"][exp], s.meta["Ts"], out / f"{name}_timing",
        f"{name} on the robot"))
    if result.experiment is not None:
        run = result.experiment
        files += attempt("experiment run", lambda: save_run(run, out / f"{name}.npz", formats))
        files += attempt("metrics", lambda: [write_json(out / f"{name}_metrics.json", run.metrics())])
        files += attempt("error figure", lambda: figures.error_figure({name: run}, out / f"{name}_errors",
                                                                      f"{name} on the robot"))
    files.append(
        write_json(
            out / f"{name}_timing.json",
            {
                "outcome": result.outcome,
                "message": result.message,
                "timing": result.timing,
                "trip": result.trip,
                "warnings": result.warnings,
                "preflight": s.meta.get("preflight"),
                "not_written": not_written,
            },
        )
    )
    return files
