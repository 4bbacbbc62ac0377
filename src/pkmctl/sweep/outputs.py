"""The outputs of a sweep: ``sweep.parquet`` (one row per point), ``summary.md`` and the plots.

Each plot shows the headline metrics against one numeric swept parameter, with one series per
value of another swept parameter when it has few values (a kind, a grid axis), so that the effect
of both is visible; axes are labelled with the parameters' and metrics' units.
"""

from __future__ import annotations

import math
import os
import re
import threading
from pathlib import Path

__all__ = [
    "HEADLINE", "MAX_SERIES", "consolidate", "frame_of", "plot_metrics", "prepare_outputs", "write_summary"
]

HEADLINE = {
    "measured.rms_mm.x": "RMS error x [mm]",
    "measured.rms_mm.z": "RMS error z [mm]",
    "measured.error_peaks_mm.x[1]": "max error x [mm]",
    "measured.stop_point_errors_mm.x[1]": "stop-point error x [mm]",
    "peak_abs_torque_Nm[0]": "peak |τ_1| [N·m]",
    "velocity_estimation.peak_percent[0]": "peak velocity error, motor 1 [%]",
}
"""Metrics plotted against each swept parameter (every metric is in the Parquet file)."""

MAX_SERIES = 8
"""A second swept parameter with at most this many values is drawn as one series per value."""


def prepare_outputs() -> threading.Thread:
    """Import, in a thread of its own, the libraries the outputs need (pandas, PyArrow, Matplotlib:
    most of a second), while the sweep's runs go on in other processes; the outputs then start at once.

    Returns
    -------
    threading.Thread
        The importing thread (a daemon: it never holds the sweep's end).
    """
    def load():
        import pandas  # noqa: F401
        import pyarrow.parquet  # noqa: F401

        import pkmctl.plotting  # noqa: F401

    thread = threading.Thread(target=load, name="pkmctl-sweep-outputs", daemon=True)
    thread.start()
    return thread


def frame_of(rows: list[dict]):
    """Rows as a DataFrame sorted by run id.

    Parameters
    ----------
    rows : list of dict
        The sweep's rows (:func:`~pkmctl.sweep.runs.row_of`), each with a ``run_id``.
    """
    import pandas as pd

    frame = pd.DataFrame(rows)
    return frame.sort_values("run_id").reset_index(drop=True) if len(frame) else frame


def consolidate(frame, spec, base: dict, out: Path) -> list[Path]:
    """Write ``sweep.parquet``, ``summary.md`` and the plots; returns the files.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per point (:func:`frame_of`).
    spec : SweepSpec
        The sweep (its keys choose the plots).
    base : dict
        Base scenario data (gives the swept keys' units).
    out : Path
        The sweep's folder.
    """
    path = out / "sweep.parquet"
    tmp = out / "sweep.parquet.part"
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return [path, write_summary(frame, spec, out / "summary.md"), *plot_metrics(frame, spec, base, out)]


def write_summary(frame, spec, path: Path) -> Path:
    """Counts by status and statistics of the headline metrics.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per point, with ``status`` and ``error`` columns.
    spec : SweepSpec
        The sweep (its keys are listed).
    path : Path
        The Markdown file, written atomically.
    """
    from pkmctl.output import markdown_table

    ok = frame[frame["status"] == "ok"]
    lines = ["# Sweep summary\n", f"{len(frame)} runs: " + ", ".join(
        f"{n} {s}" for s, n in frame["status"].value_counts().items()) + ".\n",
        "Swept: " + ", ".join(spec.keys()) + ".\n"]
    rows = []
    for col, label in HEADLINE.items():
        if col in ok and len(ok):
            v = ok[col].astype(float)
            spread = f"{v.std():.4g}" if len(v) > 1 else "— (one run)"
            rows.append([label, f"{v.mean():.4g}", spread, f"{v.min():.4g}", f"{v.max():.4g}"])
    if rows:
        lines.append(markdown_table(["metric", "mean", "std", "min", "max"], rows))
    bad = frame[frame["status"] != "ok"].head(10)
    if len(bad):
        lines.append("First failed runs:\n")
        lines += [f"- run {int(r.run_id)}: {r.status}: {r.error}" for r in bad.itertuples()]
    tmp = path.with_name(path.name + ".part")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def _label(key: str, base: dict) -> str:
    from pkmctl.scenario import unit_of

    unit = unit_of(key, base)
    return f"{key} [{unit}]" if unit else key


def _series(frame, spec, key: str) -> str | None:
    """Another swept key with few values, to draw one series per value (None: one series)."""
    for other in spec.keys():
        if other != key and other in frame and frame[other].nunique() <= MAX_SERIES:
            return other
    return None


SCILIMITS = (-2, 4)
"""Tick labels beyond 10⁻² and 10⁴ are scaled by a power of ten shown at the axis' end, so that none
is wider than five characters and the fixed margins of :func:`_margins` hold them."""


def _margins(fig, rows: int) -> None:
    """Fixed margins for a grid of ``rows`` × 3 panels 4 × 3.2 in each: room for the tick labels, the
    axis labels and the title, without the extra draw a tight layout takes (the end of every sweep
    waits for this figure)."""
    height = 3.2 * rows
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.55 / height, top=1 - 0.5 / height,
                        wspace=0.3, hspace=0.9 / 3.2)


def plot_metrics(frame, spec, base: dict, out: Path) -> list[Path]:
    """One figure per swept numeric parameter: every headline metric against it.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per point; only the ``ok`` rows are plotted.
    spec : SweepSpec
        The sweep (its keys are the abscissas and the series).
    base : dict
        Base scenario data (gives the axis units).
    out : Path
        Folder of the figures (``metrics_vs_KEY``).
    """
    from pandas.api.types import is_numeric_dtype

    from pkmctl.plotting import save_figure, subplots

    ok = frame[frame["status"] == "ok"]
    metrics = [c for c in HEADLINE if c in ok]
    files = []
    for key in spec.keys():
        if key not in ok or not metrics or not is_numeric_dtype(ok[key]) or ok[key].dtype == bool:
            continue
        group = _series(ok, spec, key)
        cols = 3
        rows = math.ceil(len(metrics) / cols)
        fig, axes = subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
        for ax, col in zip(axes.ravel(), metrics, strict=False):
            parts = ok.groupby(group, sort=True) if group else [(None, ok)]
            for value, part in parts:
                part = part.sort_values(key)
                label = f"{group} = {value}" if group else f"{len(ok)} runs"
                style = "o-" if spec.samples == [] else "."
                ax.plot(part[key], part[col], style, ms=4, label=label)
            ax.set(xlabel=_label(key, base), ylabel=HEADLINE[col])
            ax.ticklabel_format(axis="both", style="sci", scilimits=SCILIMITS)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in axes.ravel()[len(metrics):]:
            ax.axis("off")
        fig.suptitle(f"Metrics against {_label(key, base)}" + (f", by {group}" if group else ""))
        _margins(fig, rows)
        safe = re.sub(r"[^A-Za-z0-9_]+", "_", key)
        files += save_figure(fig, out / f"metrics_vs_{safe}", tight=False)
    return files
