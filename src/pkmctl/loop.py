"""The sampled-data closed loop: the one place that wires plant, encoder, observer, controller.

Sample semantics (also in ``docs/sample-semantics.md``). At ``t_k = k·T_s``, for k = 0 … N−1:

1. the encoder samples the plant: ``q_m,k = Δ·round(q_k/Δ)`` (``Δ = 0``: ideal sensor);
2. the observer updates with ``q_m,k`` and the saturated torque of the previous period
   ``τ^s_{k−1}`` and returns ``q̇̂_k`` (at k = 0 the observer is not stepped: ``q̇̂_0`` is its
   initial estimate, the known rest state); an oracle instead copies the true rates;
3. the controller computes ``τ_k`` from ``q_m,k``, ``q̇̂_k`` and the reference row at ``t_k``;
4. the vibration-control stage, when the scenario has one, reads the auxiliary measurements (the
   platform accelerometer, noisy and clipped to its range, :func:`pkmctl.plant.auxiliary.read_aux`),
   may add elastic feedback to ``τ_k`` and writes the auxiliary commands (the piezo amplifiers' input
   voltages), which are applied at once, held over the period;
5. the actuator saturates the torque to ``±τ_max`` and applies it after ``delay`` periods; the applied
   torque is held constant (zero-order hold) over ``[t_k, t_{k+1})``;
6. the plant is integrated over the period with fixed-step RK4 (``substeps`` steps), its input the
   applied torques followed by the auxiliary commands (just the torques without them).

Logs are at the sampling rate and hold the values at ``t_k`` (before step 5). Every component is a
first-class compiled function of the types in :mod:`pkmctl.kernels`, so the loop is compiled once and
cached; the per-period path contains no Python. The loop stops early when the plant state becomes
non-finite or leaves the valid configurations, and returns when and why.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from pkmctl.bundles import new_loop, steps_of
from pkmctl.closed_loop import (
    BATCH_SIGNATURE,
    BOUND_DERIV,
    INVALID_CONFIGURATION,
    LOOP_SIGNATURE,
    NON_FINITE,
    OK,
    STOPPED,
    BoundDeriv,
    BoundDerivType,
    bind_deriv,
    closed_loop,
    closed_loop_batch,
    integrate_held,
    integrate_period,
    rk4_step,
    step_plant,
)
from pkmctl.context import BuildContext, built
from pkmctl.errors import ScenarioError
from pkmctl.plant.auxiliary import NO_AUX, AuxPacked
from pkmctl.run import assemble_run
from pkmctl.schema import derived

__all__ = [
    "BATCH_SIGNATURE", "BOUND_DERIV", "BoundDeriv", "BoundDerivType", "INVALID_CONFIGURATION",
    "LOOP_SIGNATURE", "LoopModel", "NON_FINITE", "OK", "PreparedRun", "STOPPED", "SimulatedPart",
    "bind_deriv", "built", "check_delay", "check_memory", "closed_loop", "closed_loop_batch", "command_delay",
    "divergence",
    "encoder_of", "estimate_memory", "integrate_held", "integrate_period", "loop_bundle", "model_robot",
    "nominal_robot", "prepare", "prepare_model", "reference_of", "rk4_step", "run_batch", "run_compiled",
    "simulate", "simulated_part", "step_plant"
]


_WHY = {NON_FINITE: "the plant state became non-finite"}


_FLOATS_PER_PERIOD = (16, 10, 27)
"""Upper bound of the float64 values one period keeps, ``a + b·m + c·n`` (m task axes, n joints): the
reference (task and joint space), the loop's logs (plant state ≤ 4n, observer state ≤ 3n,
controller state ≤ n + 2, the measured task position m), the Run's task-space signals and the
metrics' temporaries."""


def nominal_robot(scenario):
    """``scenario.robot.robot()``, built once per robot section (the robot is immutable: a sweep's
    points share it).

    Parameters
    ----------
    scenario : Scenario
        Its ``[robot]`` section builds the robot.
    """
    return derived(scenario.robot, "_robot", scenario.robot.robot)


def estimate_memory(scenario) -> tuple[float, float]:
    """``(periods, bytes)`` a simulation of ``scenario`` allocates, estimated from its size alone.

    Parameters
    ----------
    scenario : Scenario
        Its robot (joints and task axes), ``trajectory.total_time`` (s) and ``simulation.Ts`` (s).
    """
    robot = nominal_robot(scenario)
    periods = scenario.trajectory.total_time / scenario.simulation.Ts
    a, b, c = _FLOATS_PER_PERIOD
    per_period = 8 * (a + b * len(robot.axes) + c * robot.n_joints)
    return periods, 1.25 * periods * per_period


