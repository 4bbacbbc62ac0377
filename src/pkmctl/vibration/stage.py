"""Wiring a scenario's vibration control into its prepared run: auxiliary channels, checks, the stage.

:func:`attach` is called by :func:`pkmctl.loop.prepare` once the plant, observer and controller are
built. It gives the run its auxiliary channels (:mod:`pkmctl.plant.auxiliary`: one piezo command
per arm when the plant has patches, one accelerometer reading per task axis when the sensor section
has one), checks that the integration step resolves the bending plant's fastest dynamics, and builds
the ``[vibration]`` kind's stage (``VIBRATION_STEP``), refusing a kind whose actuator or sensor the
scenario lacks. :func:`aux_signals` turns the loop's auxiliary logs into named signals of the Run.
"""

from __future__ import annotations

import math

import numpy as np

from pkmctl.errors import ScenarioError
from pkmctl.plant.accelerometer import accelerometer_of
from pkmctl.plant.auxiliary import aux_channels
from pkmctl.plant.bending import bending_of, free_frequencies, held_bending_frequencies, piezo_of
from pkmctl.plant.flexible import Transmission

__all__ = ["RK4_LIMIT", "attach", "aux_signals", "channels", "check_step", "fastest_rate"]

RK4_LIMIT = 2.5
"""Largest ``ω h`` allowed for the fastest mode or first-order state of a bending plant (RK4 is stable up
to 2.78 on the real axis and 2.83 on the imaginary one)."""


def fastest_rate(scenario, robot) -> float:
    """The bending plant's fastest rate, rad/s: its highest free elastic frequency, the amplifier's, the
    accelerometer's and the current loop's bandwidths (0 for a plant without arm bending).

    Parameters
    ----------
    scenario : Scenario
        The scenario (its plant, sensor and simulation sections).
    robot : Robot
        The nominal robot.
    """
    bending = bending_of(scenario.plant)
    if bending is None:
        return 0.0
    cfg = scenario.plant
    k = Transmission(cfg.f_n, cfg.zeta).stiffness(robot)[0] if cfg.model == "flexible" else None
    q = robot.igm(robot.centre)
    _, mi = bending.beam(robot)
    rates = [2 * math.pi * float(free_frequencies(robot, q, bending, k)[-1]),
             2 * math.pi * float(held_bending_frequencies(robot, q, mi, bending.rigidity(robot))[-1])]
    patches, acc = piezo_of(cfg), accelerometer_of(scenario.sensor)
    if patches is not None:
        rates.append(2 * math.pi * patches.amplifier.bandwidth_hz)
    if acc is not None:
        rates.append(acc.omega)
    if cfg.current_loop_hz > 0.0:
        rates.append(2 * math.pi * cfg.current_loop_hz)
    return max(rates)


def check_step(scenario, robot) -> None:
    """Refuse a bending plant whose fastest rate the RK4 step does not resolve (:data:`RK4_LIMIT`).

    Parameters
    ----------
    scenario : Scenario
        The scenario (its plant, sensor and simulation sections).
    robot : Robot
        The nominal robot.

    Raises
    ------
    ScenarioError
        Naming ``plant.substeps`` and the smallest count that would do.
    """
    w = fastest_rate(scenario, robot)
    h = scenario.simulation.Ts / scenario.plant.substeps
    if w * h > RK4_LIMIT:
        need = math.ceil(w * scenario.simulation.Ts / RK4_LIMIT)
        raise ScenarioError(f"plant.substeps = {scenario.plant.substeps} is too few for the bending plant's "
                            f"fastest dynamics ({w / (2 * math.pi):.0f} Hz): RK4 needs at least {need}")


def channels(scenario, robot) -> np.ndarray:
    """The auxiliary-channel vector of ``scenario`` (piezo commands, accelerometer readings).

    Parameters
    ----------
    scenario : Scenario
        The scenario (its plant, sensor and simulation sections).
    robot : Robot
        The nominal robot.
    """
    n, m = robot.n_joints, len(robot.axes)
    p = n if piezo_of(scenario.plant) is not None else 0
    stage = scenario.vibration.kind != "none"
    acc = accelerometer_of(scenario.sensor)
    if acc is None:
        return aux_channels(p, stage=stage)
    return acc.channels(m, p, stage)


def attach(prepared):
    """``prepared`` with its auxiliary channels and its vibration-control stage.

    Parameters
    ----------
    prepared : PreparedRun
        The run, before its auxiliary channels and stage are set.

    Raises
    ------
    ScenarioError
        If the integration step is too coarse for the bending plant, or the ``[vibration]`` kind
        needs an actuator or a sensor the scenario does not have.
    """
    scenario, robot = prepared.scenario, prepared.robot
    check_step(scenario, robot)
    kind = scenario.vibration
    aux = channels(scenario, robot)
    p, a = int(aux[1]), int(aux[2])
    needs = getattr(kind, "needs", ())
    if "piezo" in needs and not p:
        raise ScenarioError(f"vibration.kind = {kind.kind!r} drives piezo patches: set plant.piezo = true")
    if "accelerometer" in needs and not a:
        raise ScenarioError(f"vibration.kind = {kind.kind!r} reads the platform accelerometer: set "
                            "sensor.accelerometer = true")
    with_channels = prepared.replace(aux=aux)
    return with_channels.replace(vibration=kind.build(with_channels))


def aux_signals(prepared, logs: dict) -> dict[str, np.ndarray]:
    """Named signals of the auxiliary channels and of a bending plant's states.

    ``u_aux`` (V, the piezo amplifiers' input commands), ``y_aux`` (m/s², the accelerometer
    readings), ``vibration_state``; for a bending plant ``piezo_voltage`` (the amplifiers' outputs, V),
    ``eta`` (the modal coordinates, m) and ``theta_m`` / ``theta_m_dot`` (the motor side: the hubs,
    or the rotors behind a compliant transmission).

    Parameters
    ----------
    prepared : PreparedRun
        The run (its auxiliary-channel counts, stage and plant).
    logs : dict
        The loop's logs by name (``aux``, ``x``, ``vibration_state``).
    """
    p, a = prepared.aux_counts
    out: dict[str, np.ndarray] = {}
    if p:
        out["u_aux"] = logs["aux"][:, :p].copy()
    if a:
        out["y_aux"] = logs["aux"][:, p:p + a].copy()
    if prepared.vibration.logged:
        out["vibration_state"] = logs["vibration_state"]
    names = prepared.plant.state_names
    if "eta1_1" not in names:
        return out
    x, n = logs["x"], prepared.n
    eta = [names.index(s) for s in names if s.startswith("eta") and not s.startswith("eta_dot")]
    out["eta"] = x[:, eta].copy()
    if "theta_m1" in names:
        o = names.index("theta_m1")
        out["theta_m"], out["theta_m_dot"] = x[:, o:o + n].copy(), x[:, o + n:o + 2 * n].copy()
    else:
        y = np.empty(2 * n)
        hub = np.empty((x.shape[0], 2 * n))
        for k in range(x.shape[0]):
            prepared.plant.sense(prepared.plant.params, x[k], y)
            hub[k] = y
        out["theta_m"], out["theta_m_dot"] = hub[:, :n], hub[:, n:]
    if "V_amp1" in names:
        o, amp = names.index("V_amp1"), piezo_of(prepared.scenario.plant).amplifier
        out["piezo_voltage"] = np.clip(amp.bias + x[:, o:o + n], amp.v_out_min, amp.v_out_max)
    return out
