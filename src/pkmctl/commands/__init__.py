"""``pkmctl`` commands kept in their own modules, found here by name.

Every module of this package except :mod:`~pkmctl.commands.common` (the shared one-line messages,
progress bars and option help texts) has ``register(app)``, which adds its commands to the Typer
app of :mod:`pkmctl.cli`; a module-level ``ORDER`` (default 100) places them in ``pkmctl --help``.
Adding a command is adding a module: nothing else to edit.
"""

from __future__ import annotations

import importlib
import pkgutil

__all__ = ["COMMANDS"]


def _modules() -> tuple:
    names = [m.name for m in pkgutil.iter_modules(__path__) if m.name != "common"]
    modules = [importlib.import_module(f"{__name__}.{name}") for name in names]
    return tuple(sorted(modules, key=lambda m: (getattr(m, "ORDER", 100), m.__name__)))


COMMANDS = _modules()
"""Modules whose ``register(app)`` adds their commands, in ``pkmctl --help`` order."""