def check_memory(scenario) -> None:
    """Refuse, before allocating, a run estimated above ``simulation.memory_limit_mb``.

    Parameters
    ----------
    scenario : Scenario
        The run to check (:func:`estimate_memory`), with its limit in MiB.

    Raises
    ------
    ResourceError
        With the estimate, the run's length and the limit.
    """
    from pkmctl.errors import ResourceError

    periods, need = estimate_memory(scenario)
    limit = scenario.simulation.memory_limit_mb
    if need / 2**20 > limit:
        raise ResourceError(
            f"run {scenario.name!r} would need about {need / 2**20:,.0f} MiB for {periods:,.0f} periods "
            f"({scenario.trajectory.total_time:g} s at Ts = {scenario.simulation.Ts:g} s), above "
            f"simulation.memory_limit_mb = {limit:g}; shorten it or raise the limit with "
            "--set simulation.memory_limit_mb=...")


@dataclass(frozen=True)
class PreparedRun:
    """Everything the compiled loop needs for one scenario, built outside the per-period path.

    Parameters
    ----------
    scenario : Scenario
        The scenario it was built from.
    robot : Robot
        The nominal robot: what the controller and the observer believe.
    reference : Reference
        The sampled reference, task and joint space.
    plant : Plant
        The simulated robot (the truth, payload included).
    observer : Component
        The velocity observer.
    vhat0 : ndarray, shape (n,)
        The observer's estimate at k = 0, rad/s.
    controller : Component
        The controller.
    delta : float
        Encoder resolution at the joint, rad (0: ideal sensor).
    encoder : ndarray
        The encoder's parameters (:class:`pkmctl.plant.sensors.EncoderPacked`).
    tau_max : ndarray, shape (n,)
        Actuator torque limit per joint, N·m.
    supervisor : tuple of ndarray
        The supervisor's parameters and initial state (:mod:`pkmctl.supervisor`).
    vibration : Component
        The vibration-control stage (``VIBRATION_STEP``); the no-op of ``[vibration] kind = "none"``
        by default.
    aux : ndarray
        The auxiliary channels (:func:`pkmctl.plant.auxiliary.aux_channels`): how many commands and
        measurements, their noise and ranges, whether the stage runs; none by default.
    """

    scenario: object
    robot: object
    reference: object
    plant: object
    observer: object
    vhat0: np.ndarray
    controller: object
    delta: float
    encoder: np.ndarray
    tau_max: np.ndarray
    supervisor: tuple
    vibration: object = None
    aux: np.ndarray = dataclasses.field(default_factory=NO_AUX.copy)

    @classmethod
    def of(cls, model: LoopModel, simulated) -> PreparedRun:
        """The run of a model part and a simulation part (no auxiliary channel, no vibration stage yet).

        Parameters
        ----------
        model : LoopModel
            The model part (:func:`prepare_model`).
        simulated : SimulatedPart
            The simulation part (:func:`simulated_part`); the runtime gives a description of the robot's
            plant instead (its ``plant`` has a name and state names only).
        """
        return cls(model.scenario, model.robot, model.reference, simulated.plant, model.observer, model.vhat0,
                   model.controller, model.delta, model.encoder, model.tau_max, model.supervisor)

    def __post_init__(self) -> None:
        if self.vibration is None:
            from pkmctl.vibration import NO_VIBRATION

            object.__setattr__(self, "vibration", NO_VIBRATION)

    @property
    def aux_counts(self) -> tuple[int, int]:
        """``(p, a)``: auxiliary commands and auxiliary measurements."""
        return int(self.aux[AuxPacked.N_CMD]), int(self.aux[AuxPacked.N_MEAS])

    @property
    def n(self) -> int:
        """Joints."""
        return self.vhat0.size

    @property
    def periods(self) -> int:
        """Sampling periods of the run."""
        return self.reference.t.size

    def replace(self, **changes) -> PreparedRun:
        """A copy with some parts replaced (e.g. another controller on the same plant).

        Parameters
        ----------
        **changes
            New values of fields, by name (``controller=...``).
        """
        return dataclasses.replace(self, **changes)

    def logs(self, runs: int | None = None) -> dict[str, np.ndarray]:
        """Zeroed log arrays for this run (or a leading batch axis of ``runs``).

        Parameters
        ----------
        runs : int, optional
            Length of a leading batch axis; None: a single run's logs.
        """
        lead = () if runs is None else (runs,)
        N, n = self.periods, self.n
        return {"x": np.zeros((*lead, N, self.plant.state0.size)), "q_m": np.zeros((*lead, N, n)),
                "qdot_hat": np.zeros((*lead, N, n)), "tau_all": np.zeros((*lead, N, 2 * n)),
                "observer_state": np.zeros((*lead, N, self.observer.logged)),
                "controller_state": np.zeros((*lead, N, self.controller.logged)),
                "supervisor_mode": np.zeros((*lead, N)), "aux": np.zeros((*lead, N, sum(self.aux_counts))),
                "vibration_state": np.zeros((*lead, N, self.vibration.logged)),
                "X_measured": np.zeros((*lead, N, len(self.robot.axes)))}

    def kernels(self) -> dict:
        """The compiled steps, by :class:`~pkmctl.bundles.Steps`' names (the same for a whole batch)."""
        plant = self.plant
        return {"deriv": plant.deriv, "sense": plant.sense, "check": plant.check,
                "observer": self.observer.step, "controller": self.controller.step,
                "vibration": self.vibration.step}

    def arrays(self) -> dict:
        """The per-run arrays, by :func:`~pkmctl.bundles.new_loop`'s names (stacked along a batch axis by
        :func:`run_batch`); the states are copies, which the loop advances."""
        sp, sst = self.supervisor
        return {"plant_params": self.plant.params, "x0": self.plant.state0, "robot": self.robot.packed(),
                "observer_params": self.observer.params, "observer_state": self.observer.state0.copy(),
                "vhat0": self.vhat0, "controller_params": self.controller.params,
                "controller_state": self.controller.state0.copy(), "supervisor_params": sp,
                "supervisor_state": sst.copy(), "reference": self.reference.rows(), "tau_max": self.tau_max,
                "encoder": self.encoder, "vibration_params": self.vibration.params,
                "vibration_state": self.vibration.state0.copy(), "aux": self.aux.copy()}

    def settings(self) -> dict:
        """The scalar settings, by :func:`~pkmctl.bundles.new_loop`'s names (shared by a batch)."""
        sc = self.scenario
        return {"Ts": sc.simulation.Ts, "substeps": sc.plant.substeps, "delay": sc.plant.delay_samples,
                "oracle": int(sc.observer.oracle), "compute_delay": sc.plant.compute_delay}

    def batch_key(self) -> tuple:
        """Runs with equal keys can share one compiled batch call."""
        return (tuple(id(k) for k in self.kernels().values()), tuple(self.settings().values()),
                tuple(a.shape for a in self.arrays().values()))

    def run(self) -> dict[str, np.ndarray]:
        """:func:`run_compiled` on this run: its raw logs (what a component that builds a prepared run,
        such as a vibration stage's identification experiment, runs it with)."""
        return run_compiled(self)


