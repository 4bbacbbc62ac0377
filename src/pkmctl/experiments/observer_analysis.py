"""The observer designer's chart: frequency responses and velocity error against encoder resolution.

For the paper's three observers and the two baselines (finite difference, steady-state Kalman):

* gain and phase lag of the position → velocity-estimate response relative to the ideal
  differentiator, over frequency and at the frequencies of the paper's moves;
* RMS and peak velocity-estimation error on the 15 G and 20 G references quantized at encoder
  resolutions from 512 to 2^20 counts per motor revolution (8192 on Par2), fed open loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pkmctl.analysis.observers import frequency_response, resolution_study
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import figure_links
from pkmctl.observers import FiniteDifference, Kalman
from pkmctl.output import markdown_table, write_json
from pkmctl.plotting import save_figure, subplots
from pkmctl.trajectory import sample_reference

__all__ = ["COUNTS", "move_frequencies", "observers", "reproduce"]

COUNTS = [2**k for k in range(9, 21)]


def observers() -> dict:
    """The compared observers with the paper's gains, by label."""
    obs = {label: paper_scenario(f"table6_{label.lower()}").observer for label in ("ABG", "LL", "HGO")}
    obs["FD"] = FiniteDifference()
    obs["KF"] = Kalman()
    return obs


def move_frequencies(traj) -> dict[str, float]:
    """Characteristic frequencies of a pick-and-place move, Hz.

    Parameters
    ----------
    traj : Trajectory
        The move (its cycle time and motion duration, s).
    """
    return {"cycle": 1 / traj.cycle_time, "motion (1/T)": 1 / traj.duration,
            "2nd harmonic (2/T)": 2 / traj.duration, "3rd harmonic (3/T)": 3 / traj.duration}


def _frequency_figure(freq: dict, at: np.ndarray, out: Path) -> list[Path]:
    fig, (a1, a2) = subplots(2, 1, figsize=(9, 7), sharex=True)
    for label, r in freq.items():
        a1.semilogx(r["freq_hz"], r["gain"], label=label)
        a2.semilogx(r["freq_hz"], r["phase_lag_deg"], label=label)
    for ax in (a1, a2):
        for f in at:
            ax.axvline(f, color="0.8", lw=0.8)
        ax.grid(alpha=0.3, which="both")
    a1.axhline(1.0, color="k", lw=0.8)
    a1.set(ylabel="|Ĥ(jω)| / ω [–] (1 = ideal)",
           title="Position → velocity estimate against the ideal differentiator jω")
    a2.set(xlabel="frequency [Hz] (grey: frequencies of the 15 G and 20 G moves)",
           ylabel="phase lag [deg]")
    a1.legend(fontsize=8)
    return save_figure(fig, out / "observers_frequency_response")


def _resolution_figure(res: dict, out: Path) -> list[Path]:
    fig, axes = subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (g, by_obs) in zip(axes, res.items(), strict=True):
        for label, r in by_obs.items():
            ax.loglog(r["counts"], r["rms_percent"], "o-", ms=3, label=label)
        ax.axvline(8192, color="r", ls=":", label="Par2 (8192 counts/rev)")
        ax.set(xlabel="encoder resolution [counts per motor revolution] (21:1 gear)",
               title=f"{g} reference, open loop")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("RMS velocity error [% of amplitude]")
    axes[0].legend(fontsize=8)
    return save_figure(fig, out / "observers_error_vs_resolution")


def reproduce(out: Path, progress=None) -> list[Path]:
    """Write ``observers.md``, ``observers.json`` and the two figures into ``out``.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        ``progress(description)``, called before each stage (None: silent).
    """
    sc15 = paper_scenario("table6_hgo")
    sc20 = paper_scenario("table4_dm")
    robot, Ts = sc15.robot.robot(), sc15.simulation.Ts
    obs = observers()
    if progress:
        progress("Observers: frequency responses")
    grid = np.geomspace(0.5, 900.0, 45)
    marks = {**{f"15 G {k}": v for k, v in move_frequencies(sc15.trajectory).items()},
             **{f"20 G {k}": v for k, v in move_frequencies(sc20.trajectory).items()}}
    at = np.array(sorted(set(round(v, 9) for v in marks.values())))
    freq = {label: frequency_response(o, robot, Ts, grid) for label, o in obs.items()}
    points = {label: frequency_response(o, robot, Ts, at) for label, o in obs.items()}
    if progress:
        progress("Observers: encoder resolution study")
    refs = {g: sample_reference(sc.trajectory, robot, Ts) for g, sc in (("15G", sc15), ("20G", sc20))}
    res = {g: {label: resolution_study(o, robot, ref, Ts, COUNTS, sc15.robot.gear_ratio)
               for label, o in obs.items()} for g, ref in refs.items()}

    figs = _frequency_figure(freq, at, out) + _resolution_figure(res, out)
    rows = [[label] + [f"{points[label]['gain'][i]:.4f} / {points[label]['phase_lag_deg'][i]:.2f}°"
                       for i in range(at.size)] for label in obs]
    i8192 = COUNTS.index(8192)
    res_rows = [[label] + [f"{res[g][label]['rms_percent'][k]:.3g}" for k in (0, 2, i8192, len(COUNTS) - 1)
                           for g in ("15G", "20G")] for label in obs]
    doc = ["# Velocity observers compared (section 4)\n",
           "Gain |Ĥ|/ω and phase lag of each observer against the ideal differentiator, measured on the "
           "compiled observers by sinusoidal steady state (the HGO about a static equilibrium with its "
           "holding torque). The paper's 15 G and 20 G moves have the same timing (fixed motion time "
           f"{sc15.trajectory.duration:g} s), so their frequencies coincide: "
           + ", ".join(f"{f:g} Hz" for f in at) + ".\n",
           markdown_table(["observer"] + [f"{f:g} Hz" for f in at], rows),
           "RMS velocity-estimation error (% of the velocity amplitude) on the references quantized at "
           "several encoder resolutions, fed open loop (the HGO with the full-model torque along the "
           "reference; its floor is its simplified model's error, not quantization):\n",
           markdown_table(["observer"] + [f"{COUNTS[k]} counts, {g}" for k in (0, 2, i8192, len(COUNTS) - 1)
                                          for g in ("15G", "20G")], res_rows),
           figure_links(figs, {"observers_frequency_response": "Observer frequency responses",
                               "observers_error_vs_resolution": "Velocity error against encoder resolution"})]
    written = [out / "observers.md"]
    written[0].write_text("\n".join(doc), encoding="utf-8")
    to_json = {"frequency_response": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.items()}
                                      for k, v in freq.items()},
               "at_move_frequencies": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.items()}
                                       for k, v in points.items()},
               "move_frequencies_hz": marks, "resolution_study": res}
    written.append(write_json(out / "observers.json", to_json))
    return written + figs
