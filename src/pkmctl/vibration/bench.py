r"""The paper's section 7.2 test bench: the patched arm clamped on a base, H∞ loop shaping with and
without anti-windup, under an initial displacement field and a white-noise force (Figures 29–30).

**The bench** (:class:`Bench`): one arm clamped at its hub (:mod:`pkmctl.plant.clamped_arm`), its
patch pair behind the ±10 V → 0–400 V amplifier, the accelerometer at its tip read as the robot's
loop reads it (white noise, clipped to its range: :func:`pkmctl.plant.auxiliary.read_aux`), sampled
at 2 kHz. The two inputs of the paper's scheme (Figure 29) make two tests:

* **release** (:func:`release`): the arm starts at rest in the static deflection under a tip force
  (the initial displacement field ``F(t)``, scaled to a tip deflection ``δ₀``) and is let go, under a
  weak white tip force (open-loop stationary RMS tip deflection ``noise_fraction·δ₀``);
* **white force** (:func:`forced`): from rest, a white tip force ``w(t)``, held over each period
  (Gaussian, seeded), scaled by its open-loop stationary RMS tip deflection (the discrete Lyapunov
  equation of the arm, :meth:`Bench.force_per_rms`).

**The loop** (:func:`bench_loop`, compiled): each period, the accelerometer is read, the
controller (:func:`pkmctl.control.anti_windup.loop_shaping_step`, observer-form anti-windup on or
off) gives the amplifier's input, clipped to ±10 V by the amplifier, held for the period; the arm
advances by its exact zero-order-hold model. No controller: the amplifier stays at its bias.

**Identification and design, on the bench** (:func:`identify`, :func:`design`), as the paper
did: a periodic PRBS into the amplifier, the tip accelerometer out, a reduced model (one mode and
one real pole, strictly proper) fitted in a band around the first mode
(:func:`pkmctl.vibration.reduced_model.identify`); then the discrete Glover–McFarlane design of the
robot's piezo loop on it (:func:`pkmctl.vibration.piezo_damping.design_on`), its band-pass weight
scaled so that the shaped plant peaks at ``shaped_peak`` at the mode (so the loop, like the
patches, is specified relative to the measured plant: a stronger patch gets a proportionally lower
controller gain), verified on its model and, here, on the bench's true model too.

**Metrics** (:func:`metrics`): the settling time of the tip deflection into ``±band`` of its peak
(the initial deflection, in a release test), its RMS and the accelerometer's, the time the amplifier
is saturated and its peak output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla

from pkmctl.compiler import kernel
from pkmctl.control.anti_windup import controller_offsets, loop_shaping_step, pack_controller, settling_time
from pkmctl.control.glover_mcfarlane import LoopShapingDesign
from pkmctl.errors import SynthesisError
from pkmctl.lti import StateSpace, closed_loop_poles, modal_damping
from pkmctl.plant.auxiliary import read_aux
from pkmctl.plant.clamped_arm import ClampedArm
from pkmctl.plant.piezo import AmplifierPacked, amplifier_output
from pkmctl.vibration import reduced_model as rm
from pkmctl.vibration.identification import Experiment
from pkmctl.vibration.piezo_damping import checked, design_on, peak_mode_hz

__all__ = ["CONTROLLERS", "Bench", "BenchDesign", "bench_loop", "design", "forced", "identify", "metrics",
           "release"]

CONTROLLERS = {"no control": (False, False), "H∞, no anti-windup": (True, False),
               "H∞, anti-windup": (True, True)}
"""The three controllers the bench compares, in the tables' order: (the loop runs, its anti-windup is on)."""

SHAPED_PEAK = 10.0
"""Default gain of the shaped plant at the identified mode (dimensionless): the loop's weight."""

LOG = ("tip_m", "accelerometer_m_s2", "amplifier_input_V", "amplifier_output_V")
"""The columns :func:`bench_loop` logs each period."""


