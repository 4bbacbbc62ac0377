"""An optimised exciting trajectory as a scenario that runs in simulation and on the robot.

:func:`excite` designs the finite Fourier series of :mod:`pkmctl.identify.excitation` (minimum
condition number of the scaled observation matrix under workspace, speed, acceleration, torque and
singularity limits; Swevers et al. 1997, Gautier & Khalil 1992) for the robot of a base scenario,
puts it in the scenario's ``[trajectory]`` (``kind = "fourier"``) and checks that the scenario
runs: its reference is sampled and every component built, as ``pkmctl run`` and ``pkmctl rt`` do.
The a priori model of the design is the robot the controller uses (``[robot]`` with ``[model]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pkmctl.identify.excitation import (
    ExcitationLimits,
    ExcitationResult,
    observation_condition,
    optimize_excitation,
)

__all__ = [
    "ExcitationScenario", "PICK_AND_PLACE_G", "SAMPLES_PER_PERIOD", "STEP", "excite",
    "pick_and_place_condition"
]

STEP = 10
"""Control periods between the samples of a condition number (5 ms at the paper's 0.5 ms)."""

SAMPLES_PER_PERIOD = 100
"""Samples of one period in the search (more for more than 12 harmonics: 8 per harmonic)."""

PICK_AND_PLACE_G = (20.0, 10.0, 5.0, 2.0, 1.0)
"""Peak accelerations (G) of the pick-and-place cycles the design is compared with: the first that
fits the robot's workspace (the paper's 20 G cycle does not fit the five-bar's)."""


@dataclass(frozen=True, eq=False)
class ExcitationScenario:
    """A scenario whose trajectory is an optimised exciting one, and the design's result.

    Attributes
    ----------
    scenario : Scenario
        The base scenario with the trajectory in ``[trajectory]``.
    result : ExcitationResult
        Condition number on the search grid, constraint peaks, optimisation time.
    condition : float
        ``cond(W_s)`` of one period sampled every :data:`STEP` control periods.
    pick_and_place_condition : float
        ``cond(W_s)`` of the default pick-and-place cycle on the same robot, sampled the same way,
        for comparison (nan when no cycle of :data:`PICK_AND_PLACE_G` fits the workspace).
    pick_and_place_g : float
        Peak acceleration of that cycle, G (nan when none fits).
    """

    scenario: object
    result: ExcitationResult
    condition: float
    pick_and_place_condition: float
    pick_and_place_g: float = 20.0

    def comparison(self) -> str:
        """The design's condition number against the pick-and-place cycle's, in words."""
        if math.isnan(self.pick_and_place_condition):
            levels = ", ".join(f"{g:g}" for g in PICK_AND_PLACE_G)
            return (f"cond(W_s) {self.condition:.4g} (no comparison: no pick-and-place cycle of {levels} G "
                    f"fits the {self.scenario.robot.kind}'s workspace)")
        return (f"cond(W_s) {self.condition:.4g} (the {self.pick_and_place_g:g} G pick-and-place cycle: "
                f"{self.pick_and_place_condition:.4g})")

    def worse_than_cycle(self) -> str:
        """A warning when the design conditions the identification worse than the pick-and-place cycle
        it is compared with ("" when it does better, or there is no cycle to compare)."""
        if math.isnan(self.pick_and_place_condition) or self.condition <= self.pick_and_place_condition:
            return ""
        return (f"the design is worse conditioned than the {self.pick_and_place_g:g} G pick-and-place cycle "
                f"({self.condition:.4g} > {self.pick_and_place_condition:.4g}): give more --maxiter, "
                "--harmonics or a wider box, or identify from the cycle's log")

    def to_toml(self) -> str:
        """The scenario file, headed by comments on the design."""
        r, c = self.result, self.result.check
        head = [f"# Exciting trajectory for identification ({self.scenario.robot.kind}): finite Fourier "
                f"series, {r.trajectory.harmonics} harmonics of {r.trajectory.base_hz:g} Hz",
                f"# {self.comparison()}; unscaled cond(W) = {r.condition_raw:.4g}",
                f"# peaks: |q̇| {c.qd_peak:.3g} rad/s, |q̈| {c.qdd_peak:.3g} rad/s², |τ| {c.tau_peak:.3g} N·m, "
                f"cond(J) {c.cond_peak:.3g}"]
        return "\n".join(head) + "\n" + self.scenario.to_toml()


def excite(base: dict, *, base_hz: float = 0.5, harmonics: int = 5, cycles: int = 10,
           limits: ExcitationLimits | None = None, seed: int = 0, maxiter: int = 300,
           time_limit: float = 60.0, name: str = "excite", progress=None) -> ExcitationScenario:
    """Design an exciting trajectory for the base scenario's robot and return it as a scenario.

    Parameters
    ----------
    base : dict
        Base scenario data (robot, controller, observer, plant and safety kept).
    base_hz : float
        Base frequency of the series, Hz.
    harmonics : int
        Harmonics (at least 2).
    cycles : int
        Periods in the run.
    limits : ExcitationLimits, optional
        Speed, acceleration, torque, conditioning and workspace limits; default
        :class:`~pkmctl.identify.excitation.ExcitationLimits` with ``cond_max`` the trajectory's
        conditioning limit in the base scenario.
    seed, maxiter, time_limit
        Differential evolution: seed, generations, wall-clock budget (s).
    name : str
        The scenario's name.
    progress : callable, optional
        ``progress(generation, maxiter, best)`` after every generation.

    Returns
    -------
    ExcitationScenario

    Raises
    ------
    ExcitationError
        If no admissible trajectory is found (the message lists the violations).
    ScenarioError
        If the base scenario cannot run the trajectory (e.g. a component built for another robot).
    """
    from pkmctl.loop import model_robot, prepare
    from pkmctl.scenario import scenario_from_dict

    sc = scenario_from_dict(base)
    robot = model_robot(sc.model, sc.robot.robot())
    limits = limits or ExcitationLimits(cond_max=getattr(sc.trajectory, "max_condition", 3.0))
    result = optimize_excitation(robot, base_hz=base_hz, harmonics=harmonics, cycles=cycles, limits=limits,
                                 seed=seed, maxiter=maxiter, time_limit=time_limit, Ts=sc.simulation.Ts,
                                 samples_per_period=max(SAMPLES_PER_PERIOD, 8 * harmonics), progress=progress)
    traj = result.trajectory
    out = sc.replace(trajectory=replace(traj, max_condition=limits.cond_max), name=name)
    prepare(out)   # the reference and every component build: pkmctl run and rt accept it
    _, q, qd, qdd = traj.sample(sc.simulation.Ts, cycles=1)
    s = slice(None, None, STEP)
    cond = observation_condition(robot, q[s], qd[s], qdd[s], coulomb=limits.coulomb)
    pnp, g = pick_and_place_condition(robot, sc.simulation.Ts, limits.coulomb)
    return ExcitationScenario(out, result, cond, pnp, g)


def pick_and_place_condition(robot, Ts: float, coulomb: float, step: int = STEP) -> tuple[float, float]:
    """``cond(W_s)`` of the default pick-and-place cycle on ``robot``, samples every ``step``.

    The cycle is the default one (fixed time, centred in the workspace) at the first peak
    acceleration of :data:`PICK_AND_PLACE_G` whose segment stays in the robot's workspace.

    Parameters
    ----------
    robot : Robot
        The robot.
    Ts : float
        Sampling period, s.
    coulomb : float
        A priori Coulomb friction (column scale), N·m.
    step : int
        Every ``step``-th sample enters the observation matrix.

    Returns
    -------
    condition : float
        ``nan`` when no cycle fits the robot's workspace.
    peak_g : float
        The cycle's peak acceleration, G (``nan`` likewise).
    """
    from pkmctl.errors import PkmctlError
    from pkmctl.trajectory import PickAndPlace, sample_reference

    s = slice(None, None, step)
    for g in PICK_AND_PLACE_G:
        try:
            ref = sample_reference(PickAndPlace(peak_g=g).for_robot(robot), robot, Ts)
        except PkmctlError:
            continue
        return observation_condition(robot, ref.q[s], ref.qd[s], ref.qdd[s], coulomb=coulomb), g
    return math.nan, math.nan
