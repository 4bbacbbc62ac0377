"""The calibration's outputs: the overlay, the JSON record, the Markdown report and its figures.

* ``calibrated.toml``: the estimated keys as scenario sections, which ``--with`` lays over any
  scenario (parameters that are not identifiable are left out: the scenario keeps its own values);
* ``calibration.json``: per parameter the prior, value, std (and ``std_replicates``, the noise
  replicates' part), 95 % interval with its quantile, bounds and verdict; the number of noise
  replicates that ran; the correlation matrix and singular values; the costs; per signal the NRMSE
  and the variance accounted for, before and after (and on the validation log); the model's
  settings and the costs in time;
* ``calibration.md`` (with how each std and interval was made) and ``signals.png`` (measured
  against the model before and after), ``residuals.png`` (the residual after, and its amplitude
  spectrum) and ``correlation.png``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pkmctl.calibrate.calibration import Calibration

__all__ = ["to_json", "write_outputs"]

UNITS = {"q_m": "rad", "tau": "N·m", "y_aux": "m/s²"}


def _replicates_std(cal, i: int) -> float | None:
    """Parameter ``i``'s standard deviation over the noise replicates alone, in its key's units (None:
    not estimated, or the parameter not fitted)."""
    noise = cal.fit.final.replicates
    if noise is None or not cal.fit.free[i] or not noise.size:
        return None
    k = int(np.flatnonzero(cal.fit.free).tolist().index(i))
    p, u = cal.params[i], cal.fit.u[i]
    return _num(abs(p.from_unit(min(u + noise[k], 1.0)) - p.from_unit(max(u - noise[k], 0.0))) / 2)


def _std_note(replicates: int) -> str:
    """How the report's standard deviations and intervals were made.

    Parameters
    ----------
    replicates : int
        Noise replicates that ran.
    """
    from pkmctl.calibrate.fit import JACKKNIFE_BLOCKS

    parts = (f"the Jacobian's sandwich's, a {JACKKNIFE_BLOCKS}-block jackknife's and the spread of "
             f"{replicates} noise replicates (the log simulated at the estimate, its noise and the model's "
             "redrawn, refitted)" if replicates else
             f"the Jacobian's sandwich's and a {JACKKNIFE_BLOCKS}-block jackknife's (no noise replicate ran)")
    return (f"Each std is the largest of {parts}; each interval is the widest of theirs, each part taking "
            "Student's quantile at its degrees of freedom (`interval_quantile` in calibration.json).")


def _quantile(cal, i: int) -> float | None:
    """The two-sided 95 % quantile of parameter ``i``'s interval (None: not fitted)."""
    if not cal.fit.free[i]:
        return None
    return _num(cal.fit.final.q95()[int(np.flatnonzero(cal.fit.free).tolist().index(i))])


def _unit(p, data) -> str:
    from pkmctl.scenario import unit_of

    return "periods" if p.key == "delay" else unit_of(p.key, data)


def _num(v) -> float | None:
    return float(v) if v is not None and math.isfinite(float(v)) else None


def to_json(cal: Calibration) -> dict:
    """Everything ``calibration.json`` records (module docstring).

    Parameters
    ----------
    cal : Calibration
        The closed-loop output-error calibration.
    """
    data = cal.logs[0].data
    names = [p.name for p in cal.params]
    params = []
    for i, p in enumerate(cal.params):
        params.append(
            {
                **p.to_json(),
                "unit": _unit(p, data),
                "prior": float(cal.prior[i]),
                "value": float(cal.value[i]),
                "std": _num(cal.std[i]),
                "std_replicates": _replicates_std(cal, i),
                "interval95": [_num(cal.interval[i, 0]), _num(cal.interval[i, 1])],
                "interval_quantile": _quantile(cal, i),
                "bounds": [p.low, p.high],
                "identifiable": bool(cal.identifiable[i]),
                "reason": cal.reasons[i] or None,
            }
        )
    first = cal.fit.first
    return {
        "method": "closed-loop output error (DIDIM-like): bounded least squares from a Latin-hypercube "
        "start, residuals weighted by noise estimated from the logs",
        "logs": [
            {
                "path": str(log.path),
                "samples": log.samples,
                "source": log.source,
                "signals": list(log.signals),
            }
            for log in cal.logs
        ],
        "parameters": params,
        "correlation": {"names": names, "matrix": first.corr.tolist()},
        "singular_values": first.singular.tolist(),
        "cost": {"prior": cal.fit.cost_prior, "global_start": cal.fit.cost_start, "final": cal.fit.cost},
        "delay_estimate_periods": cal.delay_scan,
        "encoder_noise_counts": cal.noise_counts,
        "noise_levels": [{k: v.tolist() for k, v in s.items()} for s in cal.sigmas],
        "fit": cal.figures,
        "validation": cal.validation,
        "model_settings": [{k: v for k, v in s} for s in (cal.model_settings or [])],
        "overlay": {k: v for k, v in cal.overlay_items()},
        "newey_west_lags": first.lags,
        "evaluations": cal.fit.evaluations,
        "global_points": cal.fit.global_points,
        "resumed_points": cal.fit.resumed,
        "noise_replicates": cal.fit.replicates_run,
        "workers": cal.workers,
        "seconds": {**cal.fit.seconds, "total": cal.seconds},
    }


