"""Numba's on-disk cache, made safe for pkmctl's compiled kernels.

Numba stamps each cached function with its **own** source file only. Every compiled component of
pkmctl inlines code from other modules (the robot model above all), so after a change to one of
those modules Numba would go on loading the old machine code: measured here, a deliberate bug in
the robot model survived the test suite until the cache was cleared. pkmctl therefore registers
cache locators, for its own files only, whose stamp is a hash of the source of the whole package:
any change to any module of pkmctl recompiles all of its kernels, once, on next use. Functions of
other packages keep Numba's own behaviour, and the cache stays where Numba would put it
(``__pycache__`` next to the source, or ``NUMBA_CACHE_DIR``, or the user-wide cache when the
package folder is read-only).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from numba.core import caching

__all__ = [
    "InTreeLocator", "PACKAGE", "SOURCE_STAMP", "UserProvidedLocator", "UserWideLocator", "install",
    "kernels_cached", "source_stamp"
]

PACKAGE = Path(__file__).resolve().parent


def source_stamp() -> bytes:
    """SHA-256 of every Python source file of the package (names and contents)."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.digest()


SOURCE_STAMP = source_stamp()
"""The stamp of this copy of pkmctl, computed once at import."""


def _ours(py_file: str) -> bool:
    try:
        return Path(py_file).resolve().is_relative_to(PACKAGE)
    except OSError:
        return False


class _PackageStamp:
    """Cache locator mixin: only pkmctl's functions, stamped by the whole package."""

    def get_source_stamp(self):
        return SOURCE_STAMP

    @classmethod
    def from_function(cls, py_func, py_file):
        return super().from_function(py_func, py_file) if _ours(py_file) else None


class UserProvidedLocator(_PackageStamp, caching.UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR``, when set."""


class InTreeLocator(_PackageStamp, caching.InTreeCacheLocator):
    """``__pycache__`` beside the source."""


class UserWideLocator(_PackageStamp, caching.UserWideCacheLocator):
    """The user-wide cache, when the package's folder is not writable."""


def kernels_cached(name: str = "closed_loop.closed_loop") -> bool:
    """Whether the on-disk cache holds kernel ``name`` (``module.function``) compiled for these
    sources: False means the next command compiles every kernel it needs first (a minute or more).

    Parameters
    ----------
    name : str
        The kernel, as Numba names its index files.
    """
    import pickle

    for index in (PACKAGE / "__pycache__").glob(f"{name}-*.nbi"):
        try:
            with open(index, "rb") as f:
                pickle.load(f)  # Numba's version
                stamp, _ = pickle.loads(f.read())
        except (OSError, pickle.UnpicklingError, ValueError, EOFError, TypeError):
            continue
        if stamp == SOURCE_STAMP:
            return True
    return False


def install() -> None:
    """Put pkmctl's locators first in Numba's list (idempotent; affects only pkmctl's functions)."""
    classes = caching.CacheImpl._locator_classes
    for cls in (UserWideLocator, InTreeLocator, UserProvidedLocator):
        if cls not in classes:
            classes.insert(0, cls)


install()
