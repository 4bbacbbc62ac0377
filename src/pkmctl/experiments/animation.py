"""The report's animation: PD and Dual Mode side by side at 20 G on the flexible robot, error magnified.

Runs the Table 4 scenarios (``table4_pd``, ``table4_dm``: high-gain observer, Table 3 gains) on the
flexible plant (Section 7 of the paper: a compliant transmission between each motor and its arm)
for one go–dwell–return–dwell cycle, and draws both side by side with :func:`pkmctl.animate.animate`
(Par2's sketch at its true joints, the reference path, the platform at ``X_d + k·(X − X_d)``, the
torques as bars, the supervisor's verdict). The magnification ``k`` is chosen from the runs
themselves (:func:`magnification`): the largest residual platform oscillation in a dwell
(:func:`pkmctl.metrics.run_metrics`, ``residual_oscillation``) is drawn as a tenth of the stroke.

Writes ``animation.md`` (the report's section) and ``animation_pd_dm_20G.gif``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pkmctl.experiments import paper_scenario

__all__ = [
    "DRAWN_FRACTION", "FPS", "GIF", "SCENARIOS", "SETTINGS", "SLOWDOWN", "magnification", "nice_below",
    "reproduce"
]

SCENARIOS = {"PD": "table4_pd", "DM": "table4_dm"}
"""Column title → shipped scenario."""

SETTINGS = ['plant.model="flexible"', "trajectory.peak_g=20", "trajectory.cycles=1"]
"""Overrides of both scenarios: the flexible plant, 20 G, one cycle."""

DRAWN_FRACTION = 0.1
"""The largest residual oscillation (peak to peak) is drawn as this fraction of the stroke."""

SLOWDOWN = 20.0
"""Run time slowed down this many times: a 25 Hz ringing is drawn at 1.25 Hz."""

FPS = 20
"""Frames per second of the GIF."""

GIF = "animation_pd_dm_20G.gif"


def nice_below(value: float) -> float:
    """The largest of 1, 2, 5 × 10ⁿ not above ``value`` (> 0): a magnification easy to read.

    Parameters
    ----------
    value : float
        A positive number (a magnification, dimensionless).
    """
    exponent = math.floor(math.log10(value))
    return max(m * 10.0 ** exponent for m in (1, 2, 5) if m * 10.0 ** exponent <= value * (1 + 1e-12))


def magnification(runs: dict, fraction: float = DRAWN_FRACTION) -> float:
    """The error magnification ``k`` that draws the largest residual oscillation as ``fraction`` of
    the stroke, rounded down to 1, 2 or 5 × 10ⁿ (at least 1).

    Parameters
    ----------
    runs : dict of str to Run
        The runs drawn (flexible plant: their metrics hold ``residual_oscillation``).
    fraction : float
        Drawn peak-to-peak oscillation over the stroke ``‖X_d(end of the go) − X_d(0)‖``.
    """
    first = next(iter(runs.values()))
    X_d = first["X_d"]
    stroke = float(np.max(np.linalg.norm(X_d - X_d[0], axis=1)))
    ptp = max(_largest_ringing_mm(run) for run in runs.values()) * 1e-3
    return max(1.0, nice_below(fraction * stroke / ptp)) if ptp > 0 else 1.0


def _largest_ringing_mm(run) -> float:
    """Largest peak-to-peak residual platform oscillation of ``run`` over its axes, mm."""
    vib = run.metrics()["residual_oscillation"]
    return max(v["peak_to_peak"] for k, v in vib.items() if k.startswith("platform_"))


def _section(runs: dict, k: float, gif: Path) -> str:
    rows = []
    for label, run in runs.items():
        vib = run.metrics()["residual_oscillation"]
        axes = [a for a in vib if a.startswith("platform_")]
        cells = ", ".join(f"{a.removeprefix('platform_').removesuffix('_mm')} "
                          f"{vib[a]['peak_to_peak']:.2f} mm at {vib[a]['dominant_hz']:.1f} Hz" for a in axes)
        rows.append(f"- **{label}**: residual platform oscillation in the dwells (peak to peak) {cells}.")
    plant = next(iter(runs.values())).meta.get("plant", "flexible")
    return "\n".join([
        "# Animation: PD and DM at 20 G on the flexible robot\n",
        f"The Table 4 runs (high-gain observer, Table 3 gains) on the {plant} plant, one cycle at 20 G, "
        f"drawn {SLOWDOWN:g} times slower than real time. Par2 is drawn at its true joints; the red dot "
        f"is the platform at X_d + {k:g}·(X − X_d): the tracking error magnified {k:g} times, so the "
        "ringing at the stop points (the dwells) becomes a visible loop around the reference (+). "
        "The bars are the applied torques against ±τ_max. The magnification draws the largest "
        f"residual oscillation of the two runs as {DRAWN_FRACTION:g} of the stroke.\n",
        *rows, "",
        f"![PD (left) and DM (right) at 20 G on the flexible robot, tracking error magnified {k:g} times]"
        f"({gif.name})\n",
    ])


def reproduce(out: Path, progress=None) -> list[Path]:
    """Simulate PD and DM on the flexible robot at 20 G and write the animation and its section.

    Parameters
    ----------
    out : Path
        Output folder (exists).
    progress : callable, optional
        ``progress(description)``, called twice (simulating, drawing).

    Returns
    -------
    list of Path
        ``animation_pd_dm_20G.gif`` and ``animation.md``.
    """
    from pkmctl.animate import animate
    from pkmctl.loop import run_batch

    if progress:
        progress("animation: PD and DM on the flexible robot at 20 G")
    results = run_batch([paper_scenario(name, SETTINGS) for name in SCENARIOS.values()])
    for label, result in zip(SCENARIOS, results, strict=True):
        if isinstance(result, Exception):
            raise RuntimeError(f"animation: the {label} run failed: {result}") from result
    runs = dict(zip(SCENARIOS, results, strict=True))
    k = magnification(runs)
    if progress:
        progress(f"animation: drawing, error ×{k:g}")
    gif = animate(runs, out / GIF, magnify=k, fps=FPS, slowdown=SLOWDOWN)
    md = out / "animation.md"
    md.write_text(_section(runs, k, gif), encoding="utf-8")
    return [gif, md]