@kernel
def bench_loop(A, Bu, Bw, cy, ctip, x, w, e, aux, ap, cp, cs, active, log):
    """Run the bench for ``w.shape[0]`` periods (module docstring); fill ``log`` (:data:`LOG` columns).

    Parameters
    ----------
    A, Bu, Bw : ndarray
        The arm's zero-order-hold model: state matrix, amplifier-input column (per V), tip-force
        column (per N).
    cy, ctip : ndarray
        Rows giving the accelerometer's filtered reading (m/s²) and the tip deflection (m).
    x : ndarray
        State, m / m/s / V / m/s²; advanced in place.
    w : ndarray
        Tip force of each period, N.
    e : ndarray
        Voltage added to the controller's output each period (an identification excitation), V.
    aux : ndarray
        The accelerometer's channel vector (:meth:`pkmctl.plant.accelerometer.Accelerometer.channels`):
        its noise generator advances.
    ap : ndarray
        The amplifier's packed parameters (:meth:`pkmctl.plant.piezo.Amplifier.packed`).
    cp, cs : ndarray
        The controller's packed parameters and state (:func:`pkmctl.control.anti_windup.
        pack_controller`); ``cs`` is advanced.
    active : int
        1: the controller runs; 0: only ``e`` drives the amplifier.
    log : ndarray
        Output, ``(periods, 4)``.
    """
    n = x.shape[0]
    xn = np.empty(n)
    yk = np.empty(1)
    uk = np.zeros(1)
    vmax = ap[AmplifierPacked.V_IN_MAX]
    amp = n - 2
    for k in range(w.shape[0]):
        tip = 0.0
        acc = 0.0
        for i in range(n):
            tip += ctip[i] * x[i]
            acc += cy[i] * x[i]
        yk[0] = read_aux(aux, 0, acc)
        u = e[k]
        if active:
            loop_shaping_step(cp, cs, yk, uk)
            u += uk[0]
        v = min(max(u, -vmax), vmax)
        log[k, 0] = tip
        log[k, 1] = yk[0]
        log[k, 2] = v
        log[k, 3] = amplifier_output(ap, 0, x[amp])
        for i in range(n):
            s = Bu[i] * v + Bw[i] * w[k]
            for j in range(n):
                s += A[i, j] * x[j]
            xn[i] = s
        for i in range(n):
            x[i] = xn[i]


@dataclass(frozen=True)
class Bench:
    """The bench of the module docstring: the clamped arm sampled at ``Ts``.

    Parameters
    ----------
    arm : ClampedArm
        The clamped arm with its patches, amplifier and accelerometer.
    Ts : float
        Sampling period, s.
    """

    arm: ClampedArm
    Ts: float = 0.5e-3
    model: StateSpace = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"the sampling period must be positive, got {self.Ts!r}")
        object.__setattr__(self, "model", self.arm.discrete(self.Ts))

    def periods(self, duration: float) -> int:
        """Periods in ``duration`` s.

        Parameters
        ----------
        duration : float
            Run duration (s), positive and finite.
        """
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"a run's duration must be positive, got {duration!r}")
        return int(round(duration / self.Ts))

    def force_per_rms(self) -> float:
        """Standard deviation of the held tip force (N) per metre of open-loop stationary RMS tip
        deflection (the discrete Lyapunov equation of the arm under the held force)."""
        G, k = self.model, 2 * self.arm.r  # the force drives only the beam's states, the tip reads only them
        bw = G.B[:k, 1:2]
        P = sla.solve_discrete_lyapunov(G.A[:k, :k], bw @ bw.T)
        return 1.0 / math.sqrt(float(G.C[1, :k] @ P @ G.C[1, :k]))

    def white_force(self, rms: float, periods: int, seed: int) -> np.ndarray:
        """A white tip force, N per period, whose open-loop stationary RMS tip deflection is ``rms`` m.

        Parameters
        ----------
        rms : float
            Open-loop stationary RMS tip deflection the force produces (m).
        periods : int
            Number of samples.
        seed : int
            Seed of the random generator.
        """
        return rms * self.force_per_rms() * np.random.default_rng(seed).standard_normal(periods)


@dataclass(frozen=True)
class BenchDesign:
    """The loop identified and designed on the bench.

    Parameters
    ----------
    fit : ModalFit
        The identified reduced model, V → m/s².
    u, y : ndarray
        The identification record: amplifier input (V), accelerometer (m/s², mean removed).
    design : LoopShapingDesign
        The discrete Glover–McFarlane design on ``fit``.
    weight_gain : float
        The band-pass weight's gain at the mode, V/(m/s²).
    """

    fit: rm.ModalFit
    u: np.ndarray
    y: np.ndarray
    design: LoopShapingDesign
    weight_gain: float

    @property
    def mode_hz(self) -> float:
        """The identified mode, Hz."""
        return peak_mode_hz(self.fit)

    def on_bench(self, bench: Bench) -> dict:
        """The loop on the bench's true model (no saturation): stable, spectral radius, and the
        closed-loop frequencies (Hz) and damping ratios of its lightest modes.

        Parameters
        ----------
        bench : Bench
            The bench whose true discrete model closes the loop with the design's gain.
        """
        G = bench.model
        plant = StateSpace(G.A, G.B[:, :1], G.C[:1], G.D[:1, :1], G.dt)
        poles = closed_loop_poles(plant, self.design.K)
        f, z = modal_damping(poles, G.dt)
        lowest = np.argsort(z)[:3]
        return {"stable": bool(np.max(np.abs(poles)) < 1.0), "spectral_radius": float(np.max(np.abs(poles))),
                "modes_hz": f[lowest].tolist(), "damping": z[lowest].tolist()}


