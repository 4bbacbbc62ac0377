"""The fixed sections of a scenario, whose keys do not depend on a kind: ``[plant]`` (the simulated
robot: its model, RK4 substeps, torque limit, delays, friction and compliance, :class:`PlantConfig`),
``[sensor]`` (the encoder: resolution, quantization, noise, :class:`SensorConfig`), ``[model]`` (the
base parameters the controller and the observer believe, e.g. identified ones, :class:`ModelConfig`)
and ``[simulation]`` (the sampling period and the memory a run may use, :class:`SimulationConfig`).
Each is a frozen dataclass validated by :mod:`pkmctl.schema` in its ``__post_init__``, with the unit
and the range of every key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pkmctl import ranges
from pkmctl.errors import ScenarioError
from pkmctl.schema import param, validate

__all__ = ["ModelConfig", "PlantConfig", "SensorConfig", "SimulationConfig"]


@dataclass(frozen=True)
class PlantConfig:
    """The simulated real robot.

    Parameters
    ----------
    model : str
        ``"rigid"``, ``"flexible"`` (compliant motor–arm transmissions, encoders on the motors) or
        ``"mujoco"`` (MuJoCo's model of the rigid robot, an independent cross-check; needs the
        ``pkmctl[mujoco]`` extra and ideal drives).
    f_n : float
        Flexible plant: first elastic natural frequency at the workspace centre, Hz.
    zeta : float
        Flexible plant: damping ratio of that mode.
    substeps : int
        RK4 steps per sampling period. The default 1 is chosen by measurement: over the Table 4
        run it is within 4e-11 rad of a 256-substep integration (``pkmctl bench`` reports it).
    tau_max : float
        Torque limit per joint, N·m.
    delay_samples : int
        Actuation delay, sampling periods.
    payload : float
        Mass added to the plate in the plant only (the controller keeps the nominal model), kg.
    coulomb : list of float
        Coulomb friction per motor (one value: every motor), N·m; none by default.
    viscous_extra : list of float
        Viscous friction per motor added to the robot's ``f_v``, N·m·s/rad; none by default.
    torque_constant_error : list of float
        Relative error of each drive's torque constant (0.05: 5 % more torque than commanded).
    torque_offset : list of float
        Torque offset of each drive, N·m.
    current_loop_hz : float
        Bandwidth of the drives' current loop, a first-order lag, Hz; 0 for an ideal loop.
    friction_smoothing : float
        Speed over which the Coulomb friction changes sign (a tanh), rad/s.
    compute_delay : float
        The controller's computation delay as a fraction of a period: the new torque reaches the
        motors that long after the sample (0: at the sample).
    bending_hz : float
        Arm bending (rigid or flexible transmission): first bending frequency with the hubs held, at
        the workspace centre, Hz (assumed modes of a beam clamped at the hub carrying the elbow); 0
        for rigid arms, else at least 1 Hz.
    bending_zeta : float
        Damping ratio of that bending mode (stiffness-proportional damping).
    bending_modes : int
        Assumed bending modes per arm, 1 or 2.
    piezo : bool
        A pair of piezo patches on each arm, driven by one amplifier each (needs arm bending); the
        plant then takes the amplifiers' input voltages after the torques.
    piezo_k_p : float
        Bending moment per volt of a patch pair, N·m/V (0.010: PZT patches 50 × 30 × 0.2 mm on a
        30 mm high arm, ideal bonding; docs/vibration.md).
    piezo_x : list of float
        Abscissas of the patches' ends from the hub, ``[x_1, x_2]``, m (``x_1 < x_2 ≤`` arm length).
    amplifier_gain : float
        Piezo amplifier gain, V/V (20: the ±10 V input range onto the 0–400 V output range).
    amplifier_input : float
        Piezo amplifier input range, ±V: the control voltage saturates there.
    amplifier_output : list of float
        Piezo amplifier output range ``[min, max]``, V (the patches act about its middle).
    amplifier_hz : float
        Piezo amplifier bandwidth (first-order), Hz.
    """

    model: str = param("rigid", choices=("rigid", "flexible", "mujoco"))
    f_n: float = param(30.0, unit="Hz", gt=0.0, max=1000.0)
    zeta: float = param(0.03, min=0.0, max=1.0)
    substeps: int = param(1, min=1, max=10_000)
    tau_max: float = param(500.0, unit="N·m", gt=0.0, max=ranges.TORQUE)
    delay_samples: int = param(0, min=0, max=10_000)
    payload: float = param(0.0, unit="kg", min=0.0, max=ranges.MASS)
    coulomb: tuple[float, ...] = param((), unit="N·m", min=0.0, max=ranges.TORQUE)
    viscous_extra: tuple[float, ...] = param((), unit="N·m·s/rad", min=0.0, max=ranges.VISCOUS)
    torque_constant_error: tuple[float, ...] = param((), min=-0.5, max=0.5)
    torque_offset: tuple[float, ...] = param((), unit="N·m", min=-1e3, max=1e3)
    current_loop_hz: float = param(0.0, unit="Hz", min=0.0, max=1e5)
    friction_smoothing: float = param(1e-3, unit="rad/s", gt=0.0, max=ranges.SMOOTHING_SPEED)
    compute_delay: float = param(0.0, min=0.0, lt=1.0)
    bending_hz: float = param(0.0, unit="Hz", min=0.0, max=1000.0)
    bending_zeta: float = param(0.01, min=0.0, max=1.0)
    bending_modes: int = param(1, min=1, max=2)
    piezo: bool = param(False)
    piezo_k_p: float = param(0.010, unit="N·m/V", gt=0.0, max=10.0)
    piezo_x: tuple[float, float] = param((0.02, 0.07), unit="m", min=0.0, max=10.0)
    amplifier_gain: float = param(20.0, unit="V/V", gt=0.0, max=1e4)
    amplifier_input: float = param(10.0, unit="V", gt=0.0, max=1e3)
    amplifier_output: tuple[float, float] = param((0.0, 400.0), unit="V", min=-1e4, max=1e4)
    amplifier_hz: float = param(1000.0, unit="Hz", gt=0.0, max=1e6)

    section = "plant"

    def __post_init__(self) -> None:
        validate(self)
        if 0.0 < self.bending_hz < 1.0:
            raise ScenarioError(f"plant.bending_hz must be 0 (rigid arms) or at least 1 Hz, "
                                f"got {self.bending_hz:g}")
        if not self.piezo_x[0] < self.piezo_x[1]:
            raise ScenarioError(f"plant.piezo_x must be [x_1, x_2] with x_1 < x_2, got {list(self.piezo_x)}")
        if not self.amplifier_output[0] < self.amplifier_output[1]:
            raise ScenarioError(f"plant.amplifier_output must be [min, max] with min < max, "
                                f"got {list(self.amplifier_output)}")
        if self.piezo and not self.bending_hz:
            raise ScenarioError("plant.piezo needs bending arms for the patches to act on: set "
                                "plant.bending_hz")

    def inactive_keys(self) -> tuple[str, ...]:
        """Keys that these values make irrelevant (left out of a written scenario)."""
        out = ("f_n", "zeta") if self.model == "rigid" else ()
        if not self.bending_hz:
            out += ("bending_zeta", "bending_modes")
        if not self.piezo:
            out += ("piezo_k_p", "piezo_x", "amplifier_gain", "amplifier_input", "amplifier_output",
                    "amplifier_hz")
        return out


@dataclass(frozen=True)
class SensorConfig:
    """Joint encoders (on the motors).

    Parameters
    ----------
    counts_per_rev : int
        Counts per motor revolution (Heidenhain EQN1325: 8192).
    quantize : bool
        False gives ideal, unquantized position measurements.
    noise_counts : float
        White noise on each reading before quantization, RMS, counts.
    interpolation_counts : float
        Amplitude of the encoder's interpolation error, counts (a sine of the angle with one period per
        signal period, a quarter of ``counts_per_rev`` per motor turn).
    seed : int
        Seed of the noise (the encoders' and the accelerometer's, independent streams).
    accelerometer : bool
        An accelerometer on the platform (needs arm bending), measuring the specific force along every
        task axis through a first-order low-pass; read with noise and clipped to its range.
    accelerometer_range : float
        Accelerometer range, ±m/s² (1962: ±200 g, above the 40 G cycle's peak).
    accelerometer_noise_density : float
        Accelerometer white-noise density with its conditioner and ADC, m/s²/√Hz (9.81e-4: 100 µg/√Hz).
    accelerometer_hz : float
        Accelerometer and conditioner bandwidth (first-order low-pass), Hz.
    """

    counts_per_rev: int = param(8192, min=1, max=2**31)
    quantize: bool = param(True)
    noise_counts: float = param(0.0, min=0.0, max=1e6)
    interpolation_counts: float = param(0.0, min=0.0, max=1e6)
    seed: int = param(0, min=0, max=2**31 - 1)
    accelerometer: bool = param(False)
    accelerometer_range: float = param(1962.0, unit="m/s²", gt=0.0, max=1e6)
    accelerometer_noise_density: float = param(9.81e-4, unit="m/s²/√Hz", min=0.0, max=1e3)
    accelerometer_hz: float = param(1000.0, unit="Hz", gt=0.0, max=1e6)

    section = "sensor"

    def __post_init__(self) -> None:
        validate(self)

    def inactive_keys(self) -> tuple[str, ...]:
        """Keys that these values make irrelevant (left out of a written scenario)."""
        if self.accelerometer:
            return ()
        return ("accelerometer_range", "accelerometer_noise_density", "accelerometer_hz")


@dataclass(frozen=True)
class ModelConfig:
    """The model of the robot that the controller and the observer use, e.g. identified from its logs
    (``pkmctl identify`` writes this section). An empty key keeps the ``[robot]`` section's value.

    Parameters
    ----------
    I_a : list of float
        Inertia seen at each joint (motor, gearbox and arm), kg·m²; one value: every joint.
    f_v : list of float
        Viscous friction at each joint, N·m·s/rad; one value: every joint.
    M_g : float
        The arms' gravity force ``g(M_arm + M_forearm)/2``, N, which the model multiplies by ``l cos q``
        (robots whose arms carry gravity).
    M_tot : float
        Mass moving with the platform (plate, payload, the forearms' share), kg.
    f_c : list of float
        Coulomb friction identified at each joint, N·m: recorded with the model; the controllers do
        not compensate it (the Dual Mode's robust term and adaptation absorb it).
    tau_offset : list of float
        Torque offset identified at each joint, N·m: recorded, not compensated.
    source : str
        Where the values come from (the identification's data), for reports.
    """

    I_a: tuple[float, ...] = param((), unit="kg·m²", gt=0.0, max=ranges.INERTIA)
    f_v: tuple[float, ...] = param((), unit="N·m·s/rad", min=0.0, max=ranges.VISCOUS)
    M_g: float | None = param(None, unit="N", min=0.0, max=ranges.GRAVITY_FORCE)
    M_tot: float | None = param(None, unit="kg", gt=0.0, max=ranges.MASS)
    f_c: tuple[float, ...] = param((), unit="N·m", min=0.0, max=ranges.TORQUE)
    tau_offset: tuple[float, ...] = param((), unit="N·m", min=-ranges.TORQUE, max=ranges.TORQUE)
    source: str = param("")

    section = "model"

    def __post_init__(self) -> None:
        validate(self)

    def inactive_keys(self) -> tuple[str, ...]:
        """The keys left empty (not written to TOML)."""
        return tuple(k for k, v in dataclasses.asdict(self).items() if v in ((), None, ""))

    @property
    def is_nominal(self) -> bool:
        """True when no key changes the robot's own model."""
        return not (self.I_a or self.f_v) and self.M_g is None and self.M_tot is None

    def base_parameters(self) -> dict:
        """The keys that change the model: ``{"I_a": [...], "M_tot": 0.64, ...}`` (none: ``{}``)."""
        values = {"I_a": list(self.I_a), "f_v": list(self.f_v), "M_g": self.M_g, "M_tot": self.M_tot}
        return {k: v for k, v in values.items() if v not in (None, [])}


@dataclass(frozen=True)
class SimulationConfig:
    """Sampling, and the resources a run may take.

    Parameters
    ----------
    Ts : float
        Sampling period, s (0.5 ms in the paper).
    memory_limit_mb : float
        Largest memory one run may allocate for its signals, MiB; a run estimated above it is
        refused before anything is allocated, with the estimate (raise it to allow longer runs).
    """

    Ts: float = param(0.0005, unit="s", gt=0.0, max=0.1)
    memory_limit_mb: float = param(2048.0, unit="MiB", gt=0.0, max=ranges.MEMORY_MB)

    section = "simulation"

    def __post_init__(self) -> None:
        validate(self)