def loop_bundle(kernels: dict, arrays: dict, settings: dict, logs: dict):
    """The :class:`~pkmctl.bundles.Loop` that :func:`closed_loop` runs (or, with stacked arrays and
    logs, the batch that :func:`closed_loop_batch`'s kernel runs).

    Parameters
    ----------
    kernels : dict
        :meth:`PreparedRun.kernels`.
    arrays : dict of str to ndarray
        :meth:`PreparedRun.arrays` (or each stacked along a batch axis).
    settings : dict
        :meth:`PreparedRun.settings`.
    logs : dict of str to ndarray
        :meth:`PreparedRun.logs`, filled in place by the loop.
    """
    logs = {f"log_{name}": log for name, log in logs.items()}
    return new_loop(steps_of(kernels), **arrays, **settings, **logs)


def check_delay(scenario) -> None:
    """Refuse a simulated delay as long as the run: no torque the controller computes would ever act on
    the plant, which would fall under gravity alone (a silent wrong result, not a slow robot).

    Parameters
    ----------
    scenario : Scenario
        Its ``[plant]`` delays, ``trajectory.total_time`` (s) and ``simulation.Ts`` (s).

    Raises
    ------
    ScenarioError
        Naming the delay and the run's length, in periods.
    """
    periods = int(round(scenario.trajectory.total_time / scenario.simulation.Ts))
    delay = command_delay(scenario)
    if delay >= periods:
        raise ScenarioError(f"plant.delay_samples = {scenario.plant.delay_samples} (a command delay of "
                            f"{delay} periods) is not shorter than the run ({periods} periods): no torque "
                            "would ever reach the plant")


