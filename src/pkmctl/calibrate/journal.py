"""The calibration's journal: the global stage's evaluated candidates, kept for a restart.

``DIR/journal/manifest.json`` identifies the problem (the logs, their scenarios, the parameters and
bounds, the seed); ``DIR/journal/global.jsonl`` gets one line per evaluated candidate (its unit
coordinates and cost) as soon as its chunk finishes. A calibration restarted with the same command
and ``--out`` reads them and evaluates only the others; a different problem in the same folder is
refused (as a sweep is).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pkmctl.errors import PkmctlError

__all__ = ["Journal"]


class Journal:
    """The journal of one calibration in ``folder`` (module docstring).

    Parameters
    ----------
    folder : Path
        ``DIR/journal``.
    manifest : dict
        What identifies the problem (plain JSON data).
    """

    def __init__(self, folder: Path, manifest: dict):
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            path = self.folder / "manifest.json"
            text = json.dumps(manifest, sort_keys=True, allow_nan=False)
            if path.exists():
                if path.read_text(encoding="utf-8") != text:
                    raise PkmctlError(
                        f"{self.folder.parent} holds another calibration (its "
                        "journal/manifest.json differs); use another --out or delete it"
                    )
            else:
                tmp = path.with_suffix(".part")
                tmp.write_text(text, encoding="utf-8")
                os.replace(tmp, path)
        except OSError as err:
            raise PkmctlError(f"cannot write the journal into {self.folder}: {err.strerror or err}") from None
        self.path = self.folder / "global.jsonl"

    @staticmethod
    def key(u) -> str:
        """The candidate's key: its unit coordinates to 12 digits.

        Parameters
        ----------
        u : array_like
            Unit coordinates of a candidate, one per parameter, each in [0, 1].
        """
        return ",".join(f"{float(x):.12f}" for x in np.asarray(u, dtype=float))

    def costs(self) -> dict:
        """Key → cost of every candidate in the journal (a torn last line is ignored)."""
        out = {}
        if not self.path.exists():
            return out
        for line in self.path.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
                out[entry["key"]] = float(entry["cost"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue
        return out

    def add(self, u, cost: float) -> None:
        """Append one evaluated candidate (flushed at once).

        Parameters
        ----------
        u : array_like
            Unit coordinates of a candidate, one per parameter, each in [0, 1].
        cost : float
            Its cost ``½‖r‖²`` (a non-finite cost is recorded as 1e300).
        """
        line = json.dumps({"key": self.key(u), "cost": float(cost) if np.isfinite(cost) else 1e300})
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