def overlay_toml(cal: Calibration) -> str:
    """``calibrated.toml``: the overlay, with its provenance in comments.

    Parameters
    ----------
    cal : Calibration
        The closed-loop output-error calibration.
    """
    from pkmctl.scenario import _toml_value

    lines = ["# Calibrated by pkmctl calibrate (closed-loop output error) from:"]
    lines += [f"#   {log.path}" for log in cal.logs]
    skipped = [f"{p.name} ({why})" for p, why in zip(cal.params, cal.reasons, strict=True) if why]
    if skipped:
        lines.append(
            "# Not identifiable from these logs, left at the scenario's values: " + "; ".join(skipped)
        )
    sections: dict[str, list[str]] = {}
    for key, value in cal.overlay_items():
        section, name = key.split(".")
        sections.setdefault(section, []).append(f"{name} = {_toml_value(value)}")
    for section, body in sections.items():
        lines += ["", f"[{section}]", *body]
    return "\n".join(lines) + "\n"


def _fmt(v, digits: int = 4) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def markdown(cal: Calibration, js: dict) -> str:
    """``calibration.md``.

    Parameters
    ----------
    cal : Calibration
        The closed-loop output-error calibration.
    js : dict
        Its plain data (:func:`to_json`).
    """
    from pkmctl.output import markdown_table

    rows = []
    for p in js["parameters"]:
        lo, hi = p["interval95"]
        rows.append(
            [
                p["name"],
                p["unit"] or "—",
                _fmt(p["prior"]),
                _fmt(p["value"]),
                _fmt(p["std"], 3),
                f"[{_fmt(lo)}, {_fmt(hi)}]" if lo is not None else "—",
                f"[{_fmt(p['low'])}, {_fmt(p['high'])}]",
                "yes" if p["identifiable"] else f"**no**: {p['reason']}",
            ]
        )
    text = [
        "# Calibration",
        "",
        "Logs: " + ", ".join(f"`{log['path']}`" for log in js["logs"]),
        "",
        markdown_table(
            ["parameter", "unit", "prior", "value", "std", "95 % interval", "bounds", "identifiable"], rows
        ),
        f"Cost ½‖r‖²: prior {_fmt(js['cost']['prior'])}, global start {_fmt(js['cost']['global_start'])}, "
        f"final {_fmt(js['cost']['final'])}. Delay estimated first: {js['delay_estimate_periods']:.3f} "
        f"periods. Encoder noise from the log: {_fmt(js['encoder_noise_counts'], 3)} counts RMS.",
        "",
        _std_note(js["noise_replicates"]),
        "",
        "Singular values of the sensitivity matrix (unit-norm columns): "
        + ", ".join(f"{s:.3g}" for s in js["singular_values"]),
        "",
        "## Fit of the logged signals",
        "",
    ]
    for stage in ("before", "after"):
        for path, figs in js["fit"][stage].items():
            text.append(f"**{stage}** (`{path}`)\n")
            text.append(
                markdown_table(
                    ["signal", "NRMSE", "VAF %"],
                    [[k, _fmt(v["nrmse"], 3), _fmt(v["vaf_percent"], 6)] for k, v in figs.items()],
                )
            )
    if js["validation"]:
        v = js["validation"]
        text += ["## Validation (never fitted)", "", f"`{v['log']}`", ""]
        text.append(
            markdown_table(
                ["signal", "NRMSE before", "NRMSE after", "VAF % after"],
                [
                    [
                        k,
                        _fmt(v["before"].get(k, {}).get("nrmse"), 3),
                        _fmt(x["nrmse"], 3),
                        _fmt(x["vaf_percent"], 6),
                    ]
                    for k, x in v["after"].items()
                ],
            )
        )
    text += [
        "![signals](signals.png)",
        "",
        "![residuals](residuals.png)",
        "",
        "![correlation](correlation.png)",
        "",
        f"{js['evaluations']} model evaluations, {js['seconds']['total']:.1f} s in all.",
        "",
    ]
    return "\n".join(text)