def command_delay(scenario) -> int:
    """Periods between a sample and the torque computed from it acting on the simulated plant:
    ``plant.delay_samples``, one more when a computation delay holds the previous torque for part of
    the period (what the supervisor's controlled stop is checked against).

    Parameters
    ----------
    scenario : Scenario
        Its ``[plant]`` section's delays.
    """
    return int(scenario.plant.delay_samples) + (1 if scenario.plant.compute_delay > 0.0 else 0)


@dataclass(frozen=True)
class LoopModel:
    """The model part of a run: what the controller's side of the loop needs, in a simulation and on a
    robot alike (:func:`prepare_model`). It holds no plant: the runtime builds only this part.

    Parameters
    ----------
    scenario : Scenario
        The scenario it was built from.
    nominal : Robot
        The nominal robot (``[robot]``), on which the reference is sampled.
    robot : Robot
        The model robot: what the controller and the observer believe (``[model]``).
    reference : Reference
        The sampled reference, task and joint space.
    observer : Component
        The velocity observer.
    vhat0 : ndarray, shape (n,)
        The observer's estimate at k = 0, rad/s.
    controller : Component
        The controller.
    delta : float
        Encoder resolution at the joint, rad (0: ideal sensor).
    encoder : ndarray
        The encoder's parameters (:class:`pkmctl.plant.sensors.EncoderPacked`).
    tau_max : ndarray, shape (n,)
        Actuator torque limit per joint, N·m.
    supervisor : tuple of ndarray
        The supervisor's parameters and initial state (:mod:`pkmctl.supervisor`).
    """

    scenario: object
    nominal: object
    robot: object
    reference: object
    observer: object
    vhat0: np.ndarray
    controller: object
    delta: float
    encoder: np.ndarray
    tau_max: np.ndarray
    supervisor: tuple

    @property
    def n(self) -> int:
        """Joints."""
        return self.vhat0.size


@dataclass(frozen=True)
class SimulatedPart:
    """The simulation part of a run: the true robot and the plant that simulates it
    (:func:`simulated_part`), which neither the controller nor the runtime needs.

    Parameters
    ----------
    truth : Robot
        The nominal robot with the ``[plant]`` section's payload.
    plant : Plant
        The simulated robot (:func:`pkmctl.plant.select.plant_of`), at rest at its initial joints.
    """

    truth: object
    plant: object


def encoder_of(scenario):
    """The ``[sensor]`` section's encoder at the joint (:class:`~pkmctl.plant.sensors.Encoder`).

    Parameters
    ----------
    scenario : Scenario
        Its ``[sensor]`` section and the gear ratio of its ``[robot]``.
    """
    from pkmctl.plant import Encoder

    s = scenario.sensor
    return Encoder(s.counts_per_rev, scenario.robot.gear_ratio, s.quantize, s.noise_counts,
                   s.interpolation_counts, s.seed)


def reference_of(scenario):
    """The scenario's sampled reference on its nominal robot, after the memory check (the reference
    is cached: a model part and a simulation part of one scenario sample it once).

    Parameters
    ----------
    scenario : Scenario
        Its ``[trajectory]``, ``[robot]`` and ``[simulation]`` sections.

    Raises
    ------
    ResourceError
        If the run would exceed ``simulation.memory_limit_mb`` (checked before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit.
    """
    from pkmctl.trajectory import sample_reference

    check_memory(scenario)
    return sample_reference(scenario.trajectory, nominal_robot(scenario), scenario.simulation.Ts)


