"""The MuJoCo robot: MuJoCo's model of the rigid robot (:mod:`pkmctl.plant.mujoco`) behind simulated
CiA 402 drives, a hardware backend like :class:`~pkmctl.hardware.local.LocalRobot`, so that the
runtime (:class:`pkmctl.runtime.session.Session`) runs any scenario's observer, controller and
supervisor against MuJoCo (:func:`pkmctl.simulation.simulate_mujoco`, the simulation of
``[plant] model = "mujoco"``).
"""

from __future__ import annotations

import numpy as np

from pkmctl.hardware.local import SimulatedRobot
from pkmctl.plant.mujoco import DEFAULT_TIMECONST, mujoco_model

__all__ = ["MujocoRobot"]


class MujocoRobot(SimulatedRobot):
    """A scenario's robot simulated by MuJoCo, behind the hardware interface (like ``LocalRobot``).

    :meth:`read` gives the encoder counts of MuJoCo's joint angles, ``floor(q/Δ + 0.5)`` (through the
    scenario's encoder model, as the simulated encoder reads them); :meth:`write` saturates the joint
    torque to ``plant.tau_max``, delays it by ``plant.delay_samples`` periods (and by
    ``plant.compute_delay`` of a period) and applies it for one control period in MuJoCo's own
    timesteps. Each motor has a CiA 402 :class:`~pkmctl.hardware.drive.VirtualDrive`: torque is applied
    only in *operation enabled*, otherwise the brakes hold the robot. It is not paced
    (``Capabilities(paced=False)``): the runtime does not sleep for it.

    Parameters
    ----------
    info : HardwareInfo or Scenario
        The scenario (or a :class:`~pkmctl.hardware.interface.HardwareInfo` that carries it): its
        ``[robot]`` (with ``plant.payload``), ``[plant]``, ``[sensor]`` and ``[simulation]``; the
        drives must be ideal (MuJoCo models the rigid robot, not the actuation imperfections).
    q_start : array_like, optional
        Joint angles the robot starts at, at rest, rad; by default the reference's start.
    substeps : int
        MuJoCo timesteps per control period (timestep ``Ts/substeps``).
    solref_timeconst : float
        Time constant of the loop closures, s.
    **options
        Further :func:`mjcf_document` options (``integrator``, ``solimp``, ``dampratio``, …).

    Raises
    ------
    HardwareError
        If the sensor does not quantize, the plant is flexible or its drives are not ideal.
    MujocoMissingError
        If MuJoCo is not installed.
    """

    closure_limit = 1e-3
    """Closure error (m) beyond which the robot is considered broken (its drives fault)."""

    where = "the MuJoCo robot"

    def __init__(self, info, *, q_start=None, substeps: int = 5,
                 solref_timeconst: float = DEFAULT_TIMECONST, **options):
        from pkmctl.hardware.brake import DriveBrake
        from pkmctl.hardware.drive import VirtualDrive
        from pkmctl.hardware.interface import HardwareError
        from pkmctl.plant.actuation import actuation_block, lag_states
        from pkmctl.plant.sensors import Encoder, seed_encoder
        from pkmctl.trajectory import sample_reference

        super().__init__(info)
        scenario = self.info.scenario
        pc, s = scenario.plant, scenario.sensor
        if not s.quantize:
            raise HardwareError("a robot reports encoder counts: the runtime needs sensor.quantize = true")
        if pc.model == "flexible":
            raise HardwareError("the MuJoCo plant is rigid: plant.model = 'flexible' is not modelled")
        robot = scenario.robot.robot()
        n = robot.n_joints
        if actuation_block(pc, n)[0] <= 0.0 or lag_states(pc):
            raise HardwareError("the MuJoCo plant has ideal drives: leave plant.coulomb, viscous_extra, "
                                "torque_constant_error, torque_offset and current_loop_hz at their defaults")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        Ts = self.period
        if q_start is None:
            q_start = sample_reference(scenario.trajectory, robot, Ts).q[0]
        truth = robot.with_payload(pc.payload)
        self.plant = mujoco_model(truth, Ts / substeps, solref_timeconst, **options)
        self.plant.set_state(np.asarray(q_start, dtype=float))
        encoder = Encoder(s.counts_per_rev, scenario.robot.gear_ratio, s.quantize, s.noise_counts,
                          s.interpolation_counts, s.seed)
        self._encoder = encoder.packed()
        self._packed = truth.packed()
        self._substeps = substeps
        self._compute_delay = pc.compute_delay
        self._tau_max = np.full(n, pc.tau_max)
        self._buffer = np.zeros((pc.delay_samples + 1, n))
        self._previous = np.zeros(n)
        self._drive = [VirtualDrive() for _ in range(n)]
        self._brake = DriveBrake(truth, self._tau_max, Ts)
        self.command_delay = int(pc.delay_samples) + (1 if pc.compute_delay > 0 else 0)
        self._k = 0
        self._broken = False
        self._stats["max_closure_error_m"] = 0.0
        seed_encoder(self._encoder)

    def on_read(self, feedback) -> bool:
        """The encoder counts of MuJoCo's joint angles now (always fresh).

        Parameters
        ----------
        feedback : Feedback
            Filled in place (its ``counts``), then published.
        """
        from pkmctl.plant.sensors import read_counts

        read_counts(self._encoder, np.ascontiguousarray(self.plant.q), feedback.counts)
        return self._publish(feedback)

    def on_write(self, torque: np.ndarray) -> None:
        """Apply ``torque`` (joint N·m) after the delay and step MuJoCo over one period.

        Parameters
        ----------
        torque : ndarray, shape (n_joints,)
            Joint-side torques, N·m.
        """
        from pkmctl.robots import model

        applied = self._actuate(torque)
        if applied is None:  # brakes hold the robot
            return
        plant, h = self.plant, self.plant.timestep
        if self._compute_delay > 0.0:  # the previous torque acts until the new one is computed
            opt = plant.model.opt
            opt.timestep = self._compute_delay * h
            plant.step(self._previous, self._substeps)
            opt.timestep = (1.0 - self._compute_delay) * h
            plant.step(applied, self._substeps)
            opt.timestep = h
            self._previous[:] = applied
        else:
            plant.step(applied, self._substeps)
        q = np.ascontiguousarray(plant.q)
        closure = plant.closure_error()
        self._stats["max_closure_error_m"] = max(self._stats["max_closure_error_m"], closure)
        self._broken = (plant.diverged or not closure <= self.closure_limit
                        or model.configuration_status(self._packed, q) != 0)
        self._fault_if_broken()
        self._after_braking_step()

    def _true_rates(self) -> np.ndarray:
        return self.plant.qdot

    def _true_angles(self) -> np.ndarray:
        return self.plant.q

    def _hold_still(self) -> None:
        self.plant.set_state(self.plant.q)

    @property
    def true_state(self) -> np.ndarray:
        """MuJoCo's ``[q, q̇]`` (a simulation's privilege, for tests)."""
        return self.plant.state
