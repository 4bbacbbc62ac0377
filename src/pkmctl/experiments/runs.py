"""Running the scenarios of one experiment: simulate each, save its signals, compute its metrics."""

from __future__ import annotations

from pathlib import Path

from pkmctl.loop import simulate


def simulate_all(scenarios: dict, out: Path, progress=None, what: str = "") -> tuple[dict, dict, list[Path]]:
    """Simulate every scenario, saving ``NAME.npz`` into ``out``.

    Parameters
    ----------
    scenarios : dict of label to Scenario
        The runs, in column order.
    out : Path
        Folder for the signals.
    progress : callable, optional
        ``progress(description)`` before each run.
    what : str
        Prefix of the progress descriptions.

    Returns
    -------
    runs, metrics : dict of label to Run / metrics dict
    written : list of Path
    """
    runs, metrics, written = {}, {}, []
    for label, sc in scenarios.items():
        if progress:
            progress(f"{what}{label}")
        run = simulate(sc)
        runs[label], metrics[label] = run, run.metrics()
        written.append(run.save(out / f"{sc.name}.npz"))
    return runs, metrics, written


def figure_links(paths: list[Path], captions: dict[str, str]) -> str:
    """Markdown image lines for the PNG files among ``paths`` (captions by file stem)."""
    return "\n".join(f"![{captions.get(p.stem, p.stem)}]({p.name})\n" for p in paths
                     if p.suffix == ".png")
