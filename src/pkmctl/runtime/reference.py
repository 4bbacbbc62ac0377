"""The runtime's defaults as Markdown tables, generated from the code (``docs/runtime.md`` holds them).

Three tables: the ``[safety]`` section's reflexes and limits (:class:`~pkmctl.supervisor.SafetyConfig`,
the scenario schema's own rows), the session's options (:class:`~pkmctl.runtime.session.RuntimeOptions`:
soft start, return, pacing) and the simulated robot's own reflex (its watchdog and brake,
:mod:`pkmctl.hardware.robot_sim`). A test checks that the page shows exactly these, so that a default
changed in the code cannot leave the page behind.
"""

from __future__ import annotations

import dataclasses
import inspect
import re

__all__ = ["options_table", "robot_table", "safety_table"]


def _parameters(cls) -> dict[str, str]:
    """``name → one-line description`` from the numpydoc Parameters section of ``cls``'s docstring."""
    doc = inspect.getdoc(cls) or ""
    section = doc.split("Parameters\n----------\n", 1)[-1].split("\n\n", 1)[0]
    out, name = {}, None
    for line in section.splitlines():
        match = re.match(r"^(\w+) : ", line)
        if match:
            name = match.group(1)
            out[name] = ""
        elif name is not None and line.startswith("    "):
            out[name] = f"{out[name]} {line.strip()}".strip()
    return out


def _value(v) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{x:g}" for x in v) + ")"
    if isinstance(v, float):
        return f"{v:g}"
    return repr(v) if isinstance(v, str) else str(v)


def safety_table() -> str:
    """The ``[safety]`` keys: unit, default, range, meaning (as in the scenario reference)."""
    from pkmctl.output import markdown_table
    from pkmctl.scenario import reference_rows
    from pkmctl.supervisor import SafetyConfig

    return markdown_table(["key", "unit", "default", "range", "meaning"], reference_rows(SafetyConfig))


def options_table() -> str:
    """The session's options and their defaults (the ``Session`` Python API; ``pkmctl rt`` sets
    ``rt_priority``, ``cpu``, ``busy_wait`` and ``status``)."""
    from pkmctl.output import markdown_table
    from pkmctl.runtime.options import RuntimeOptions

    text = _parameters(RuntimeOptions)
    rows = [[f"`{f.name}`", f"`{_value(f.default)}`", text.get(f.name, "")]
            for f in dataclasses.fields(RuntimeOptions)]
    return markdown_table(["option", "default", "meaning"], rows)


def robot_table() -> str:
    """The simulated robot's watchdog and brake."""
    from pkmctl.hardware import brake, robot_sim
    from pkmctl.output import markdown_table

    watchdog = robot_sim.build_parser().get_default("watchdog")
    rows = [["watchdog (`--watchdog`)", f"`{watchdog}` periods",
             "syncs in a row without a fresh command (those the robot itself missed included), while a "
             f"drive is enabled, that trip it (error code 0x{robot_sim.WATCHDOG_FAULT:04X})"],
            ["brake time (`STOP_TIME`)", f"`{brake.STOP_TIME:g}` s",
             "the brake (watchdog, quick stop, drives disabled at speed) slows the robot by e⁻⁵ within "
             "this time"],
            ["standstill (`V_STILL`)", f"`{brake.V_STILL:g}` rad/s",
             "below this joint speed the mechanical brakes close (at the latest 2 × the brake time after "
             "braking began)"]]
    return markdown_table(["robot reflex", "default", "meaning"], rows)
