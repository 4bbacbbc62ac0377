"""Table 4 and Figures 9, 11–13: PD versus Dual Mode with the high-gain observer at 20 G.

Runs the shipped scenarios ``table4_pd`` and ``table4_dm`` (3 cycles, Table 3 gains read at the
motor side) and writes, next to the paper's values, ``table4.md``, ``table4.csv``, ``metrics.json``,
the runs' signals (``table4_pd.npz``, ``table4_dm.npz``) and the figures.
"""

from __future__ import annotations

from pathlib import Path

from pkmctl import figures
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import (
    JOINT_SENTENCE,
    figure_links,
    gain_reading,
    oscillation_cause,
    oscillation_cell,
    oscillation_row_label,
    saturation_cell,
    simulate_all,
)
from pkmctl.output import markdown_table, write_csv, write_json

__all__ = ["CAPTIONS", "PAPER", "ROWS", "SCENARIOS", "reproduce", "table"]

PAPER = {
    "PD": {"error_peaks_mm": {"x": [-44.6, 44.9], "z": [-11.7, 6.2]},
           "stop_point_errors_mm": {"x": [-25.4, 25.7], "z": [-11.47, -11.71]}},
    "DM": {"error_peaks_mm": {"x": [-30.7, 33.5], "z": [-4.05, 5.75]},
           "stop_point_errors_mm": {"x": [-6.66, 7.0], "z": [-3.83, 4.05]}},
}
"""Table 4 of the paper (real robot, 20 G, HGO); the paper's "Y" is the vertical axis, our z."""

ROWS = (("error_peaks_mm", "x", "Error peaks (X) [mm]"),
        ("error_peaks_mm", "z", "Error peaks (Y, vertical) [mm]"),
        ("stop_point_errors_mm", "x", "Err. around stop points (X) [mm]"),
        ("stop_point_errors_mm", "z", "Err. around stop points (Y, vertical) [mm]"))

SCENARIOS = {"PD": "table4_pd", "DM": "table4_dm"}

CAPTIONS = {
    "fig09_trajectory_20G": "Figure 9: Par2 at the two stop points and the desired trajectory",
    "fig11_tracking_pd_vs_dm_20G": "Figure 11: one-cycle task-space tracking, PD and DM, 20 G",
    "fig12_errors_pd_vs_dm_20G": "Figure 12: task-space tracking errors, PD and DM, 20 G",
    "fig13_torques_pd_vs_dm_20G": "Figure 13: one-cycle torque applied to joints 1 and 2, PD and DM, 20 G",
}


def _cell(metric: str, pair: list[float]) -> str:
    if metric == "error_peaks_mm":
        return f"[{pair[0]:.2f}, {pair[1]:.2f}]"
    return f"{pair[0]:.2f} & {pair[1]:.2f}"


def table(metrics: dict[str, dict]) -> tuple[list[str], list[list], list[list]]:
    """Markdown rows and CSV rows of Table 4, ours beside the paper's.

    Parameters
    ----------
    metrics : dict of dict
        ``Run.metrics()`` by controller label (``PD``, ``DM``).
    """
    header = ["Performance", "PD (ours)", "PD (paper)", "DM (ours)", "DM (paper)"]
    md, csv_rows = [], []
    for metric, axis, label in ROWS:
        row = [label]
        for ctrl in ("PD", "DM"):
            ours = metrics[ctrl]["measured"][metric][axis]
            paper = PAPER[ctrl][metric][axis]
            row += [_cell(metric, ours), _cell(metric, paper)]
            csv_rows.append([metric, axis, ctrl, *ours, *paper])
        md.append(row)
    for ctrl in ("PD", "DM"):
        m = metrics[ctrl]
        csv_rows.append(["rms_mm", "x", ctrl, m["measured"]["rms_mm"]["x"], "", "", ""])
        csv_rows.append(["rms_mm", "z", ctrl, m["measured"]["rms_mm"]["z"], "", "", ""])
    extra = [
        ["RMS error x / z [mm] (not in the paper)"] + sum(
            ([f"{metrics[c]['measured']['rms_mm']['x']:.2f} / {metrics[c]['measured']['rms_mm']['z']:.2f}",
              "—"] for c in ("PD", "DM")), []),
        ["Peak abs. torque, joint 1 / 2 [N·m]"] + sum(
            ([" / ".join(f"{v:.1f}" for v in metrics[c]["peak_abs_torque_Nm"]), "≈ far below 500"]
             for c in ("PD", "DM")), []),
        ["Periods at the torque limit, joint 1 / 2 [%]"] + sum(
            ([saturation_cell(metrics[c]), "—"] for c in ("PD", "DM")), []),
        ["Peak velocity-estimation error, joint 1 / 2 [% of amplitude]"] + sum(
            ([" / ".join(f"{v:.2f}" for v in metrics[c]["velocity_estimation"]["peak_percent"]),
              "—"] for c in ("PD", "DM")), []),
        ["Error peaks from the true joints (X) [mm]"] + sum(
            ([_cell("error_peaks_mm", metrics[c]["true"]["error_peaks_mm"]["x"]), "—"]
             for c in ("PD", "DM")), []),
        [oscillation_row_label(metrics)] + sum(
            ([oscillation_cell(metrics[c]), "—"] for c in ("PD", "DM")), []),
    ]
    return header, md + extra, csv_rows


