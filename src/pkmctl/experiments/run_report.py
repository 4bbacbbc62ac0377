"""A Table-4-like table of any runs, simulated or from a robot: ``pkmctl report RUN.npz …``.

One column per run, the paper's rows (error peaks and errors around the stop points, per task axis,
from the measured joints), then RMS errors, peak torque, time at the torque limit and how it ended
(the supervisor's trip included); beside it, for the runs made on a robot, their timing: wake-up
lateness, compute and I/O (p50, p99, p99.9, max), missed deadlines and overruns.
"""

from __future__ import annotations

from pathlib import Path

from pkmctl.output import markdown_table, write_csv

__all__ = ["TIMING_ROWS", "notes", "timing_table", "write"]


def _pair(values, fmt="[{:.2f}, {:.2f}]") -> str:
    if any(v is None for v in values):
        return "—"
    return fmt.format(*values)


def _rows(label_runs: dict) -> tuple[list[str], list[list[str]], list[list]]:
    metrics = {label: run.metrics() for label, run in label_runs.items()}
    axes = next(iter(label_runs.values())).meta.get("axes", ["x", "z"])
    header = ["Performance"] + [f"{label} ({run.meta.get('source', 'simulation')})"
                                for label, run in label_runs.items()]
    md, csv_rows = [], []
    for metric, title, fmt in (("error_peaks_mm", "Error peaks", "[{:.2f}, {:.2f}]"),
                               ("stop_point_errors_mm", "Err. around stop points", "{:.2f} & {:.2f}")):
        for ax in axes:
            row = [f"{title} ({ax}) [mm]"]
            for label, m in metrics.items():
                values = m["measured"][metric][ax]
                row.append(_pair(values, fmt))
                csv_rows.append([metric, ax, label, *values])
            md.append(row)
    md.append(["RMS error " + " / ".join(axes) + " [mm]"] + [
        " / ".join(f"{m['measured']['rms_mm'][ax]:.2f}" for ax in axes) for m in metrics.values()])
    md.append(["Peak abs. torque per joint [N·m]"] + [" / ".join(f"{v:.1f}" for v in m["peak_abs_torque_Nm"])
                                               for m in metrics.values()])
    md.append(["Time at the torque limit [%]"] + [
        " / ".join(f"{100 * v:.1f}" for v in m["saturation"]["fraction"]) if "saturation" in m else "—"
        for m in metrics.values()])
    for label, m in metrics.items():
        for ax in axes:
            csv_rows.append(["rms_mm", ax, label, m["measured"]["rms_mm"][ax], ""])
    md += _robot_rows(label_runs)
    return header, md, csv_rows


def _outcome(run) -> str:
    """How the run ended: its outcome, and the supervisor's trip (acted on, or only monitored)."""
    outcome = run.meta.get("outcome", "completed")
    safety = run.meta.get("safety") if isinstance(run.meta.get("safety"), dict) else {}
    trip = safety.get("trip")
    if not isinstance(trip, dict):
        return outcome
    what = f"{trip.get('text', trip.get('reason'))} at t = {float(trip.get('t', 0.0)):.4f} s"
    if safety.get("mode") == "monitor":
        return f"{outcome}; would have tripped: {what}"
    return f"stopped by the supervisor: {what}" if outcome == "completed" else f"{outcome}: {what}"


def _robot_rows(label_runs: dict) -> list[list[str]]:
    """How each run ended."""
    return [["Outcome"] + [_outcome(r) for r in label_runs.values()]]


TIMING_ROWS = (("lateness", "Wake-up lateness"), ("compute", "Compute per period"),
               ("io", "Robot I/O per period"))


def timing_table(label_runs: dict) -> tuple[list[str], list[list[str]]] | None:
    """The timing of the runs made on a robot: lateness, compute and I/O percentiles (µs), missed
    deadlines and overruns (per 10⁴ periods); None when every run is a simulation.

    Parameters
    ----------
    label_runs : dict
        Label → Run (a run made on a robot has ``meta['timing']``).
    """
    robots = {label: run.meta["timing"] for label, run in label_runs.items()
              if isinstance(run.meta.get("timing"), dict)}
    if not robots:
        return None
    header = ["Timing"] + list(robots)

    def cell(stats, paced=True):
        if not paced or not isinstance(stats, dict) or stats.get("p50_us") is None:
            return "—"
        return " / ".join(f"{stats[k]:.1f}" for k in ("p50_us", "p99_us", "p99_9_us", "max_us"))

    rows = [["Periods"] + [str(t.get("periods", "—")) for t in robots.values()]]
    for key, title in TIMING_ROWS:
        rows.append([f"{title} p50 / p99 / p99.9 / max [µs]"] + [
            cell(t.get(key), key != "lateness" or t.get("paced", True)) for t in robots.values()])
    for key, title in (("missed_deadlines", "Missed deadlines"), ("overruns", "Overruns")):
        rate = key.replace("_deadlines", "") + "_per_1e4"
        rows.append([f"{title} (per 10⁴ periods)"] + [
            f"{t[key]} ({t[rate]:.2f})" if t.get("paced", True) else "— (unpaced)" for t in robots.values()])
    return header, rows


def notes(runs: dict) -> list[str]:
    """One line per run that ended before its reference (a supervisor's stop, a short log): its metrics
    cover only what it ran.

    Parameters
    ----------
    runs : dict of str to Run
        Label → run.
    """
    out = []
    for label, run in runs.items():
        windows = run.stop_windows
        t = run["t"]
        end = float(windows[:, 1].max()) if windows.size else float(t[-1])
        if t[-1] + 1.5 * float(run.meta.get("Ts", t[1] - t[0])) < end:
            out.append(f"{label} ends at t = {t[-1]:.4f} s, before its reference's last stop point "
                       f"({end:.4f} s): "
                       f"its errors and torques cover only that ({_outcome(run)})")
    return out


def write(runs: dict, out: Path) -> list[Path]:
    """Write ``report.md`` and ``report.csv`` of ``runs`` (label → Run) into ``out``, and, when some
    were made on a robot, their timing table (in ``report.md`` and ``report_timing.csv``).

    Parameters
    ----------
    runs : dict
        Label → Run.
    out : Path
        Folder to write into.
    """
    header, md, csv_rows = _rows(runs)
    text = ["# Runs compared\n", markdown_table(header, md),
            "Errors are X_d − X from the measured joints (the encoders through the direct geometric model), "
            "as in the paper's Table 4.\n"]
    timing = timing_table(runs)
    files = [out / "report.md", out / "report.csv"]
    if timing is not None:
        text += ["## Timing on the robot\n", markdown_table(*timing),
                 "Lateness: the wake-up after each period's deadline; compute: the compiled period; I/O: "
                 "reading and writing the robot. A missed deadline: the torque reached the robot after its "
                 "next sync; an overrun: the period's work ended after the next period's deadline.\n"]
        write_csv(out / "report_timing.csv", timing[0], timing[1])
        files.append(out / "report_timing.csv")
    (out / "report.md").write_text("\n".join(text), encoding="utf-8")
    write_csv(out / "report.csv", ["metric", "axis", "run", "value_1", "value_2"], csv_rows)
    return files
