"""Table 6 and Figures 14–21: the Dual Mode controller with three velocity observers at 15 G.

Runs the shipped scenarios ``table6_abg``, ``table6_ll`` and ``table6_hgo`` (Table 5 gains) and two
baselines that are not in the paper — the backward finite difference and a steady-state Kalman
filter — and writes ``table6.md``, ``table6.csv``, ``metrics.json`` (as ``table6_metrics.json``),
the runs' signals and the figures.
"""

from __future__ import annotations

from pathlib import Path

from pkmctl import figures
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import (
    JOINT_SENTENCE,
    figure_links,
    gain_reading,
    oscillation_cell,
    oscillation_row_label,
    saturation_cell,
    simulate_all,
)
from pkmctl.output import markdown_table, write_csv, write_json

__all__ = ["BASELINES", "CAPTIONS", "PAPER", "PAPER_COLUMNS", "reproduce", "scenarios", "table"]

PAPER = {
    "ABG": {"x": [-1.47, 3.56], "z": [-0.49, 2.74], "signals": "More noisy"},
    "LL": {"x": [-4.39, 4.63], "z": [-0.49, 3.99], "signals": "More oscillating"},
    "HGO": {"x": [-12.07, 16.71], "z": [-1.55, 3.35], "signals": "Smoother"},
}
"""Table 6 of the paper (real robot, 15 G, DM): error peaks in mm and the control-signal remark."""

PAPER_COLUMNS = {"ABG": "table6_abg", "LL": "table6_ll", "HGO": "table6_hgo"}
BASELINES = {"FD": "finite_difference", "KF": "kalman"}

CAPTIONS = {
    "fig14_path_observers_15G": "Figure 14: one-cycle path in the x–z plane, DM with each observer, 15 G",
    "fig15_tracking_observers_15G": "Figure 15: one-cycle task-space tracking, 15 G",
    "fig16_errors_observers_15G": "Figure 16: task-space tracking errors, 15 G",
    "fig17_velocity_tracking_observers_15G": "Figure 17: one-cycle velocity of joints 1 and 2 — desired, "
                                             "true and estimated — and the velocity tracking errors, 15 G",
    "fig18_velocity_error_motor1_15G": ("Figure 18: velocity-estimation error, joint 1 "
                                        "(the paper's Motor 1), ±5 % limit"),
    "fig19_velocity_error_motor2_15G": ("Figure 19: velocity-estimation error, joint 2 "
                                        "(the paper's Motor 2), ±5 % limit"),
    "fig20_21_torques_observers_15G": "Figures 20–21: one-cycle torque applied to joints 1 and 2, 15 G",
}


def scenarios() -> dict:
    """The paper's three columns and the two baselines (marked as not in the paper)."""
    out = {label: paper_scenario(name) for label, name in PAPER_COLUMNS.items()}
    for label, kind in BASELINES.items():
        out[label] = paper_scenario("table6_hgo", [f"observer.kind={kind}"]).replace(
            name=f"table6_{kind}")
    return out


def _pair(v: list[float]) -> str:
    return f"[{v[0]:.2f}, {v[1]:.2f}]"


def table(metrics: dict) -> tuple[list[str], list[list], list[list]]:
    """Markdown and CSV rows of Table 6, ours beside the paper's.

    Parameters
    ----------
    metrics : dict
        ``Run.metrics()`` by observer label (``ABG``, ``LL``, ``HGO`` and the baselines).
    """
    header = ["Performance"]
    for label in metrics:
        header += [f"{label} (ours)", f"{label} (paper)"] if label in PAPER else [
            f"{label} (ours, not in the paper)"]
    rows, csv_rows = [], []
    for axis, title in (("x", "Error peaks (X) [mm]"), ("z", "Error peaks (Y, vertical) [mm]")):
        row = [title]
        for label, m in metrics.items():
            ours = m["measured"]["error_peaks_mm"][axis]
            row.append(_pair(ours))
            if label in PAPER:
                row.append(_pair(PAPER[label][axis]))
            csv_rows.append(["error_peaks_mm", axis, label, *ours,
                             *(PAPER[label][axis] if label in PAPER else ["", ""])])
        rows.append(row)

    def extra(title, key, fmt, paper=lambda label: "—"):
        row = [title]
        for label, m in metrics.items():
            row.append(fmt(m))
            if label in PAPER:
                row.append(paper(label))
            csv_rows.append([key, "", label, fmt(m), "", "", ""])
        rows.append(row)

    extra("Torque roughness RMS(Δτ) joint 1 / 2 [N·m]", "torque_roughness_Nm",
          lambda m: " / ".join(f"{v:.3f}" for v in m["torque_roughness_Nm"]),
          lambda label: PAPER[label]["signals"])
    extra("Peak velocity-estimation error joint 1 / 2 [% of amplitude]", "velocity_peak_percent",
          lambda m: " / ".join(f"{v:.2f}" for v in m["velocity_estimation"]["peak_percent"]),
          lambda label: "≤ 5")
    extra("RMS velocity-estimation error joint 1 / 2 [% of amplitude]", "velocity_rms_percent",
          lambda m: " / ".join(f"{v:.2f}" for v in m["velocity_estimation"]["rms_percent"]))
    extra("RMS tracking error x / z [mm]", "rms_mm",
          lambda m: f"{m['measured']['rms_mm']['x']:.2f} / {m['measured']['rms_mm']['z']:.2f}")
    extra("Peak abs. torque joint 1 / 2 [N·m]", "peak_abs_torque_Nm",
          lambda m: " / ".join(f"{v:.1f}" for v in m["peak_abs_torque_Nm"]),
          lambda label: "roughly similar")
    extra("Periods at the torque limit joint 1 / 2 [%]", "saturation_percent", saturation_cell)
    extra(oscillation_row_label(metrics), "residual_oscillation_platform_x_p2p_mm", oscillation_cell)
    return header, rows, csv_rows


