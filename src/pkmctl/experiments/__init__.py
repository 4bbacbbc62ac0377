"""The paper's experiments: scenario files, and the code that turns runs into tables and figures.

:data:`EXPERIMENTS` maps the names ``pkmctl reproduce`` accepts to their functions; each takes an
output folder and a progress callback and returns the files it wrote.
"""

from __future__ import annotations

from importlib import resources

from pkmctl.scenario import Scenario, load_scenario


def paper_scenario(name: str, overrides: list[str] | None = None) -> Scenario:
    """Load one of the shipped scenario files (``experiments/scenarios/NAME.toml``)."""
    path = resources.files("pkmctl.experiments") / "scenarios" / f"{name}.toml"
    with resources.as_file(path) as p:
        return load_scenario(p, overrides)


def _experiments():
    from pkmctl.experiments import stability, table4, table6

    return {"table4": table4.reproduce, "table6": table6.reproduce, "stability": stability.reproduce}


EXPERIMENTS = _experiments()
"""Experiment functions by name."""
