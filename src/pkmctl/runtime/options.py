"""How a real-time session paces itself and moves the robot outside the experiment
(:class:`RuntimeOptions`): real-time scheduling, the wait before each deadline, the soft start and
the return, the pre-flight's rate check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pkmctl.hardware.interface import HardwareError

__all__ = ["RuntimeOptions"]


@dataclass(frozen=True)
class RuntimeOptions:
    """How the session paces itself and moves the robot outside the experiment.

    Parameters
    ----------
    rt_priority : int, optional
        ``SCHED_FIFO`` priority; None keeps the normal scheduler.
    cpu : int, optional
        The CPU to run on.
    busy_wait : bool
        Spin for the whole wait instead of sleeping (on virtual machines whose idle CPUs wake up late).
    spin_us : float
        The last part of each wait spent spinning, µs.
    phase : float
        When in the robot's period the controller wakes, as a fraction after the robot's sync: late
        enough for the robot's sample to have arrived (a simulated robot in another process
        publishes it tens to hundreds of microseconds after its sync), early enough for the torque
        to reach the robot before its next sync (the period's work takes tens of microseconds).
    soft_speed : float
        Peak joint speed of the soft start and the return, rad/s.
    soft_gains : tuple of float
        ``(K_p, K_d)`` of their PD, joint side, N·m/rad and N·m·s/rad.
    soft_tau_max : float
        Their torque limit, N·m.
    hold_time : float
        Holding time at the end of the return, s.
    start_tolerance : int
        Encoder counts within which the robot is at the reference's start (no soft start).
    status : bool
        Print a live one-line status (a few times a second, from another thread).
    stop_budget : float
        Rows reserved in the logs for a controlled stop after a trip, s.
    brake_time : float
        Longest time a category 0 stop waits, reading and logging, for the drives braking by
        themselves to report the robot at rest, s.
    preflight : float
        Length of the pre-flight's dry run of the pacing (and of its clock-gap measurement), s; 0
        skips the rate check (an unpaced robot is never checked).
    force : bool
        Run at a rate the pre-flight measured as impossible to keep (warned, not refused).
    """

    rt_priority: int | None = None
    cpu: int | None = None
    busy_wait: bool = False
    spin_us: float = 300.0
    phase: float = 0.5
    soft_speed: float = 0.5
    soft_gains: tuple[float, float] = (2000.0, 60.0)
    soft_tau_max: float = 150.0
    hold_time: float = 0.2
    start_tolerance: int = 2
    status: bool = False
    stop_budget: float = 2.0
    brake_time: float = 0.5
    preflight: float = 0.25
    force: bool = False

    def __post_init__(self) -> None:
        checks = {"spin_us": self.spin_us >= 0, "phase": 0.0 < self.phase < 1.0,
                  "soft_speed": self.soft_speed > 0,
                  "soft_tau_max": self.soft_tau_max > 0, "hold_time": self.hold_time >= 0,
                  "stop_budget": self.stop_budget > 0, "brake_time": self.brake_time > 0,
                  "preflight": self.preflight >= 0,
                  "soft_gains": len(self.soft_gains) == 2 and all(g >= 0 for g in self.soft_gains)}
        for name, ok in checks.items():
            value = getattr(self, name)
            finite = all(math.isfinite(v) for v in (value if isinstance(value, tuple) else (value,)))
            if not (ok and finite):
                raise HardwareError(f"RuntimeOptions.{name} = {value!r} is out of range")
