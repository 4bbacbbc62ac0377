"""Simulating a scenario, whatever its plant: the compiled closed loop (:mod:`pkmctl.loop`) for the
rigid and flexible plants, MuJoCo behind simulated drives under the runtime
(:func:`simulate_mujoco`) for ``[plant] model = "mujoco"``.

This is what ``pkmctl run``, sweeps and ``pkmctl.simulate`` call: the loop itself stays a compiled
simulation that knows nothing of hardware or the runtime.
"""

from __future__ import annotations

__all__ = ["run_batch", "simulate", "simulate_mujoco"]


def simulate(scenario):
    """Simulate ``scenario`` in closed loop and return its :class:`~pkmctl.run.Run`.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (:func:`pkmctl.scenario.load_scenario`).

    Returns
    -------
    Run

    Raises
    ------
    PkmctlError
        As :func:`pkmctl.loop.simulate` (memory, kinematics, divergence), or
        :func:`simulate_mujoco` for a MuJoCo plant.
    """
    if scenario.plant.model == "mujoco":
        return simulate_mujoco(scenario)
    from pkmctl.loop import simulate as simulate_compiled

    return simulate_compiled(scenario)


def run_batch(scenarios: list) -> list:
    """Simulate many scenarios: one compiled call per group of compatible runs
    (:func:`pkmctl.loop.run_batch`), MuJoCo's one at a time.

    Parameters
    ----------
    scenarios : list of Scenario
        Validated scenarios.

    Returns
    -------
    list
        For each scenario, its :class:`~pkmctl.run.Run`, or the exception that stopped it (a
        :class:`~pkmctl.errors.PkmctlError`).
    """
    from pkmctl.errors import PkmctlError
    from pkmctl.loop import run_batch as run_compiled_batch

    results: list = [None] * len(scenarios)
    compiled = [i for i, sc in enumerate(scenarios) if sc.plant.model != "mujoco"]
    for i, sc in enumerate(scenarios):
        if sc.plant.model == "mujoco":
            try:
                results[i] = simulate(sc)
            except PkmctlError as err:
                results[i] = err
    for i, result in zip(compiled, run_compiled_batch([scenarios[i] for i in compiled]), strict=True):
        results[i] = result
    return results


def simulate_mujoco(scenario):
    """``simulate`` with MuJoCo as the plant (``[plant] model = "mujoco"``): the scenario's observer,
    controller and supervisor run their compiled period at the control rate against
    :class:`MujocoRobot` (encoder counts, zero-order hold, saturation, delays), unpaced.

    The robot starts at rest at the reference's start, so the session goes straight to the
    experiment; its return to rest is not part of the Run.

    Parameters
    ----------
    scenario : Scenario
        With ``plant.model = "mujoco"`` and ideal drives.

    Returns
    -------
    Run
        The experiment, in the format of :func:`pkmctl.simulate`; ``meta["plant"]`` is ``"mujoco"``.

    Raises
    ------
    DivergenceError
        If the supervisor stopped the run or MuJoCo's robot faulted (the message says why).
    """
    from pkmctl.errors import DivergenceError
    from pkmctl.hardware.mujoco import MujocoRobot
    from pkmctl.runtime.options import RuntimeOptions
    from pkmctl.runtime.session import Session

    result = Session(scenario, MujocoRobot(scenario), RuntimeOptions(hold_time=0.0)).run()
    if result.outcome != "completed" or result.experiment is None:
        raise DivergenceError(f"the MuJoCo run did not complete ({result.outcome}): {result.message}")
    run = result.experiment
    run.meta["plant"] = "mujoco"
    return run