def reproduce(out: Path, progress=None) -> list[Path]:
    """Run Table 6's scenarios and write the table, metrics, signals and figures into ``out``.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        ``progress(description)``, called before each stage (None: silent).
    """
    scs = scenarios()
    runs, metrics, written = simulate_all(scs, out, progress, "Table 6: DM, 15 G, ")
    header, rows, csv_rows = table(metrics)
    first = runs["ABG"]
    doc = [
        "# Table 6 — the Dual Mode controller with three velocity observers, 15 G\n",
        f"Simulated Par2 (rigid plant, quantized encoders {first.meta['encoder_resolution_rad']:.3g} rad, "
        f"T_s = {first.meta['Ts'] * 1e3:g} ms), 3 cycles, requested peak acceleration "
        f"{first.meta['peak_g_requested']:g} G (sampled reference: {first.meta['peak_g_sampled']:.4f} G). "
        "DM gains: Table 3. Observer gains: Table 5. "
        "FD (backward finite difference) and KF (steady-state Kalman filter, constant-acceleration "
        "model, quantization noise) are baselines that are not in the paper.\n",
        gain_reading(first.meta["gains_at"], first.meta["scenario"]["robot"]["gear_ratio"]) + "\n",
        JOINT_SENTENCE + "\n",
        "Errors are X_d − X from the measured joints through the DGM; z points down. The paper's values "
        "are from the real robot. \"Torque roughness\" is the RMS change of the applied torque from "
        "one period to the next, a number for the paper's remarks on the control signals.\n",
        markdown_table(header, rows),
    ]
    paper_runs = {label: runs[label] for label in PAPER}
    figs = figures.path_figure(paper_runs, out / "fig14_path_observers_15G", "One-cycle path, DM, 15 G")
    figs += figures.tracking_figure(paper_runs, out / "fig15_tracking_observers_15G",
                                    "One-cycle tracking, 15 G")
    figs += figures.error_figure(runs, out / "fig16_errors_observers_15G",
                                 "Task-space tracking errors, DM, 15 G")
    figs += figures.velocity_tracking_figure(paper_runs, out / "fig17_velocity_tracking_observers_15G",
                                             "Joint velocity, 15 G")
    for j in (0, 1):
        figs += figures.velocity_error_figure(runs, j, out / f"fig{18 + j}_velocity_error_motor{j + 1}_15G",
                                              "Velocity-estimation error, 15 G")
    figs += figures.torque_figure(paper_runs, out / "fig20_21_torques_observers_15G",
                                  "One-cycle torques, 15 G")
    doc.append(figure_links(figs, CAPTIONS))
    written.append(out / "table6.md")
    written[-1].write_text("\n".join(doc), encoding="utf-8")
    written.append(write_csv(out / "table6.csv",
                             ["metric", "axis", "observer", "ours_1", "ours_2", "paper_1", "paper_2"],
                             csv_rows))
    written.append(write_json(out / "table6_metrics.json", {
        "experiment": "table6", "gains_at": first.meta["gains_at"],
        "peak_g_requested": first.meta["peak_g_requested"],
        "peak_g_reference_measured": first.meta["peak_g_sampled"],
        "observers": {label: runs[label].meta["observer"] for label in runs},
        "runs": metrics, "paper": PAPER}))
    return written + figs