def _signals_figure(cal: Calibration, path: Path) -> list[Path]:
    from pkmctl.plotting import save_figure, subplots

    log = cal.logs[0]
    names = list(log.signals)
    cols = log.signals[names[0]].shape[1]
    fig, axes = subplots(len(names), cols, figsize=(5 * cols, 2.6 * len(names)), squeeze=False)
    t = np.arange(log.samples) * log.Ts
    for r, name in enumerate(names):
        for c in range(log.signals[name].shape[1] if c_ok(log, name, cols) else 0):
            ax = axes[r][c]
            ax.plot(t, log.signals[name][:, c], "k", lw=1.2, label="measured")
            for stage, style in (("before", "C3--"), ("after", "C0-")):
                run = cal.runs[stage][0]
                if not isinstance(run, Exception):
                    sim = np.asarray(run[name])
                    sim = sim[:, None] if sim.ndim == 1 else sim
                    ax.plot(t[: sim.shape[0]], sim[: t.size, c], style, lw=0.8, label=f"model {stage}")
            ax.set(xlabel="t [s]", ylabel=f"{name}[{c + 1}] [{UNITS.get(name, '')}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle("Measured against simulated signals, before and after calibration")
    return save_figure(fig, path)


def c_ok(log, name, cols) -> bool:
    """Whether signal ``name`` fits the figure's grid of ``cols`` columns.

    Parameters
    ----------
    log : CalibrationLog
        The measured log.
    name : str
        Name of one of its signals.
    cols : int
        Columns of the figure's grid.
    """
    return log.signals[name].shape[1] <= cols


def _residuals_figure(cal: Calibration, path: Path) -> list[Path]:
    from pkmctl.plotting import save_figure, subplots

    log = cal.logs[0]
    run = cal.runs["after"][0]
    fig, (a1, a2) = subplots(1, 2, figsize=(11, 3.6))
    t = np.arange(log.samples) * log.Ts
    if not isinstance(run, Exception):
        for name, y in log.signals.items():
            sim = np.asarray(run[name])
            sim = sim[:, None] if sim.ndim == 1 else sim
            k = min(sim.shape[0], y.shape[0])
            sigma = cal.sigmas[0][name]
            for c in range(y.shape[1]):
                e = (y[:k, c] - sim[:k, c]) / sigma[c]
                a1.plot(t[:k], e, lw=0.6, label=f"{name}[{c + 1}]")
                f = np.fft.rfftfreq(k, log.Ts)
                a2.semilogy(
                    f[1:], np.abs(np.fft.rfft(e - e.mean()))[1:] * 2 / k, lw=0.6, label=f"{name}[{c + 1}]"
                )
    a1.set(
        xlabel="t [s]", ylabel="residual / noise level σ [-]", title="Weighted residuals after calibration"
    )
    a2.set(xlabel="frequency [Hz]", ylabel="amplitude [σ]", title="Their amplitude spectrum")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _correlation_figure(cal: Calibration, path: Path) -> list[Path]:
    from pkmctl.plotting import save_figure, subplots

    corr = cal.fit.first.corr
    names = [p.name for p in cal.params]
    fig, ax = subplots(figsize=(1.0 + 0.6 * len(names), 0.6 + 0.55 * len(names)))
    im = ax.imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f"{corr[i, j]:.2f}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=ax, label="correlation [-]")
    ax.set_title("Correlation of the estimates")
    return save_figure(fig, path)


def write_outputs(cal: Calibration, out: Path) -> list[Path]:
    """Write every output into ``out`` (a staging folder).

    Parameters
    ----------
    cal : Calibration
        The closed-loop output-error calibration.
    out : Path
        The staging folder, existing.
    """
    from pkmctl.output import write_json

    js = to_json(cal)
    files = [out / "calibrated.toml"]
    files[0].write_text(overlay_toml(cal), encoding="utf-8")
    files.append(write_json(out / "calibration.json", js))
    files += _signals_figure(cal, out / "signals")
    files += _residuals_figure(cal, out / "residuals")
    files += _correlation_figure(cal, out / "correlation")
    (out / "calibration.md").write_text(markdown(cal, js), encoding="utf-8")
    return [*files, out / "calibration.md"]
