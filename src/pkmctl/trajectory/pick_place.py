"""Pick-and-place references: a straight Cartesian segment or a lifted arch (paper §3 and §6.1).

A cycle is go (``motion_time``), dwell, return, dwell; the stop-point windows, where Table 4 measures
the error, are the first ``stop_window`` seconds of each dwell. Two ways to fix the motion:

* ``mode = "fixed_time"`` (default): the motion time is given and the peak acceleration sets the
  stroke, ``S = a_max T²/c`` (0.53 m at 20 G for the quintic with T = 0.125 s);
* ``mode = "fixed_stroke"``: the stroke is given and the peak acceleration sets the motion time,
  ``T = √(S c / a_max)``.

The segment is centred on ``centre`` (by default the robot's workspace centre) along the direction
``direction_deg``: in the robot's plane from its first axis toward its second (Par2: from +x toward
+z, down; a planar five-bar: toward +y), or in the horizontal x–y plane of a spatial robot (Delta).
Joint references are the inverse kinematics and its derivatives: ``q_d = IGM(X_d)``, ``q̇_d = J_m⁻¹ Ẋ_d``,
``q̈_d = J_m⁻¹(Ẍ_d − J̇_m q̇_d)``. The whole path is checked for reachability and conditioning before
anything is simulated.

**The arch** (``path = "arch"``, the standard 25/305/25 mm pick-and-place cycle: lift 25 mm, travel
305 mm horizontally, descend 25 mm, and back). The two stop points are those of the segment (the
chord, which must be horizontal); on each motion of duration ``T`` (normalised time ``τ = t/T``)
the platform is at ``X = X_i + S h(τ) u + H v(τ) w`` with ``u`` the chord's direction, ``w`` the
upward unit vector (minus the robot's ``vertical_axis``, which points down), ``S`` the stroke and
``H`` the ``lift``. The horizontal motion is the profile itself, ``h = s``, over the whole motion;
the vertical one overlaps it with two rest-to-rest moves of the same profile, each lasting the
fraction ``f`` (``lift_fraction`` ≤ 1/2) of the motion: the lift over the first part and the
descent over the last, ``v(τ) = s(τ/f) − s((τ − 1 + f)/f)`` (``s`` clipped to [0, 1] outside).
Every component is a rest-to-rest profile with zero velocity and acceleration at its ends, so the
path is C² — no corner, no acceleration step — starts and ends at rest, is at height ``H`` from
``τ = f`` to ``1 − f`` (so at the middle), and covers the stroke exactly. The return is the same
arch travelled back (``h → 1 − h``, the same ``v``: it lifts first and descends last).

The acceleration is ``Ẍ = (S h''(τ) u + H v''(τ) w)/T²`` with ``u ⊥ w``, so its peak magnitude is
``H·P(S/H)/T²`` with ``P(ρ) = max_τ √(ρ² h''² + v''²)``. :func:`arch_peak` computes ``P`` to
rounding (a 20 001-point grid, then every near-maximal local maximum zoomed five times by 50: it is
located to below 1e-12 of the motion, so its value to about 1e-16 relative). In ``fixed_stroke``
mode the peak acceleration sets ``T = √(H P(S/H)/a_max)``; in ``fixed_time`` mode it sets the
stroke, ``P(S/H) = a_max T²/H`` solved by Brent's method (refused if the lift alone exceeds
``a_max``). Either way the requested peak is exact on the continuous path.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from pkmctl import ranges
from pkmctl.errors import ScenarioError
from pkmctl.robots import G_EARTH, model
from pkmctl.schema import param, validate
from pkmctl.trajectory.profiles import PROFILES, Profile
from pkmctl.trajectory.reference import Reference, check_duration, check_reachable
from pkmctl.trajectory.shaping import SHAPERS, impulses

__all__ = ["ARCH_GRID", "PATHS", "PickAndPlace", "arch_peak", "arch_ratio", "lift_profile"]

PATHS = ("segment", "arch")
"""Shapes of the go and return motions: a straight segment, or the lifted arch."""

ARCH_GRID = 20001
"""Points of the normalised motion on which :func:`arch_peak` starts its search."""


@dataclass(frozen=True)
class PickAndPlace:
    """Parameters of a cyclic pick-and-place reference.

    Parameters
    ----------
    peak_g : float
        Peak Cartesian acceleration magnitude, in G (1 G = 9.81 m/s²).
    profile : str
        ``"quintic"``, ``"septic"`` or ``"cycloidal"``.
    mode : str
        ``"fixed_time"`` or ``"fixed_stroke"``.
    motion_time : float
        Duration of each go/return motion in fixed-time mode, s.
    stroke : float
        Segment length in fixed-stroke mode, m.
    dwell_time : float
        Rest at each stop point, s.
    stop_window : float
        Length of the stop-point window at the start of each dwell, s.
    cycles : int
        Number of go–dwell–return–dwell cycles.
    centre : tuple of float
        Midpoint of the segment, one coordinate per task axis (Par2: ``(x, z)``), m; by default the
        robot's workspace centre.
    direction_deg : float
        Direction of the segment from the first to the second stop point, degrees from +x.
    max_condition : float
        Largest cond(J_m) allowed anywhere on the path.
    shaper : str
        Input shaper of each motion: ``"none"``, ``"zv"``, ``"zvd"`` or ``"ei"``
        (:mod:`pkmctl.trajectory.shaping`); the stroke and the motion time stay those of the
        unshaped motion, so the shaped motion is more aggressive, not longer.
    shaper_hz : float
        Design frequency of the shaper, Hz.
    shaper_zeta : float
        Design damping ratio of the shaper.
    path : str
        ``"segment"``: the straight segment between the stop points; ``"arch"``: the standard
        pick-and-place cycle (25/305/25 mm by default), a C² path over the horizontal chord between
        the stop points: the horizontal motion takes the whole motion time, a lift of ``lift`` its
        first ``lift_fraction`` and the descent its last, each with the same profile, so the path
        has no corner and its peak acceleration is exactly ``peak_g``. The chord must be horizontal
        (on a planar robot ``direction_deg`` 0 or 180) and the robot must have a vertical axis in
        its task space (not a five-bar in a horizontal plane).
    lift : float
        Arch: height of the path above the stop points at the middle of each motion, m.
    lift_fraction : float
        Arch: share of the motion time taken by the lift (the first part of each motion) and by the
        descent (the last part), each a rest-to-rest move overlapping the horizontal one; at 0.5
        the path rises over the first half and comes down over the second.
    """

    peak_g: float = param(20.0, unit="G", gt=0.0, max=200.0)
    profile: str = param("quintic", choices=PROFILES)
    mode: str = param("fixed_time", choices=("fixed_time", "fixed_stroke"))
    motion_time: float = param(0.125, unit="s", gt=0.0, max=ranges.MOTION_TIME)
    stroke: float = param(0.3, unit="m", gt=0.0, max=ranges.LENGTH)
    dwell_time: float = param(0.075, unit="s", min=0.0, max=ranges.MOTION_TIME)
    stop_window: float = param(0.05, unit="s", gt=0.0, max=ranges.STOP_TIME)
    cycles: int = param(3, min=1, max=10_000)
    centre: tuple[float, ...] | None = param(None, unit="m", min=-ranges.LENGTH, max=ranges.LENGTH)
    direction_deg: float = param(0.0, unit="°", min=-360.0, max=360.0)
    max_condition: float = param(3.0, gt=1.0, max=ranges.CONDITION)
    shaper: str = param("none", choices=SHAPERS)
    shaper_hz: float = param(25.0, unit="Hz", gt=0.0, max=ranges.FREQUENCY)
    shaper_zeta: float = param(0.03, min=0.0, max=0.9)
    path: str = param("segment", choices=PATHS)
    lift: float = param(0.025, unit="m", gt=0.0, max=1.0)
    lift_fraction: float = param(0.3, gt=0.0, max=0.5)

    kind = "pick_and_place"
    section = "trajectory"

    def inactive_keys(self) -> tuple[str, ...]:
        """Keys that these values make irrelevant (left out of a written scenario)."""
        unused = ("stroke",) if self.mode == "fixed_time" else ("motion_time",)
        unused += ("lift", "lift_fraction") if self.path == "segment" else ()
        return unused + (("shaper_hz", "shaper_zeta") if self.shaper == "none" else ())

    def __post_init__(self) -> None:
        validate(self)
        if self.path == "arch" and self.mode == "fixed_time":
            lift_only = self.lift * arch_peak(self.profile, self.lift_fraction, 0.0) / self.motion_time**2
            if lift_only >= self.peak_acceleration:
                raise ScenarioError(
                    f"trajectory.lift = {self.lift:g} m in {self.lift_fraction * self.motion_time:.4g} s "
                    f"alone needs {lift_only / G_EARTH:.4g} G, not below trajectory.peak_g = "
                    f"{self.peak_g:g}: lower the lift, raise lift_fraction or motion_time, or use "
                    "mode = \"fixed_stroke\"")
        if self.shaper != "none" and impulses(self.shaper, self.shaper_hz, self.shaper_zeta)[1][-1] >= \
                0.8 * self.duration:
            raise ScenarioError(f"trajectory.shaper {self.shaper} at {self.shaper_hz:g} Hz lasts longer than "
                                f"80 % of the motion time {self.duration:g} s")
        if self.stop_window > self.dwell_time:
            raise ScenarioError(
                f"trajectory.stop_window ({self.stop_window} s) exceeds trajectory.dwell_time "
                f"({self.dwell_time} s)")

    @property
    def peak_acceleration(self) -> float:
        """Requested peak Cartesian acceleration, m/s²."""
        return self.peak_g * G_EARTH

    @property
    def duration(self) -> float:
        """Motion time of one go or return, s."""
        if self.mode == "fixed_time":
            return self.motion_time
        if self.path == "arch":
            return math.sqrt(self.lift * self._arch_peak(self.stroke) / self.peak_acceleration)
        return math.sqrt(self.stroke * Profile(self.profile).peak_acceleration / self.peak_acceleration)

    @property
    def length(self) -> float:
        """Segment (or arch chord) length, m."""
        if self.mode == "fixed_stroke":
            return self.stroke
        if self.path == "arch":
            return self.lift * arch_ratio(self.profile, self.lift_fraction,
                                          self.peak_acceleration * self.motion_time**2 / self.lift)
        return self.peak_acceleration * self.motion_time**2 / Profile(self.profile).peak_acceleration

    def _arch_peak(self, stroke: float) -> float:
        """``P(S/H)`` of the unshaped arch of chord ``stroke`` m (``max ‖Ẍ‖ T²/H``)."""
        return arch_peak(self.profile, self.lift_fraction, stroke / self.lift)

    @property
    def peak_acceleration_analytic(self) -> float:
        """Peak ``‖Ẍ‖`` of the continuous motion without its shaper, m/s², from its parameters."""
        if self.path == "arch":
            return self.lift * self._arch_peak(self.length) / self.duration**2
        return self.length * Profile(self.profile).peak_acceleration / self.duration**2

    @property
    def cycle_time(self) -> float:
        """Duration of one cycle, s."""
        return 2 * (self.duration + self.dwell_time)

    @property
    def total_time(self) -> float:
        """Duration of all cycles, s."""
        return self.cycles * self.cycle_time

    def for_robot(self, robot) -> PickAndPlace:
        """This reference with its centre set for ``robot`` (its workspace centre if none was given).

        For the arch it also records the robot's upward direction (the copy's :meth:`up`).

        Parameters
        ----------
        robot : Robot
            The robot that follows the reference (its ``axes``, workspace centre and vertical axis).

        Raises
        ------
        ScenarioError
            If the centre has not one coordinate per task axis of the robot; for the arch, if the
            robot has no vertical axis in its task space or the chord is not horizontal.
        """
        if self.centre is None:
            resolved = dataclasses.replace(self, centre=tuple(float(c) for c in robot.centre))
        elif len(self.centre) != len(robot.axes):
            raise ScenarioError(f"trajectory.centre must have {len(robot.axes)} coordinates "
                                f"({', '.join(robot.axes)}) for this robot, got {len(self.centre)}")
        else:
            resolved = self
        if self.path == "segment":
            return resolved
        resolved = dataclasses.replace(resolved)
        object.__setattr__(resolved, "_vertical", _arch_vertical_axis(resolved, robot))
        return resolved

    def up(self) -> np.ndarray:
        """The arch's upward unit vector in task space (resolved by :meth:`for_robot`)."""
        axis = getattr(self, "_vertical", None)
        if axis is None or self.centre is None:
            raise ScenarioError("the arch's vertical is the robot's: resolve it with for_robot(robot)")
        w = np.zeros(len(self.centre))
        w[axis] = -1.0  # the vertical axis points down
        return w

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """The two stop points ``X_i, X_f``, m (the centre must be set: :meth:`for_robot`)."""
        if self.centre is None:
            raise ScenarioError("the trajectory's centre is the robot's: resolve it with for_robot(robot)")
        c = np.asarray(self.centre, dtype=float)
        d = math.radians(self.direction_deg)
        u = np.zeros(c.size)
        u[0], u[1] = math.cos(d), math.sin(d)
        return c - 0.5 * self.length * u, c + 0.5 * self.length * u

    def stop_windows(self) -> np.ndarray:
        """Stop-point windows ``[start, end]`` in s, shape (2·cycles, 2): first then second stop."""
        T, dw = self.duration, self.dwell_time
        out = []
        for k in range(self.cycles):
            t0 = k * self.cycle_time
            out.append((t0 + T, t0 + T + self.stop_window))
            out.append((t0 + 2 * T + dw, t0 + 2 * T + dw + self.stop_window))
        return np.array(out)

    def cartesian(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_d, Ẋ_d, Ẍ_d`` at times ``t`` s, each shape (N, m), in m, m/s, m/s².

        Parameters
        ----------
        t : array_like, shape (N,)
            Times, s.
        """
        if self.path == "arch":
            return self._arch_cartesian(np.asarray(t, dtype=float))
        Xi, Xf = self.endpoints()
        T = self.duration
        going, local = self._motion_phase(np.asarray(t, dtype=float))
        A, ti = impulses(self.shaper, self.shaper_hz, self.shaper_zeta)
        Tb = T - ti[-1]  # the base motion, so that the shaped one ends at T
        s = ds = dds = 0.0
        for a, t0 in zip(A, ti, strict=True):
            si, dsi, ddsi = Profile(self.profile).evaluate((local - t0) / Tb)
            s, ds, dds = s + a * si, ds + a * dsi / Tb * T, dds + a * ddsi / Tb**2 * T**2
        sign = np.where(going, 1.0, -1.0)
        frac = np.where(going, s, 1.0 - s)
        delta = Xf - Xi
        X = Xi + frac[:, None] * delta
        Xd = (sign * ds / T)[:, None] * delta
        Xdd = (sign * dds / T**2)[:, None] * delta
        return X, Xd, Xdd

    def _motion_phase(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether each time is in a go motion (or its dwell), and the time since its motion began, s."""
        T, dw = self.duration, self.dwell_time
        phase = np.mod(t, self.cycle_time)
        going = phase < T + dw
        return going, np.where(going, phase, phase - (T + dw))

    def _arch_components(self, local: np.ndarray) -> tuple[np.ndarray, ...]:
        """Shaped ``h, ḣ T, ḧ T², v, v̇ T, v̈ T²`` of the arch at times ``local`` s since a motion began."""
        T = self.duration
        A, ti = impulses(self.shaper, self.shaper_hz, self.shaper_zeta)
        Tb = T - ti[-1]  # the base motion, so that the shaped one ends at T
        out = np.zeros((6, local.size))
        for a, t0 in zip(A, ti, strict=True):
            tau = (local - t0) / Tb
            base = (*Profile(self.profile).evaluate(tau),
                    *lift_profile(self.profile, self.lift_fraction, tau))
            for j, value in enumerate(base):
                out[j] += a * value * (T / Tb) ** (j % 3)
        return tuple(out)

    def _arch_cartesian(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`cartesian` of the arch (module docstring)."""
        Xi, Xf = self.endpoints()
        w, T = self.lift * self.up(), self.duration
        going, local = self._motion_phase(t)
        h, dh, ddh, v, dv, ddv = self._arch_components(local)
        sign = np.where(going, 1.0, -1.0)
        delta = Xf - Xi
        X = Xi + np.where(going, h, 1.0 - h)[:, None] * delta + v[:, None] * w
        Xd = (sign * dh / T)[:, None] * delta + (dv / T)[:, None] * w
        Xdd = (sign * ddh / T**2)[:, None] * delta + (ddv / T**2)[:, None] * w
        return X, Xd, Xdd

    def reference(self, robot, Ts: float) -> Reference:
        """Sample the cycle at ``T_s`` and map it to joint space on ``robot``.

        Parameters
        ----------
        robot : Robot
            The robot whose IGM and Jacobian map the path.
        Ts : float
            Sampling period, s.

        Returns
        -------
        Reference

        Raises
        ------
        KinematicsError
            If a sample is unreachable, singular, or has cond(J) above ``max_condition``; the
            message names the time and point.
        """
        traj = self.for_robot(robot)
        check_duration(traj.duration, Ts, "lengthen trajectory.motion_time (or lower trajectory.peak_g in "
                       "fixed_stroke mode)")
        n = int(round(traj.total_time / Ts))
        t = np.arange(n) * Ts
        X, Xd, Xdd = traj.cartesian(t)
        nj = robot.n_joints
        q, qd, qdd, cond = (np.empty((n, nj)), np.empty((n, nj)), np.empty((n, nj)), np.zeros(n))
        status = model.joint_reference_batch(robot.packed(), X, Xd, Xdd, q, qd, qdd, cond)
        worst = check_reachable(t, X, status, cond, robot, traj.max_condition)
        if traj.shaper == "none":
            analytic = traj.peak_acceleration_analytic / G_EARTH
        else:  # the shaped profile's peak, on a fine grid of one motion
            fine = traj.cartesian(np.linspace(0.0, traj.duration, 20001))[2]
            analytic = float(np.max(np.linalg.norm(fine, axis=1)) / G_EARTH)
        stops = traj.stop_windows()
        return Reference(
            t=t, X=X, Xd=Xd, Xdd=Xdd, q=q, qd=qd, qdd=qdd, stop_windows=stops,
            dwell_windows=np.column_stack([stops[:, 0], stops[:, 0] + traj.dwell_time]),
            cycle_time=traj.cycle_time, peak_g_requested=traj.peak_g,
            peak_g_sampled=float(np.max(np.linalg.norm(Xdd, axis=1)) / G_EARTH),
            peak_g_analytic=float(analytic), max_condition=float(cond[worst]))


def lift_profile(profile: str, fraction: float, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arch's vertical motion ``v, v', v''`` on normalised time ``tau`` (height ÷ lift).

    ``v(τ) = s(τ/f) − s((τ − 1 + f)/f)``: a rest-to-rest lift over ``[0, f]`` and descent over
    ``[1 − f, 1]`` with the profile ``s`` (clipped to [0, 1] outside), 1 in between.

    Parameters
    ----------
    profile : str
        Profile name (:data:`~pkmctl.trajectory.profiles.PROFILES`).
    fraction : float
        ``f`` in (0, 0.5], the share of the motion taken by the lift and by the descent.
    tau : array_like
        Normalised times of the motion.
    """
    p, tau = Profile(profile), np.asarray(tau, dtype=float)
    up, dup, ddup = p.evaluate(tau / fraction)
    dn, ddn, dddn = p.evaluate((tau - 1.0 + fraction) / fraction)
    return up - dn, (dup - ddn) / fraction, (ddup - dddn) / fraction**2


def _arch_acceleration2(profile: str, fraction: float, ratio: float, tau: np.ndarray) -> np.ndarray:
    """``ρ² h''(τ)² + v''(τ)²``: the squared normalised acceleration of the arch."""
    ddh = Profile(profile).evaluate(tau)[2]
    ddv = lift_profile(profile, fraction, tau)[2]
    return (ratio * ddh) ** 2 + ddv**2


@functools.lru_cache(maxsize=64)
def _arch_grid(profile: str, fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tau = np.linspace(0.0, 1.0, ARCH_GRID)
    return tau, Profile(profile).evaluate(tau)[2], lift_profile(profile, fraction, tau)[2]


@functools.lru_cache(maxsize=1024)
def arch_peak(profile: str, fraction: float, ratio: float) -> float:
    """``P(ρ) = max_τ √(ρ² h''(τ)² + v''(τ)²)``, the arch's peak acceleration × ``T²/H``.

    Computed to rounding: the maximum over :data:`ARCH_GRID` points, then each local maximum of the
    grid within 0.1 % of it zoomed five times (101 points each, the best neighbours kept), which
    locates every candidate maximum to below 1e-12 of the motion; at a smooth maximum the value is
    then exact to about 1e-16 relative. (The acceleration vanishes at both ends of the motion, so
    the maximum is interior.)

    Parameters
    ----------
    profile : str
        Profile name.
    fraction : float
        The lift's share of the motion time.
    ratio : float
        ``ρ = S/H``, stroke over lift.
    """
    tau, ddh, ddv = _arch_grid(profile, fraction)
    g2 = (ratio * ddh) ** 2 + ddv**2
    best = float(g2.max())
    peaks = (g2[1:-1] >= g2[:-2]) & (g2[1:-1] >= g2[2:]) & (g2[1:-1] >= (1.0 - 1e-3) * best)
    for k in 1 + np.flatnonzero(peaks):
        a, b = tau[max(k - 1, 0)], tau[min(k + 1, tau.size - 1)]
        for _ in range(5):
            x = np.linspace(a, b, 101)
            j = int(np.argmax(_arch_acceleration2(profile, fraction, ratio, x)))
            a, b = x[max(j - 1, 0)], x[min(j + 1, 100)]
        best = max(best, float(_arch_acceleration2(profile, fraction, ratio, np.array([0.5 * (a + b)]))[0]))
    return math.sqrt(best)


@functools.lru_cache(maxsize=1024)
def arch_ratio(profile: str, fraction: float, target: float) -> float:
    """The stroke-to-lift ratio ``ρ`` with ``P(ρ) = target`` (fixed-time arch), by Brent's method.

    Parameters
    ----------
    profile : str
        Profile name.
    fraction : float
        The lift's share of the motion time.
    target : float
        ``a_max T²/H``; must exceed ``P(0)``, the lift alone.
    """
    c = Profile(profile).peak_acceleration
    hi = target / c  # P(ρ) ≥ ρ c: the horizontal motion alone
    return brentq(lambda r: arch_peak(profile, fraction, r) - target, 0.0, hi, xtol=1e-15, rtol=1e-15)


def _arch_vertical_axis(traj: PickAndPlace, robot) -> int:
    """The index of the robot's vertical axis, after checking that the arch can be drawn on it."""
    if getattr(getattr(robot, "dynamics", None), "plane", "vertical") == "horizontal":
        raise ScenarioError(f"trajectory.path = \"arch\" lifts along the vertical, but this {robot.kind} "
                            "moves in a horizontal plane (no vertical axis in its task space): use "
                            "trajectory.path = \"segment\" or robot.plane = \"vertical\"")
    axis = int(robot.vertical_axis)
    Xi, Xf = traj.endpoints()
    chord = (Xf - Xi) / np.linalg.norm(Xf - Xi)
    if abs(chord[axis]) > 1e-12:
        raise ScenarioError(f"trajectory.path = \"arch\" travels horizontally, but "
                            f"trajectory.direction_deg = {traj.direction_deg:g} tilts the chord out of the "
                            f"horizontal on this {robot.kind} (axis {robot.axes[axis]} is vertical): "
                            "use 0 or 180")
    return axis