def _controller(d: BenchDesign | None, anti_windup: bool, amplifier):
    """The packed controller, its state and whether it runs (no loop: an empty controller, not run)."""
    if d is None:
        return np.zeros(controller_offsets(0, 1, 1)["end"]), np.zeros(1), 0
    cp, cs = pack_controller(d.design, amplifier.input_limit, anti_windup=anti_windup)
    return cp, cs, 1


def _simulate(bench: Bench, x0, w, e, d: BenchDesign | None, anti_windup: bool, seed: int) -> np.ndarray:
    arm, G = bench.arm, bench.model
    amp = arm.patches.amplifier
    acc = replace(arm.accelerometer, seed=seed)
    cp, cs, active = _controller(d, anti_windup, amp)
    log = np.empty((w.size, len(LOG)))
    bench_loop(np.ascontiguousarray(G.A), np.ascontiguousarray(G.B[:, 0]), np.ascontiguousarray(G.B[:, 1]),
               np.ascontiguousarray(G.C[0]), np.ascontiguousarray(G.C[1]), np.array(x0, dtype=float),
               np.ascontiguousarray(w, dtype=float), np.ascontiguousarray(e, dtype=float), acc.channels(1),
               amp.packed(bench.Ts), cp, cs, active, log)
    return log


IDENTIFICATION = Experiment(amplitude=3.0, n_modes=1, band_hz=(20.0, 300.0))
"""The bench's identification: a 3 V periodic PRBS, one mode and one real pole fitted in 20–300 Hz."""


def identify(bench: Bench, experiment: Experiment = IDENTIFICATION, seed: int = 0
             ) -> tuple[rm.ModalFit, np.ndarray, np.ndarray]:
    """The identification experiment on the bench (module docstring): ``(fit, u, y)``.

    Parameters
    ----------
    bench : Bench
        The bench (the arm at rest, no disturbance force, the accelerometer's noise on).
    experiment : Experiment
        The excitation (PRBS or chirp, V at the amplifier's input) and the fit's modes and band.
    seed : int
        Seed of the accelerometer's noise.
    """
    fs = 1.0 / bench.Ts
    v, period = experiment.excitation(fs)
    log = _simulate(bench, np.zeros(bench.model.n_states), np.zeros(v.size), v, None, False, seed)
    y = log[:, 1] - log[period:, 1].mean()
    fit = rm.identify(v, y, fs, experiment.n_modes, period=period, band_hz=experiment.band_hz, n_real=1,
                      feedthrough=False)
    return fit, v, y


def design(bench: Bench, shaped_peak: float = SHAPED_PEAK, margin: float = 0.3, weight_zeta: float = 0.7,
           experiment: Experiment | None = None, identified=None) -> BenchDesign:
    """Identify the bench's reduced model and design the H∞ loop on it (module docstring).

    Parameters
    ----------
    bench : Bench
        The bench.
    shaped_peak : float
        Gain of the shaped plant ``W_1 G`` at the identified mode (dimensionless): sets the weight.
    margin : float
        ``γ = (1 + margin) γ_min``.
    weight_zeta : float
        Damping of the band-pass weight.
    experiment : Experiment, optional
        The identification experiment (default :data:`IDENTIFICATION`).
    identified : tuple, optional
        ``(fit, u, y)`` of an identification already run on this bench (:func:`identify`).

    Raises
    ------
    SynthesisError
        If the design fails its verification on its model or destabilises the bench's true model.
    """
    fit, u, y = identified if identified is not None else identify(bench, experiment or IDENTIFICATION)
    gain = shaped_peak / float(np.abs(fit.freqresp([peak_mode_hz(fit)]))[0])
    d = checked(design_on(fit, bench.Ts, gain, weight_zeta, margin), "on the bench")
    out = BenchDesign(fit, u, y, d, gain)
    if not out.on_bench(bench)["stable"]:
        raise SynthesisError("the loop-shaping design destabilises the bench's arm (its unmodelled modes)")
    return out


def _signals(bench: Bench, log: np.ndarray) -> dict[str, np.ndarray]:
    return {"t": np.arange(log.shape[0]) * bench.Ts, **{name: log[:, i].copy() for i, name in enumerate(LOG)}}


