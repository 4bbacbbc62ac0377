"""The paper's experiments: scenario files, and the code that turns runs into tables and figures.

:data:`EXPERIMENTS` maps the names ``pkmctl reproduce`` accepts to :class:`Experiment` records;
``pkmctl reproduce all`` runs them all and assembles the report (:mod:`pkmctl.experiments.report`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources

from pkmctl.scenario import Scenario, load_scenario


def paper_scenario(name: str, overrides: list[str] | None = None) -> Scenario:
    """Load one of the shipped scenario files (``experiments/scenarios/NAME.toml``)."""
    path = resources.files("pkmctl.experiments") / "scenarios" / f"{name}.toml"
    with resources.as_file(path) as p:
        return load_scenario(p, overrides)


@dataclass(frozen=True)
class Experiment:
    """One reproducible experiment.

    Parameters
    ----------
    run : callable
        ``run(out, progress) -> list[Path]``: writes its files into ``out``, calling
        ``progress(description)`` ``steps`` times.
    steps : int
        Progress steps (simulations or analyses) it reports.
    title : str
        What it reproduces.
    """

    run: Callable
    steps: int
    title: str


def _experiments() -> dict[str, Experiment]:
    from pkmctl.experiments import observer_analysis, stability, studies, table4, table6, vibrations

    return {
        "table4": Experiment(table4.reproduce, 2, "Table 4 and Figures 9, 11–13: PD vs DM at 20 G"),
        "table6": Experiment(table6.reproduce, 5, "Table 6 and Figures 14–21: observers at 15 G"),
        "observers": Experiment(observer_analysis.reproduce, observer_analysis.STEPS,
                                "Observer frequency responses and encoder-resolution study"),
        "stability": Experiment(stability.reproduce, 1, "Section 5: Figure 8 and the bound (57)"),
        "loads": Experiment(studies.reproduce_loads, 1, "Payload study, M_tp 0.5–2.0 kg"),
        "accelerations": Experiment(studies.reproduce_accelerations, 1, "Acceleration study, 5–40 G"),
        "vibrations": Experiment(vibrations.reproduce, vibrations.STEPS,
                                 "Section 7: vibrations on the flexible robot and the remedies"),
    }


EXPERIMENTS = _experiments()
"""Experiments by the name ``pkmctl reproduce`` accepts."""
