"""Shipped calibrations: overlays (``--with par2_real``) and the metrics files they were fitted to.

A shipped overlay is ``pkmctl/scenarios/overlays/NAME.toml`` (the output of a documented
``pkmctl calibrate`` command, which its comments name) with its record ``NAME.json`` beside it; a
shipped metrics file is ``pkmctl/scenarios/metrics/NAME.toml`` (:mod:`pkmctl.calibrate.targets`).
A layer or metrics file given without a suffix that is not a file is looked up there by name.
"""

from __future__ import annotations

from pathlib import Path

from pkmctl.scenario import resolve_shipped, shipped_files, shipped_folder

__all__ = ["overlay_record", "resolve_layer", "resolve_layers", "resolve_metrics", "shipped"]


shipped = shipped_files


def resolve_layer(path: str | Path) -> Path:
    """A ``--with`` layer's path: ``path`` itself or the shipped overlay of that name.

    Parameters
    ----------
    path : str or Path
        A file, or the name of a shipped overlay.

    Raises
    ------
    ScenarioError
        If it is neither.
    """
    return resolve_shipped(path, "overlays", "--with file")


def resolve_layers(paths) -> list[Path]:
    """:func:`resolve_layer` of each of ``paths`` (None: none).

    Parameters
    ----------
    paths : iterable of str or Path, or None
        Files or names of shipped overlays.
    """
    return [resolve_layer(p) for p in paths or []]


def resolve_metrics(path: str | Path) -> Path:
    """A metrics file's path: ``path`` itself or the shipped metrics file of that name.

    Parameters
    ----------
    path : str or Path
        A file, or the name of a shipped metrics file.
    """
    return resolve_shipped(path, "metrics", "metrics file")


def overlay_record(name: str) -> dict:
    """The ``calibration.json`` record shipped beside the overlay ``name``.

    Parameters
    ----------
    name : str
        A shipped overlay's name (``par2_real``).
    """
    import json

    return json.loads((shipped_folder("overlays") / f"{name}.json").read_text(encoding="utf-8"))