def reproduce(out: Path, progress=None) -> list[Path]:
    """Run Table 4's two scenarios and write the table, metrics, signals and figures into ``out``.

    Parameters
    ----------
    out : Path
        A (staging) folder to write into.
    progress : callable, optional
        Called as ``progress(description)`` before each run.

    Returns
    -------
    list of Path
        The files written.
    """
    scenarios = {label: paper_scenario(name) for label, name in SCENARIOS.items()}
    runs, metrics, written = simulate_all(scenarios, out, progress, "Table 4: HGO, 20 G, ")
    dm = runs["DM"]
    header, md_rows, csv_rows = table(metrics)
    gains = dm.meta["gains_at"]
    doc = [
        "# Table 4 — PD versus Dual Mode, high-gain observer, 20 G\n",
        f"Simulated Par2 (rigid plant, quantized encoders {dm.meta['encoder_resolution_rad']:.3g} rad, "
        f"T_s = {dm.meta['Ts'] * 1e3:g} ms, RK4 × {dm.meta['substeps']} per period), 3 cycles. "
        f"Requested peak acceleration {dm.meta['peak_g_requested']:g} G; the sampled reference "
        f"reaches {dm.meta['peak_g_sampled']:.4f} G.\n",
        gain_reading(gains, dm.meta["scenario"]["robot"]["gear_ratio"]) + "\n",
        f"{JOINT_SENTENCE} On this plant the residual oscillation in the dwells is the "
        f"{oscillation_cause(metrics['DM'])}.\n",
        "Errors are X_d − X from the measured (quantized) joints through the DGM, as in the paper; "
        "z points down. The paper's values are from the real robot.\n",
        markdown_table(header, md_rows),
    ]
    written.append(write_csv(out / "table4.csv",
                             ["metric", "axis", "controller", "ours_1", "ours_2", "paper_1", "paper_2"],
                             csv_rows))
    written.append(write_json(out / "metrics.json", {
        "experiment": "table4", "gains_at": gains,
        "peak_g_requested": dm.meta["peak_g_requested"],
        "peak_g_reference_measured": dm.meta["peak_g_sampled"],
        "runs": metrics, "paper": PAPER}))
    robot = scenarios["DM"].robot.robot()
    figs = figures.trajectory_figure(dm, robot, out / "fig09_trajectory_20G")
    figs += figures.tracking_figure(runs, out / "fig11_tracking_pd_vs_dm_20G", "One-cycle tracking, 20 G")
    figs += figures.error_figure(runs, out / "fig12_errors_pd_vs_dm_20G", "Task-space tracking errors, 20 G")
    figs += figures.torque_figure(runs, out / "fig13_torques_pd_vs_dm_20G", "One-cycle torques, 20 G")
    doc.append(figure_links(figs, CAPTIONS))
    written.append(out / "table4.md")
    written[-1].write_text("\n".join(doc), encoding="utf-8")
    return written + figs
