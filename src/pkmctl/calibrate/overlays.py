"""Shipped calibrations: overlays (``--with par2_real``) and the metrics files they were fitted to.

A shipped overlay is ``pkmctl/scenarios/overlays/NAME.toml`` (the output of a documented
``pkmctl calibrate`` command, which its comments name) with its record ``NAME.json`` beside it; a
shipped metrics file is ``pkmctl/scenarios/metrics/NAME.toml`` (:mod:`pkmctl.calibrate.targets`).
A layer or metrics file given without a suffix that is not a file is looked up there by name.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from pkmctl.errors import ScenarioError

__all__ = ["overlay_record", "resolve_layer", "resolve_layers", "resolve_metrics", "shipped"]


def _folder(kind: str) -> Path:
    return Path(str(resources.files("pkmctl") / "scenarios" / kind))


def shipped(kind: str) -> list[str]:
    """Names of the shipped files of ``kind`` (``"overlays"`` or ``"metrics"``).

    Parameters
    ----------
    kind : str
        ``"overlays"`` or ``"metrics"``.
    """
    folder = _folder(kind)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def _resolve(path: str | Path, kind: str, what: str) -> Path:
    text = str(path)
    p = Path(text)
    if not p.is_file() and not p.suffix and len(p.parts) == 1 and text in shipped(kind):
        return _folder(kind) / f"{text}.toml"  # a shipped name (even beside a folder of that name)
    if p.exists() or p.suffix or len(p.parts) > 1:
        if not p.exists():
            raise ScenarioError(f"{what} {p} does not exist")
        return p
    raise ScenarioError(f"{what} {text!r} is neither a file nor a shipped one ({', '.join(shipped(kind))})")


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
    return _resolve(path, "overlays", "--with file")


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
    return _resolve(path, "metrics", "metrics file")


def overlay_record(name: str) -> dict:
    """The ``calibration.json`` record shipped beside the overlay ``name``.

    Parameters
    ----------
    name : str
        Name of a shipped overlay.
    """
    import json

    return json.loads((_folder("overlays") / f"{name}.json").read_text(encoding="utf-8"))