def prepare_model(scenario, *, act: bool | None = None, delay: int | None = None) -> LoopModel:
    """Build the model part of ``scenario``: the robots, the reference, the encoder's resolution, the
    observer, the controller and the supervisor; no plant.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (:func:`pkmctl.scenario.load_scenario`).
    act : bool, optional
        Whether the supervisor acts (default: ``safety.in_simulation == "act"``; a robot's: True).
    delay : int, optional
        The command delay the supervisor's stop is checked against, periods (default:
        :func:`command_delay`; a robot's: its own).

    Raises
    ------
    ResourceError
        If the run would exceed ``simulation.memory_limit_mb`` (checked before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit.
    """
    Ts = scenario.simulation.Ts
    reference = reference_of(scenario)
    nominal = nominal_robot(scenario)
    robot = model_robot(scenario.model, nominal)
    encoder = encoder_of(scenario)
    act = scenario.safety.in_simulation == "act" if act is None else act
    ctx = BuildContext(robot, Ts, scenario.robot.gear_ratio, reference.q[0], encoder.resolution, reference,
                       act=act, command_delay=command_delay(scenario) if delay is None else delay)
    observer, vhat0 = built("observer", scenario.observer, ctx)
    supervisor = scenario.safety.build(ctx)
    controller = built("controller", scenario.controller, ctx)
    return LoopModel(scenario, nominal, robot, reference, observer, vhat0, controller, encoder.resolution,
                     encoder.packed(), np.full(robot.n_joints, scenario.plant.tau_max), supervisor)


def simulated_part(scenario, q0=None) -> SimulatedPart:
    """Build the simulation part of ``scenario``: the true robot and its plant; what a simulated robot
    (the ``local`` backend, the robot process) builds, and the model part does not.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario.
    q0 : array_like, optional
        Joint angles the plant starts at, at rest, rad (default: the reference's start,
        :func:`reference_of`).

    Raises
    ------
    ScenarioError
        If the ``[plant]`` and ``[sensor]`` sections ask for what the plant cannot have.
    """
    from pkmctl.plant.select import plant_of

    check_delay(scenario)
    q0 = reference_of(scenario).q[0] if q0 is None else np.asarray(q0, dtype=float)
    truth = nominal_robot(scenario).with_payload(scenario.plant.payload)
    return SimulatedPart(truth, plant_of(scenario, truth, q0))


def prepare(scenario) -> PreparedRun:
    """Build the robot, the reference and every component of ``scenario``: its model part
    (:func:`prepare_model`), its simulation part (:func:`simulated_part`), then its auxiliary channels
    and vibration-control stage (:func:`pkmctl.vibration.stage.attach`).

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (:func:`pkmctl.scenario.load_scenario`).

    Raises
    ------
    ResourceError
        If the run would exceed ``simulation.memory_limit_mb`` (checked before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit.
    """
    from pkmctl.vibration.stage import attach

    model = prepare_model(scenario)
    return attach(PreparedRun.of(model, simulated_part(scenario, model.reference.q[0])))


def model_robot(model, robot):
    """The robot as the controller and the observer model it: ``robot`` with the ``[model]``
    section's base parameters (``robot`` itself when the section is empty).

    Parameters
    ----------
    model : ModelConfig
        The scenario's ``[model]`` section.
    robot : Robot
        The nominal robot.

    Raises
    ------
    ScenarioError
        If a per-joint list has neither 1 nor ``n`` values, or the values are not the robot's.
    """
    from pkmctl.robots.base import with_base_parameters

    if model.is_nominal:
        return robot
    values = model.base_parameters()
    for key, value in values.items():
        if isinstance(value, list) and len(value) not in (1, robot.n_joints):
            raise ScenarioError(f"model.{key} must have 1 or {robot.n_joints} values (one per joint), "
                                f"got {len(value)}")
    try:
        return with_base_parameters(robot, values)
    except ValueError as err:
        raise ScenarioError(str(err)) from None


def run_compiled(prepared: PreparedRun) -> dict[str, np.ndarray]:
    """Run the compiled loop on a prepared run; returns the raw logs.

    Parameters
    ----------
    prepared : PreparedRun
        The run (:func:`prepare`).

    Raises
    ------
    DivergenceError
        When the run leaves the valid state space; says when and why.
    """
    logs = prepared.logs()
    arrays = prepared.arrays()
    status, k, code = closed_loop(loop_bundle(prepared.kernels(), arrays, prepared.settings(), logs))
    if status not in (OK, STOPPED):
        raise divergence(prepared, logs, status, k, code)
    logs["supervisor_state"] = arrays["supervisor_state"]
    logs["periods"] = k
    return logs


