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

__all__ = ["image_path", "save_figure", "subplots"]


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


def image_path(path: Path, suffix: str) -> Path:
    """``path`` with the image ``suffix``: an image suffix it has is replaced, any other dot in its name
    is kept (``Path.with_suffix`` would turn ``run_a.b_errors`` into ``run_a.png``).

    Parameters
    ----------
    path : Path
        The file, with or without an image suffix.
    suffix : str
        ``".png"`` or ``".svg"``.
    """
    path = Path(path)
    if path.suffix.lower() in (".png", ".svg"):
        return path.with_suffix(suffix)
    return path.with_name(path.name + suffix)


def save_figure(fig: Figure, path: Path, svg: bool = False, dpi: int = 130, tight: bool = True) -> list[Path]:
    """Write ``fig`` as ``path.png`` (and ``path.svg`` if asked), each atomically; return the files.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (laid out tightly before writing, unless ``tight`` is False).
    path : Path
        Output path, without its image suffix (``.png`` or ``.svg`` given there is replaced); a dot in
        the name, as in a scenario ``a.b`` or ``zoom_15.5G``, is kept.
    svg : bool
        Also write ``path.svg``.
    dpi : int
        Resolution of the PNG, dots per inch.
    tight : bool
        Lay the figure out tightly first; False keeps the margins it has (set by the caller with
        ``subplots_adjust``), which saves a whole draw of the figure (a third of a second for six
        panels of 2000 points).
    """
    if tight:
        fig.tight_layout()
    out = [image_path(path, ".png")] + ([image_path(path, ".svg")] if svg else [])
    for target in out:
        tmp = target.with_name(f".{target.name}.part")
        fig.savefig(tmp, dpi=dpi, format=target.suffix[1:])
        os.replace(tmp, target)
    return out
