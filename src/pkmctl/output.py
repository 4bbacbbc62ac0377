"""Writing results so that nothing half-written is ever left in the output folder.

Files are written into a staging folder **inside** ``--out`` (so that moving them into place is a
rename on one file system, even when ``--out`` is a mount point); only when every file of the
command is complete are they moved into place (``os.replace`` per file, atomic). On any error, or
Ctrl-C, the staging folder is removed, and so is ``--out`` itself if the command created it: the
folder is as it was. Nothing is written outside ``--out``.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pkmctl.errors import PkmctlError

__all__ = ["finite_json", "markdown_table", "refuse_file_in_the_way", "staged_output", "why_no_folder",
           "writable_folder", "write_csv", "write_json"]


def why_no_folder(folder: Path) -> str:
    """Why ``folder`` cannot hold a file: a file stands where it or one of its parents should be, or it
    does not exist (what a message says instead of the system's "File exists" or "Not a directory").

    Parameters
    ----------
    folder : Path
        The folder that is not there.
    """
    blocking = _file_in_the_way(folder)
    return f"{blocking} is a file, not a folder" if blocking else f"the folder {folder} does not exist"


def _file_in_the_way(folder: Path) -> Path | None:
    """The file standing at ``folder`` or at its nearest existing parent, None if that is a folder."""
    for part in (folder, *folder.parents):
        if part.exists():
            return None if part.is_dir() else part
    return None


def _folder_path(out: str | Path) -> Path:
    """``out`` as a path; an empty one (which the system reads as the current folder) is refused."""
    if not str(out).strip():
        raise PkmctlError("--out is empty: give the folder to write into")
    return Path(out)


def refuse_file_in_the_way(out: str | Path) -> Path:
    """``out`` as a path, refused in one line where a file stands at it or at one of its parents: the
    one rule for every command's ``--out``, checked before anything is created.

    Parameters
    ----------
    out : str or Path
        The output folder (``--out``); an empty text is refused.

    Raises
    ------
    PkmctlError
        Naming the file that stands in the way.
    """
    out = _folder_path(out)
    if out.exists() and not out.is_dir():
        raise PkmctlError(f"--out {out} exists and is not a folder")
    blocking = _file_in_the_way(out.absolute().parent)
    if blocking:
        raise PkmctlError(f"cannot create --out {out}: {blocking} is a file, not a folder")
    return out


def _writable_folder(out: Path) -> bool:
    """Create ``out`` (and its parents) if needed; True if this call created ``out``."""
    refuse_file_in_the_way(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PkmctlError(f"cannot create --out {out}: {err.strerror or err}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        if created:
            out.rmdir()
        raise PkmctlError(f"cannot write to --out {out}: permission denied")
    return created


@contextlib.contextmanager
def writable_folder(out: str | Path) -> Iterator[Path]:
    """``out`` created if needed and proven writable (a file is made and removed in it) before the
    block runs; removed again afterwards if this call created it and the block left it empty.

    A command that acts on the world before it writes (a robot moved) checks its ``--out`` with this
    first, so that its log cannot be lost to a folder it could not have written.

    Parameters
    ----------
    out : str or Path
        The output folder (``--out``); an empty text is refused.

    Raises
    ------
    PkmctlError
        If ``out`` exists and is not a folder, or cannot be created or written.
    """
    out = _folder_path(out)
    created = _writable_folder(out)
    try:
        probe = tempfile.NamedTemporaryFile(prefix=".probe-", dir=out, delete=True)
        probe.write(b"pkmctl")
        probe.flush()
        probe.close()
    except OSError as err:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise PkmctlError(f"cannot write to --out {out}: {err.strerror or err}") from None
    try:
        yield out
    finally:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()


@contextlib.contextmanager
def staged_output(out: str | Path) -> Iterator[Path]:
    """Yield a staging folder inside ``out``; on success move its files into ``out``.

    Parameters
    ----------
    out : str or Path
        The output folder (``--out``), created if needed; an empty text is refused.

    Raises
    ------
    PkmctlError
        If ``out`` exists and is not a folder, or cannot be created or written.
    """
    out = _folder_path(out)
    created = _writable_folder(out)
    try:
        stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    except OSError as err:
        raise PkmctlError(f"cannot write to --out {out}: {err.strerror or err}") from None
    ok = False
    try:
        yield stage
        for path in sorted(stage.rglob("*")):
            if path.is_file():
                target = out / path.relative_to(stage)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(path, target)
        ok = True
    except OSError as err:
        raise PkmctlError(f"cannot write to --out {out}: {err.strerror or err}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if not ok and created:
            shutil.rmtree(out, ignore_errors=True)


def finite_json(data):
    """``data`` with every non-finite float replaced by None (JSON null), recursively.

    Parameters
    ----------
    data : object
        Plain data: dicts, lists and tuples (tuples become lists), numbers, texts.
    """
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_json(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [finite_json(v) for v in data]
    return data


def write_json(path: Path, data) -> Path:
    """Write ``data`` as indented JSON, non-finite numbers as null (never NaN in a JSON file).

    Parameters
    ----------
    path : Path
        The file written (UTF-8); returned.
    data : object
        Plain data (:func:`finite_json`).
    """
    path.write_text(json.dumps(finite_json(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def write_csv(path: Path, header: list[str], rows: list[list]) -> Path:
    """Write a CSV table.

    Parameters
    ----------
    path : Path
        The file written (UTF-8); returned.
    header : list of str
        Column names, the first row.
    rows : list of list
        The rows, one value per column.
    """
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A GitHub-flavoured Markdown table.

    Parameters
    ----------
    header : list of str
        Column names.
    rows : list of list
        The rows; each cell is written as ``str(cell)``, unescaped.
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
