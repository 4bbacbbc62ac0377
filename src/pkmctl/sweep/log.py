"""The resume log of a sweep: one JSON line per finished run, appended as each batch finishes.

Rows go in ``DIR/rows/rows-*.jsonl`` (one file per writer process). A restarted sweep reads them
and skips the points already done. A row counts only if it belongs to this sweep: its ``run_id`` is
one of the sweep's points and its parameters are that point's (a stray file from another sweep, or
a line torn by a kill, is ignored). Non-finite numbers are written as ``null``, so every line is
valid JSON.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

__all__ = ["append_rows", "done_ids", "iter_rows", "read_rows"]


def _finite(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


def append_rows(path: Path, rows: list[dict]) -> None:
    """Append rows as JSON lines, first ending a line torn by an earlier kill.

    Parameters
    ----------
    path : Path
        The log file (``rows-*.jsonl``), created if missing.
    rows : list of dict
        The rows, JSON-serialisable; non-finite numbers are written as ``null``.
    """
    text = "".join(json.dumps({k: _finite(v) for k, v in row.items()}, allow_nan=False) + "\n"
                   for row in rows)
    with open(path, "ab+") as log:
        if log.tell() > 0:
            log.seek(-1, os.SEEK_END)
            if log.read(1) != b"\n":
                log.write(b"\n")
        log.write(text.encode("utf-8"))
        log.flush()


def _belongs(row: dict, points: list[dict] | None) -> bool:
    run_id = row.get("run_id")
    if not isinstance(run_id, int):
        return False
    if points is None:
        return True
    if not 0 <= run_id < len(points):
        return False
    return all(_same(row.get(k), v) for k, v in points[run_id].items())


def _same(logged, value) -> bool:
    """Whether a logged parameter is the point's: a non-finite number is logged as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return logged is None
    return logged == value


def iter_rows(log_dir: Path, points: list[dict] | None = None):
    """Every valid row of the logs in ``log_dir`` that belongs to ``points`` (all rows if None).

    Parameters
    ----------
    log_dir : Path
        Folder of the ``rows-*.jsonl`` logs, read in name order.
    points : list of dict, optional
        The sweep's points, by run id: a row counts only if its ``run_id`` indexes one and its
        parameters are that point's.
    """
    for path in sorted(Path(log_dir).glob("rows-*.jsonl")):
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(row, dict) and _belongs(row, points):
                    yield row


def read_rows(log_dir: Path, points: list[dict] | None = None) -> dict[int, dict]:
    """Rows already logged, by run id (the first one of a run wins).

    Parameters
    ----------
    log_dir : Path
        Folder of the ``rows-*.jsonl`` logs.
    points : list of dict, optional
        The sweep's points, by run id (None: every row with an integer ``run_id``).
    """
    rows: dict[int, dict] = {}
    for row in iter_rows(log_dir, points):
        rows.setdefault(row["run_id"], row)
    return rows


def done_ids(log_dir: Path, points: list[dict]) -> set[int]:
    """Run ids of the points already logged.

    Parameters
    ----------
    log_dir : Path
        Folder of the ``rows-*.jsonl`` logs.
    points : list of dict
        The sweep's points, by run id.
    """
    return {row["run_id"] for row in iter_rows(log_dir, points)}