def divergence(prepared: PreparedRun, logs: dict, status: int, k: int, code: int):
    """The :class:`~pkmctl.errors.DivergenceError` saying when and why a run stopped.

    Parameters
    ----------
    prepared : PreparedRun
        The run.
    logs : dict of str to ndarray
        Its raw logs, filled up to period ``k``.
    status : int
        The loop's status (:data:`NON_FINITE` or :data:`INVALID_CONFIGURATION`).
    k : int
        The period at which the loop stopped.
    code : int
        The robot's status code (with :data:`INVALID_CONFIGURATION`).
    """
    from pkmctl.errors import DivergenceError

    why = _WHY.get(status) or f"the robot's configuration {prepared.robot.status_text(code)}"
    cause = _non_finite_cause(logs, k, prepared.n)
    if cause:
        why = f"{cause}, and the plant driven by it became non-finite" if status == NON_FINITE else cause
    q = logs["x"][max(k - 1, 0), :prepared.n]
    return DivergenceError(
        f"run {prepared.scenario.name!r} diverged at t = {prepared.reference.t[k]:.4f} s (period {k}): "
        f"{why}; last valid joints q = ({', '.join(f'{v:.4g}' for v in q)}) rad")


def _non_finite_cause(logs: dict, k: int, n: int) -> str | None:
    """Which signal became non-finite first before period ``k`` (the controller's torque, the velocity
    estimate, the measurement), as words with the period; None when none did."""
    names = (("tau_all", "the controller's torque", slice(0, n)), ("qdot_hat", "the velocity estimate", None),
             ("q_m", "the measured joint angle", None))
    first = None
    for key, words, cols in names:
        a = logs[key][:k + 1] if cols is None else logs[key][:k + 1, cols]
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), words)
    if first is None:
        return None
    return (f"{first[1]} became non-finite at period {first[0]} (the supervisor's non-finite reflex trips "
            'on it with safety.in_simulation = "act"; in "monitor" the command goes through)')


def run_batch(scenarios: list) -> list:
    """Simulate many scenarios with one compiled call per group of compatible runs.

    Parameters
    ----------
    scenarios : list of Scenario
        Validated scenarios; those of equal :meth:`PreparedRun.batch_key` share a call.

    Returns
    -------
    list
        For each scenario, its :class:`~pkmctl.run.Run`, or the exception that stopped it (a
        :class:`~pkmctl.errors.PkmctlError` before simulating, ``DivergenceError`` after).
    """
    from pkmctl.errors import PkmctlError

    results: list = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    prepared: dict[int, PreparedRun] = {}
    for i, sc in enumerate(scenarios):
        try:
            _compiled_plant(sc)
            prepared[i] = prepare(sc)
        except PkmctlError as err:
            results[i] = err
            continue
        groups.setdefault(prepared[i].batch_key(), []).append(i)
    for members in groups.values():
        group = [prepared[i] for i in members]
        for i, logs, (status, k, code) in zip(members, *_run_group(group), strict=True):
            results[i] = (assemble_run(prepared[i], logs) if status in (OK, STOPPED)
                          else divergence(prepared[i], logs, status, k, code))
    return results


def _run_group(group: list[PreparedRun]) -> tuple[list[dict], np.ndarray]:
    first = group[0]
    per_run = [p.arrays() for p in group]
    arrays = {name: np.ascontiguousarray(np.stack([a[name] for a in per_run]), dtype=float)
              for name in per_run[0]}
    logs = first.logs(len(group))
    status = np.zeros((len(group), 3), dtype=np.int64)
    closed_loop_batch()(loop_bundle(first.kernels(), arrays, first.settings(), logs), status)
    per_run = [{name: arr[r] for name, arr in logs.items()} for r in range(len(group))]
    for r, run_logs in enumerate(per_run):
        run_logs["supervisor_state"], run_logs["periods"] = arrays["supervisor_state"][r], int(status[r, 1])
    return per_run, status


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
    ResourceError
        If the run would exceed its memory limit (before allocating).
    KinematicsError
        If the reference leaves the workspace or the conditioning limit (before simulating).
    DivergenceError
        If the closed loop diverges (says when and why).
    """
    _compiled_plant(scenario)
    prepared = prepare(scenario)
    return assemble_run(prepared, run_compiled(prepared))


def _compiled_plant(scenario) -> None:
    """Refuse a plant this loop does not integrate: MuJoCo's runs behind the runtime's drives."""
    if scenario.plant.model == "mujoco":
        from pkmctl.errors import ScenarioError

        raise ScenarioError("plant.model = 'mujoco' runs MuJoCo behind simulated drives: use "
                            "pkmctl.simulate (pkmctl.simulation), not pkmctl.loop.simulate")
