"""Figures without global state: matplotlib's object API on the Agg canvas.

pkmctl never imports ``matplotlib.pyplot`` and never sets the backend, so importing it changes
nothing in a user's session (a notebook keeps its inline backend, a GUI its own). Figures are
:class:`matplotlib.figure.Figure` objects rendered straight to files; every axis gets its unit and
every figure a legend at the call sites.
"""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

__all__ = ["save_figure", "subplots"]


def subplots(nrows: int = 1, ncols: int = 1, **kwargs):
    """A new figure and its axes, like ``pyplot.subplots`` but owned by no global figure manager.

    Parameters
    ----------
    nrows, ncols : int
        Grid of axes.
    **kwargs
        ``figsize`` and the other :class:`~matplotlib.figure.Figure` arguments, and ``sharex``,
        ``sharey``, ``squeeze``, ``subplot_kw``, ``gridspec_kw`` for the axes.
    """
    names = ("sharex", "sharey", "squeeze", "subplot_kw", "gridspec_kw", "width_ratios", "height_ratios")
    grid = {k: kwargs.pop(k) for k in names if k in kwargs}
    fig = Figure(**kwargs)
    return fig, fig.subplots(nrows, ncols, **grid)


def save_figure(fig: Figure, path: Path, svg: bool = False, dpi: int = 130) -> list[Path]:
    """Write ``fig`` as ``path.png`` (and ``path.svg`` if asked), each atomically; return the files.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (laid out tightly before writing).
    path : Path
        Output path; its suffix, if any, is replaced (``path.with_suffix``).
    svg : bool
        Also write ``path.svg``.
    dpi : int
        Resolution of the PNG, dots per inch.
    """
    fig.tight_layout()
    out = [path.with_suffix(".png")] + ([path.with_suffix(".svg")] if svg else [])
    for target in out:
        tmp = target.with_name(f".{target.name}.part")
        fig.savefig(tmp, dpi=dpi, format=target.suffix[1:])
        os.replace(tmp, target)
    return out