def release(bench: Bench, deflection: float, d: BenchDesign | None, anti_windup: bool = True, seed: int = 0,
            duration: float = 0.5, noise_fraction: float = 0.01) -> dict[str, np.ndarray]:
    """The release test: from rest in the initial field of tip deflection ``deflection`` m, under a weak
    white force (module docstring).

    Parameters
    ----------
    bench : Bench
        The bench.
    deflection : float
        Initial tip deflection ``δ₀``, m.
    d : BenchDesign or None
        The loop; None: no control (the amplifier at its bias).
    anti_windup : bool
        The observer-form anti-windup on or off.
    seed : int
        Seed of the white force and of the accelerometer's noise.
    duration : float
        Length of the run, s.
    noise_fraction : float
        The white force's open-loop stationary RMS tip deflection, as a fraction of ``δ₀``.

    Returns
    -------
    dict of ndarray
        ``"t"`` (s) and the :data:`LOG` columns.
    """
    if not (math.isfinite(deflection) and deflection > 0):
        raise ValueError(f"the initial deflection must be positive, got {deflection!r}")
    w = bench.white_force(noise_fraction * deflection, bench.periods(duration), seed)
    x0 = bench.arm.initial_state(deflection)
    return _signals(bench, _simulate(bench, x0, w, np.zeros(w.size), d, anti_windup, seed + 1))


def forced(bench: Bench, rms: float, d: BenchDesign | None, anti_windup: bool = True, seed: int = 0,
           duration: float = 2.0) -> dict[str, np.ndarray]:
    """The white-force test: from rest, a white tip force whose open-loop stationary RMS tip deflection
    is ``rms`` m (module docstring).

    Parameters
    ----------
    bench : Bench
        The bench.
    rms : float
        The white force's open-loop stationary RMS tip deflection, m.
    d : BenchDesign or None
        The loop; None: no control.
    anti_windup : bool
        The observer-form anti-windup on or off.
    seed : int
        Seed of the white force and of the accelerometer's noise.
    duration : float
        Length of the run, s.

    Returns
    -------
    dict of ndarray
        ``"t"`` (s) and the :data:`LOG` columns.
    """
    if not (math.isfinite(rms) and rms > 0):
        raise ValueError(f"the white force's RMS deflection must be positive, got {rms!r}")
    w = bench.white_force(rms, bench.periods(duration), seed)
    x0 = np.zeros(bench.model.n_states)
    return _signals(bench, _simulate(bench, x0, w, np.zeros(w.size), d, anti_windup, seed + 1))


def metrics(bench: Bench, signals: dict, band: float = 0.05, skip: float = 0.0) -> dict:
    """The bench's metrics of one run (module docstring).

    Parameters
    ----------
    bench : Bench
        The bench (its amplifier and accelerometer).
    signals : dict
        A :func:`release` or :func:`forced` run's signals.
    band : float
        Settling band, as a fraction of the peak tip deflection (the initial one in a release test).
    skip : float
        Time left out of the RMS at the start (a forced test's transient), s.

    Returns
    -------
    dict
        ``settling_s`` (into the band, :func:`pkmctl.control.anti_windup.settling_time`; None if still
        outside it at the end), ``rms_tip_mm`` and ``rms_accel_m_s2`` (after ``skip``),
        ``saturated_s`` (time at the amplifier's input limit), ``saturated_fraction``,
        ``peak_amplifier_V`` (largest output departure from the bias), ``peak_accel_m_s2`` and
        ``accel_clipped`` (periods read at the accelerometer's range).
    """
    tip, acc = signals["tip_m"], signals["accelerometer_m_s2"]
    amp, rng = bench.arm.patches.amplifier, bench.arm.accelerometer.range
    settle = settling_time(tip, bench.Ts, band)
    late = signals["t"] >= skip - 1e-12
    saturated = np.abs(signals["amplifier_input_V"]) >= amp.v_in_max * (1 - 1e-12)
    return {"settling_s": settle if settle < tip.size * bench.Ts - 1e-12 else None,
            "rms_tip_mm": 1e3 * float(np.sqrt(np.mean(tip[late] ** 2))),
            "rms_accel_m_s2": float(np.sqrt(np.mean(acc[late] ** 2))),
            "saturated_s": float(np.sum(saturated) * bench.Ts),
            "saturated_fraction": float(np.mean(saturated)),
            "peak_amplifier_V": float(np.max(np.abs(signals["amplifier_output_V"] - amp.bias))),
            "peak_accel_m_s2": float(np.max(np.abs(acc))),
            "accel_clipped": int(np.sum(np.abs(acc) >= rng * (1 - 1e-12)))}
