"""Running the scenarios of one experiment, and the wording every section of the report shares.

The vocabulary is the same in every table, figure and report: **joint i** is the actuated joint i
(the paper's "Motor i"), whose angle ``q_i`` and velocity ``q̇_i`` are at the arm side of the 21:1
gearbox and are measured by the encoder of motor i through that gear; ``τ_i`` is the torque applied
to joint i (arm side of the gearbox, where the 500 N·m limit acts).
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "JOINTS", "JOINT_SENTENCE", "VOCABULARY", "figure_links", "gain_reading", "oscillation_cause",
    "oscillation_cell", "oscillation_row_label", "saturation_cell", "simulate_all"
]

JOINTS = ("joint 1", "joint 2")
"""Names of the actuated joints in tables and figures."""

VOCABULARY = (
    "**Joints and motors.** Joint i is the actuated joint i (the paper's \"Motor i\"): its angle q_i "
    "and velocity q̇_i are at the arm side of the 21:1 gearbox and are measured by the encoder of motor "
    "i through that gear; τ_i is the torque applied to joint i (arm side of the gearbox, where the "
    "500 N·m limit acts). The residual oscillation in the dwells is the **structural vibration** on "
    "the flexible plant and the **closed-loop ringing** of the control loop on the rigid plant, "
    "which has no elastic mode.\n")
"""The paragraph that defines the report's vocabulary (Markdown)."""

JOINT_SENTENCE = ("Joint i is the actuated joint i (the paper's \"Motor i\"), measured by the encoder of "
                  "motor i through the 21:1 gear; τ_i is the torque applied to joint i (arm side of the "
                  "gearbox).")
"""The vocabulary in one sentence, for the sections that are read on their own."""


def gain_reading(gains_at: str, gear: float) -> str:
    """What ``gains_at`` means for the torques, in one Markdown sentence.

    Parameters
    ----------
    gains_at : str
        ``"motor"`` or ``"joint"``.
    gear : float
        Gearbox ratio r (21 on Par2).

    Returns
    -------
    str
        The sentence, naming the joint torque each controller applies.
    """
    if gains_at == "motor":
        return (f"**Gain reading `gains_at = \"motor\"`:** Table 3's gains, as printed, give the "
                f"motor-side torque (before the {gear:g}:1 gearbox) from the joint-side errors, so the "
                f"joint torque of the PD is {gear:g} × (K_p e + K_d ė); for the DM, K s and d̄ Sat(αs) "
                f"are likewise {gear:g} × their printed values at the joint, while the model term Y â "
                "is a joint torque (not scaled).")
    return ("**Gain reading `gains_at = \"joint\"`:** Table 3's gains, as printed, give the joint "
            "torque directly: K_p e + K_d ė for the PD, Y â + K s + d̄ Sat(αs) for the DM.")


def oscillation_cause(metrics: dict) -> str:
    """``"structural vibration"`` or ``"closed-loop ringing"``: the cause the metrics name.

    Parameters
    ----------
    metrics : dict
        One run's ``Run.metrics()``.
    """
    return metrics["residual_oscillation"]["cause"]


def saturation_cell(m: dict) -> str:
    """Percentage of the periods whose torque command exceeded the limit, per joint.

    Parameters
    ----------
    m : dict
        One run's ``Run.metrics()``.
    """
    sat = m.get("saturation")
    return " / ".join(f"{100 * v:.1f}" for v in sat["fraction"]) if sat else "—"


def oscillation_row_label(metrics: dict) -> str:
    """Row title of the residual oscillation in the dwells, naming its cause (ringing or vibration).

    Parameters
    ----------
    metrics : dict
        Label → ``Run.metrics()`` of the runs of the table.
    """
    causes = sorted({oscillation_cause(m) for m in metrics.values() if "residual_oscillation" in m})
    return f"Residual oscillation in the dwells ({' / '.join(causes) or 'not computed'}), platform x p-p [mm]"


def oscillation_cell(m: dict) -> str:
    """Peak-to-peak residual oscillation of the platform x in the worst dwell, mm.

    Parameters
    ----------
    m : dict
        One run's ``Run.metrics()``.
    """
    p2p = m.get("residual_oscillation", {}).get("platform_x_mm", {}).get("peak_to_peak")
    return "—" if p2p is None else f"{p2p:.3f}"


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
    from pkmctl.loop import simulate

    runs, metrics, written = {}, {}, []
    for label, sc in scenarios.items():
        if progress:
            progress(f"{what}{label}")
        run = simulate(sc)
        runs[label], metrics[label] = run, run.metrics()
        written.append(run.save(out / f"{sc.name}.npz"))
    return runs, metrics, written


def figure_links(paths: list[Path], captions: dict[str, str]) -> str:
    """Markdown image lines for the PNG files among ``paths`` (captions by file stem).

    Parameters
    ----------
    paths : list of Path
        Files written (only the PNG ones are linked).
    captions : dict of str
        Caption by file stem (default: the stem).
    """
    return "\n".join(f"![{captions.get(p.stem, p.stem)}]({p.name})\n" for p in paths
                     if p.suffix == ".png")
