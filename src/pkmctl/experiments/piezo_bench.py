"""Section 7.2's bench in its own setting: ``pkmctl reproduce piezo-bench``.

The paper's H∞ loop-shaping result comes from a bench (Figures 29–30): one patched arm fixed on a
base, an initial displacement field and a white-noise force, accelerometer feedback, the ±10 V →
0–400 V amplifier. It reports three findings: the loop was (1) effective around the nominal
operating point, (2) saturated outside it, and (3) with anti-windup, attenuated vibration "on the
whole operation domain". This experiment builds that bench (:mod:`pkmctl.vibration.bench`): Par2's
arm, bending as in ``vibration-control`` (40 Hz with the hubs held on the robot, ζ = 0.01, two
modes), clamped alone at its hub, with a pair of Smart Material MFC M-8528-P2 patches whose moment
per volt is derived from the datasheet (:data:`pkmctl.plant.piezo.MFC_M8528_P2`). It identifies the
reduced model and designs the loop there, then sweeps the amplitude (the initial tip deflection
``δ₀``, which also scales the white force) from where the amplifier never saturates to where it
saturates most of the time, with three controllers: none, H∞ without anti-windup, H∞ with the
observer-form anti-windup. Each finding is judged on the measured rows (:func:`findings`). The
sensitivity rows repeat the sweep with the patch's published range of free strain, with the
ideal-bonding k_p the robot's runs use, and with a narrow-band weight whose controller rings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pkmctl.experiments.runs import figure_links
from pkmctl.lti import modal_damping
from pkmctl.output import markdown_table, write_csv, write_json
from pkmctl.plant import piezo
from pkmctl.plant.accelerometer import Accelerometer
from pkmctl.plant.bending import Bending
from pkmctl.plant.clamped_arm import clamped_arm
from pkmctl.plotting import save_figure, subplots
from pkmctl.robots import Par2
from pkmctl.vibration import bench as vb

__all__ = [
    "AMPLITUDES_MM", "BAND", "CAPTIONS", "CSV_HEADER", "DEEP", "EFFECTIVE", "FORCED_FRACTION", "FORCED_S",
    "F_BEND", "MODES", "NOMINAL", "RELEASE_S", "TRANSIENT_S", "VARIANTS", "Variant", "WINDUP", "ZETA",
    "anti_windup_gain", "bench_summary", "csv_rows", "design_figure", "findings", "markdown", "onset_mm",
    "paper_bench", "reproduce", "study", "sweep", "sweep_figure", "time_figure", "windup_figure"
]

AMPLITUDES_MM = (0.025, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2)
"""Initial tip deflections of the sweep, mm (at 3.2 mm the root strain of the arm is about 1000 ppm,
the MFC's linear-elastic limit, and the accelerometer reads up to about 80 % of its ±200 g)."""
FORCED_FRACTION = 0.25
"""The white-force test's open-loop stationary RMS tip deflection, as a fraction of ``δ₀``."""
RELEASE_S, FORCED_S, TRANSIENT_S = 0.5, 2.0, 0.2
"""Lengths of the release and the white-force runs, and the white-force run's transient (left out of its
RMS), s."""
BAND = 0.05
"""Settling band, a fraction of the initial deflection."""
EFFECTIVE = 20.0
"""Finding (1) holds if the loop cuts both the settling time and the white-force RMS by at least this, %."""
DEEP = 0.5
"""The white-force test is deeply saturated when the amplifier is at its limit this fraction of the time."""
WINDUP = 10.0
"""Anti-windup counts as making a difference when it shortens a settling time by this much (%) and by more
than a period of the arm's first mode (the metric's resolution is half a period), or cuts an RMS by half
of it."""
F_BEND, ZETA, MODES = 40.0, 0.01, 2
"""The arm's bending as the robot's runs configure it (held frequency on the robot, Hz; ζ; modes)."""


@dataclass(frozen=True)
class Variant:
    """One bench-and-design of the study.

    Parameters
    ----------
    label : str
        Its name in the tables.
    free_strain_per_volt : float, optional
        The MFC's free strain per volt, 1/V (None: the datasheet's middle value).
    ideal_bonding : bool
        The robot's patches instead of the MFC: 50 mm PZT pairs with the ideal-bonding k_p
        (:data:`pkmctl.plant.piezo.K_P_DEFAULT`) at the robot's abscissas.
    weight_zeta : float
        Damping of the design's band-pass weight.
    """

    label: str
    free_strain_per_volt: float | None = None
    ideal_bonding: bool = False
    weight_zeta: float = 0.7

    @property
    def bench_key(self) -> tuple:
        """What sets the bench (variants with the same key share one arm and one identification)."""
        return self.free_strain_per_volt, self.ideal_bonding


NOMINAL = Variant("MFC M-8528-P2, 1.2 ppm/V (datasheet)")
VARIANTS = (NOMINAL, Variant("MFC at 1.1 ppm/V (datasheet's low end)", free_strain_per_volt=1.1e-6),
            Variant("MFC at 1.3 ppm/V (datasheet's high end)", free_strain_per_volt=1.3e-6),
            Variant("ideal bonding of 50 × 30 mm PZT (the robot's k_p = 0.010 N·m/V)", ideal_bonding=True),
            Variant("narrow-band weight (ζ_w = 0.05)", weight_zeta=0.05))
"""The sensitivity rows (the first is the nominal bench)."""


def paper_bench(variant: Variant = NOMINAL) -> vb.Bench:
    """The bench of the module docstring for ``variant``.

    Parameters
    ----------
    variant : Variant
        Its patch (the MFC at a free strain per volt, or the robot's ideal-bonding pair).
    """
    robot, bending = Par2(), Bending(F_BEND, ZETA, MODES)
    sheet = piezo.MFC_M8528_P2
    if variant.free_strain_per_volt is not None:
        sheet = replace(sheet, free_strain_per_volt=variant.free_strain_per_volt)
    if variant.ideal_bonding:
        k_p, x = piezo.K_P_DEFAULT, piezo.PATCH_X_DEFAULT
    else:
        k_p = sheet.pair_moment_per_volt(piezo.ARM_SECTION_HEIGHT, bending.rigidity(robot))
        x = (0.02, 0.02 + sheet.length)
    return vb.Bench(clamped_arm(robot, bending, piezo.PiezoPatches(k_p, x), Accelerometer()))


def sweep(bench: vb.Bench, d: vb.BenchDesign, amplitudes_mm, seed: int = 0, keep=()) -> tuple[list, dict]:
    """Both tests at every amplitude with every controller.

    Parameters
    ----------
    bench : Bench
        The bench.
    d : BenchDesign
        The loop.
    amplitudes_mm : sequence of float
        Initial tip deflections, mm.
    seed : int
        Seed of the white force and the accelerometer's noise (the same for every controller).
    keep : sequence of float
        Amplitudes whose signals are kept, mm.

    Returns
    -------
    rows : list of dict
        One per amplitude and controller: both tests' :func:`pkmctl.vibration.bench.metrics` and the cuts.
    kept : dict
        The kept signals by ``(test, amplitude, controller)``.
    """
    rows, kept = [], {}
    for a in amplitudes_mm:
        for name, (on, aw) in vb.CONTROLLERS.items():
            loop = d if on else None
            rel = vb.release(bench, 1e-3 * a, loop, aw, seed, RELEASE_S)
            frc = vb.forced(bench, 1e-3 * a * FORCED_FRACTION, loop, aw, seed, FORCED_S)
            rows.append({"amplitude_mm": a, "controller": name, "release": vb.metrics(bench, rel, BAND),
                         "forced": vb.metrics(bench, frc, BAND, TRANSIENT_S)})
            if a in keep:
                kept[("release", a, name)], kept[("forced", a, name)] = rel, frc
    for row in rows:
        ref = next(r for r in _at(rows, "no control") if r["amplitude_mm"] == row["amplitude_mm"])
        row["cut_settling_pct"] = 100.0 * (1.0 - _settle(row) / _settle(ref))
        row["cut_rms_pct"] = 100.0 * (1.0 - row["forced"]["rms_tip_mm"] / ref["forced"]["rms_tip_mm"])
    return rows, kept


def _settle(row) -> float:
    """The release's settling time, s (a run that did not settle: the end of its record)."""
    s = row["release"]["settling_s"]
    return RELEASE_S if s is None else s


def _at(rows, name):
    return [r for r in rows if r["controller"] == name]


def _linear(aw: list, naw: list) -> list[dict]:
    """The rows of ``aw`` at the amplitudes where neither loop's amplifier saturates in either test."""
    return [a for a, n in zip(aw, naw, strict=True)
            if max(a["release"]["saturated_s"], a["forced"]["saturated_s"], n["release"]["saturated_s"],
                   n["forced"]["saturated_s"]) == 0.0]


def anti_windup_gain(aw: list, naw: list, period_s: float) -> dict:
    """What anti-windup buys over no anti-windup: its largest cut of the settling time and of an RMS (%),
    and whether it makes a difference (:data:`WINDUP`).

    Parameters
    ----------
    aw, naw : list of dict
        The rows with and without anti-windup, amplitude by amplitude.
    period_s : float
        The arm's first period, s.
    """
    pairs = list(zip(aw, naw, strict=True))
    settle = [(100 * (1 - _settle(a) / _settle(n)), _settle(n) - _settle(a)) for a, n in pairs]
    rms = [100 * (1 - a[t]["rms_tip_mm"] / n[t]["rms_tip_mm"]) for a, n in pairs
           for t in ("release", "forced")]
    matters = any(c >= WINDUP and dt > period_s for c, dt in settle) or max(rms) >= WINDUP / 2
    return {"settling_pct": max(settle)[0], "rms_pct": max(rms), "matters": matters}


def _effective(lin: list) -> dict:
    """Finding (1): where neither loop saturates, both cuts are at least :data:`EFFECTIVE`."""
    name = "(1) effective around the nominal point"
    if not lin:
        return {"finding": name, "holds": False, "evidence": "the amplifier saturates at every amplitude"}
    cs, cr = min(r["cut_settling_pct"] for r in lin), min(r["cut_rms_pct"] for r in lin)
    return {"finding": name, "holds": cs >= EFFECTIVE and cr >= EFFECTIVE,
            "evidence": f"where the amplifier never saturates (δ₀ ≤ {max(r['amplitude_mm'] for r in lin):g} "
                        f"mm) the loop cuts the settling time by {cs:.0f} % and the white-force RMS by "
                        f"{cr:.0f} % at least (asked: {EFFECTIVE:g} % each)"}


def _saturated(lin: list, top: dict, top_naw: dict) -> dict:
    """Finding (2): at the largest amplitude the amplifier is deeply saturated in the white-force test
    (:data:`DEEP`) and the loop's RMS cut is below the linear range's (the settling time is reported)."""
    cs = min((r["cut_settling_pct"] for r in lin), default=math.nan)
    cr = min((r["cut_rms_pct"] for r in lin), default=math.nan)
    sat = max(top["forced"]["saturated_fraction"], top_naw["forced"]["saturated_fraction"])
    return {"finding": "(2) saturated outside it",
            "holds": sat >= DEEP and top["cut_rms_pct"] < cr,
            "evidence": f"at δ₀ = {top['amplitude_mm']:g} mm the amplifier is at its limit "
                        f"{100 * sat:.0f} % of the white-force run and "
                        f"{1e3 * top['release']['saturated_s']:.0f} ms of the release; the loop's cuts fall "
                        f"to {top['cut_settling_pct']:.0f} % (settling) and {top['cut_rms_pct']:.0f} % "
                        f"(RMS), from {cs:.0f} % and {cr:.0f} % in the linear range"}


def _attenuates(rows: list) -> bool:
    return all(r["cut_settling_pct"] > 0 and r["cut_rms_pct"] > 0 for r in rows)


def _whole_domain(aw: list, naw: list, period_s: float) -> dict:
    """Finding (3): with anti-windup, both cuts are positive at every amplitude; and what anti-windup buys."""
    name = "(3) with anti-windup, attenuation on the whole operation domain"
    gain, without = anti_windup_gain(aw, naw, period_s), _attenuates(naw)
    if not _attenuates(aw):
        return {"finding": name, "holds": False, "anti_windup": gain,
                "attenuates_without_anti_windup": without,
                "evidence": "with anti-windup the loop is worse than no control at some amplitude"}
    worst = min(naw, key=lambda r: r["cut_settling_pct"])
    role = ("without anti-windup the loop is worse than no control at some amplitude" if not without else
            f"without anti-windup it attenuates everywhere too (its smallest settling cut "
            f"{worst['cut_settling_pct']:.0f} %, at {worst['amplitude_mm']:g} mm)")
    return {"finding": name, "holds": True, "anti_windup": gain, "attenuates_without_anti_windup": without,
            "evidence": f"with anti-windup the loop beats no control at every amplitude in both tests "
                        f"(smallest cuts {min(r['cut_settling_pct'] for r in aw):.0f} % settling, "
                        f"{min(r['cut_rms_pct'] for r in aw):.0f} % RMS); {role}; anti-windup's largest "
                        f"advantage: {gain['settling_pct']:.0f} % on the settling time, "
                        f"{gain['rms_pct']:.0f} % on an RMS, "
                        + ("a difference" if gain["matters"] else "none that matters")}


def findings(rows: list, mode_hz: float) -> list[dict]:
    """The paper's three findings judged on the measured rows (each ``{"finding", "holds", "evidence"}``).

    Parameters
    ----------
    rows : list of dict
        :func:`sweep`'s rows.
    mode_hz : float
        The arm's first mode, Hz (the settling time's resolution is half its period).
    """
    aw, naw = _at(rows, "H∞, anti-windup"), _at(rows, "H∞, no anti-windup")
    lin = _linear(aw, naw)
    return [_effective(lin), _saturated(lin, aw[-1], naw[-1]), _whole_domain(aw, naw, 1.0 / mode_hz)]


def onset_mm(rows: list) -> float | None:
    """The smallest amplitude at which a loop's amplifier saturates in either test, mm (None: never).

    Parameters
    ----------
    rows : list of dict
        The sweep's rows (:func:`sweep`): per amplitude (mm) and controller, the release and forced tests.
    """
    hits = [r["amplitude_mm"] for r in rows if r["controller"] != "no control"
            and max(r["release"]["saturated_s"], r["forced"]["saturated_s"]) > 0]
    return min(hits) if hits else None


def bench_summary(bench: vb.Bench, d: vb.BenchDesign) -> dict:
    """The bench's arm, patches and loop as numbers.

    Parameters
    ----------
    bench : Bench
        The clamped arm, its patches and sampling.
    d : BenchDesign
        The identification and the H∞ design on it.
    """
    arm = bench.arm
    return {"length_m": arm.length, "rho_kg_m": arm.rho, "EI_Nm2": arm.EI,
            "modes_hz": arm.frequencies_hz().tolist(),
            "analytic_modes_hz": arm.analytic_frequencies_hz().tolist(),
            "damping": arm.damping_ratios().tolist(), "k_p_Nm_V": arm.patches.k_p,
            "patch_x_m": list(arm.patches.x), "modal_force_N_V": arm.patch_force().tolist(),
            "identified_hz": d.fit.frequencies_hz.tolist(), "identified_damping": d.fit.damping.tolist(),
            "fit_relative_error": d.fit.relative_error, "weight_gain_V_per_m_s2": d.weight_gain,
            "epsilon_max": d.design.epsilon_max, "epsilon_claimed": d.design.epsilon_claimed,
            "epsilon_achieved": d.design.achieved_margin(), "on_bench": d.on_bench(bench),
            "controller_min_damping": float(modal_damping(d.design.K.poles(), bench.Ts)[1].min())}


def study(variant: Variant, amplitudes_mm, keep=(), identified=None) -> dict:
    """The sweep of one variant: its bench, design, rows, findings (and kept signals).

    Parameters
    ----------
    variant : Variant
        The bench and design.
    amplitudes_mm : sequence of float
        Initial tip deflections, mm (ascending).
    keep : sequence of float
        Amplitudes whose signals are kept, mm.
    identified : tuple, optional
        An identification of the same bench to reuse (:func:`pkmctl.vibration.bench.identify`).
    """
    bench = paper_bench(variant)
    d = vb.design(bench, vb.SHAPED_PEAK, weight_zeta=variant.weight_zeta, identified=identified)
    rows, kept = sweep(bench, d, amplitudes_mm, keep=keep)
    return {"bench": bench, "design": d, "rows": rows, "kept": kept, "onset_mm": onset_mm(rows),
            "findings": findings(rows, bench.arm.frequencies_hz()[0]), "summary": bench_summary(bench, d)}


def reproduce(out: Path, progress=None, amplitudes_mm=AMPLITUDES_MM, sensitivity: bool = True) -> list[Path]:
    """Write ``piezo-bench.md``, ``piezo-bench.csv``, ``piezo-bench.json`` and the figures.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        Called before each of the three stages.
    amplitudes_mm : tuple of float
        Initial tip deflections of the sweep, mm.
    sensitivity : bool
        Run the sensitivity variants.

    Returns
    -------
    list of Path
        The files written.
    """
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda s: None)
    amplitudes_mm = tuple(sorted(amplitudes_mm))
    shown = (amplitudes_mm[min(2, len(amplitudes_mm) - 1)], amplitudes_mm[-1])
    say("Piezo bench: identification and H∞ design on the clamped arm, the sweep")
    nominal = study(NOMINAL, amplitudes_mm, keep=shown)
    say("Piezo bench: sensitivity to the patch and the weight")
    same = (nominal["design"].fit, nominal["design"].u, nominal["design"].y)
    others = [study(v, amplitudes_mm, keep=shown[1:],
                    identified=same if v.bench_key == NOMINAL.bench_key else None)
              for v in VARIANTS[1:]] if sensitivity else []
    say("Piezo bench: figures and report")
    figs = design_figure(nominal, out) + sweep_figure(nominal, out) + time_figure(nominal, *shown, out)
    if others:
        figs += windup_figure(others[-1], VARIANTS[-1].label, shown[1], out)
    summary = {"amplitudes_mm": list(amplitudes_mm), "band": BAND, "forced_fraction": FORCED_FRACTION,
               "durations_s": {"release": RELEASE_S, "forced": FORCED_S, "transient": TRANSIENT_S},
               "shaped_peak": vb.SHAPED_PEAK, "patch": _patch(),
               "variants": [_variant(v, s) for v, s in zip(VARIANTS, [nominal, *others], strict=False)]}
    md = markdown(summary) + "\n" + figure_links(figs, CAPTIONS)
    (out / "piezo-bench.md").write_text(md, encoding="utf-8")
    return [out / "piezo-bench.md", write_csv(out / "piezo-bench.csv", CSV_HEADER, csv_rows(summary)),
            write_json(out / "piezo-bench.json", summary), *figs]


def _variant(v: Variant, s: dict) -> dict:
    return {"label": v.label, "weight_zeta": v.weight_zeta, "bench": s["summary"], "rows": s["rows"],
            "findings": s["findings"], "onset_mm": s["onset_mm"]}


def _patch() -> dict:
    sheet = piezo.MFC_M8528_P2
    return {"name": sheet.name, "source": sheet.source, "modulus_Pa": sheet.modulus,
            "free_strain_per_volt": sheet.free_strain_per_volt, "width_m": sheet.width,
            "thickness_m": sheet.thickness, "blocked_force_N_V": sheet.blocked_force_per_volt(),
            "ideal_k_p_Nm_V": sheet.pair_moment_per_volt(piezo.ARM_SECTION_HEIGHT),
            "arm_section_m": piezo.ARM_SECTION_HEIGHT}


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------

CSV_HEADER = ["variant", "amplitude_mm", "controller", "settling_ms", "rms_tip_release_mm",
              "saturated_release_ms", "rms_tip_forced_mm", "rms_accel_forced_m_s2", "saturated_forced_pct",
              "peak_amplifier_V", "peak_accel_m_s2", "cut_settling_pct", "cut_rms_pct"]
"""The columns of ``piezo-bench.csv`` (an empty settling time: not settled within the record)."""


def csv_rows(summary: dict) -> list[list]:
    """One CSV row per variant, amplitude and controller (:data:`CSV_HEADER`).

    Parameters
    ----------
    summary : dict
        The study's plain data (built by :func:`reproduce`: amplitudes, durations and the variants' rows).
    """
    out = []
    for v in summary["variants"]:
        for r in v["rows"]:
            rel, frc = r["release"], r["forced"]
            out.append([v["label"], r["amplitude_mm"], r["controller"],
                        "" if rel["settling_s"] is None else 1e3 * rel["settling_s"], rel["rms_tip_mm"],
                        1e3 * rel["saturated_s"], frc["rms_tip_mm"], frc["rms_accel_m_s2"],
                        100 * frc["saturated_fraction"],
                        max(rel["peak_amplifier_V"], frc["peak_amplifier_V"]),
                        max(rel["peak_accel_m_s2"], frc["peak_accel_m_s2"]), r["cut_settling_pct"],
                        r["cut_rms_pct"]])
    return out


_HEADER = ["δ₀ [mm]", "controller", f"settling ±{100 * BAND:g} % [ms]", "release RMS [mm]",
           "release saturated [ms]", "white-force RMS [mm]", "white-force accel RMS [m/s²]",
           "white-force saturated [%]", "cut settling / RMS [%]"]


def _cells(r: dict) -> list[str]:
    s = r["release"]["settling_s"]
    cut = "—" if r["controller"] == "no control" else f"{r['cut_settling_pct']:.0f} / {r['cut_rms_pct']:.0f}"
    return [f"{r['amplitude_mm']:g}", r["controller"], "not settled" if s is None else f"{1e3 * s:.1f}",
            f"{r['release']['rms_tip_mm']:.4f}", f"{1e3 * r['release']['saturated_s']:.1f}",
            f"{r['forced']['rms_tip_mm']:.4f}", f"{r['forced']['rms_accel_m_s2']:.1f}",
            f"{100 * r['forced']['saturated_fraction']:.0f}", cut]


def _introduction(summary: dict) -> list[str]:
    nom = summary["variants"][0]
    b, p = nom["bench"], summary["patch"]
    ob, dur = b["on_bench"], summary["durations_s"]
    lightest = ", ".join(f"{f:.1f} Hz (ζ = {z:.3f})"
                         for f, z in zip(ob["modes_hz"], ob["damping"], strict=True))
    modes = ", ".join(f"{f:.1f}" for f in b["modes_hz"])
    damping = ", ".join(f"{z:.3f}" for z in b["damping"])
    return ["# The piezo bench of section 7.2, in its own setting\n",
            f"One arm of Par2 clamped at its hub on a base, alone: the robot's assumed-modes beam "
            f"({b['length_m']:g} m, ρ = {b['rho_kg_m']:.3f} kg/m, EI = {b['EI_Nm2']:.0f} N·m²; modes at "
            f"{modes} Hz, ζ = {damping}), a pair of patches ({p['name']}) from {b['patch_x_m'][0]:g} to "
            f"{b['patch_x_m'][1]:g} m behind the ±10 V → 0–400 V amplifier (1 kHz), an accelerometer at the "
            "tip (±200 g, 100 µg/√Hz, 1 kHz), 2 kHz sampling.\n",
            f"**Patch authority.** From the datasheet ({p['source']}): E₁ = {p['modulus_Pa'] / 1e9:.1f} GPa, "
            f"free strain {1e6 * p['free_strain_per_volt']:.1f} ppm/V, section {1e3 * p['width_m']:.0f} × "
            f"{1e3 * p['thickness_m']:.2f} mm: a blocked force of {p['blocked_force_N_V']:.3f} N/V. A pair "
            f"on the {1e3 * p['arm_section_m']:.0f} mm arm section gives {p['ideal_k_p_Nm_V']:.4f} N·m/V "
            f"with ideal bonding, **k_p = {b['k_p_Nm_V']:.4f} N·m/V** against the arm's finite stiffness "
            "(`docs/vibration.md`).\n",
            f"**Identification and design on the bench.** A 3 V periodic PRBS into the amplifier, the tip "
            f"accelerometer out: fitted mode {b['identified_hz'][0]:.1f} Hz, ζ = "
            f"{b['identified_damping'][0]:.3f} (relative fit error {b['fit_relative_error']:.3f}). Discrete "
            f"Glover–McFarlane design, the shaped plant peaking at {summary['shaped_peak']:g} (weight "
            f"{b['weight_gain_V_per_m_s2']:.4f} V/(m/s²)): "
            f"ε_max = {b['epsilon_max']:.3f}, claimed {b['epsilon_claimed']:.3f}, achieved "
            f"{b['epsilon_achieved']:.3f}. On the bench's true arm (both modes) the loop is "
            f"{'stable' if ob['stable'] else 'UNSTABLE'}; its lightest modes: {lightest}.\n",
            f"**Tests.** *Release*: the arm let go from the static deflection under a tip force (initial tip "
            f"deflection δ₀) under a weak white tip force (open-loop RMS 1 % of δ₀), {dur['release']:g} s; "
            f"the settling time into ±{100 * summary['band']:g} % of δ₀. *White force*: from rest, a white "
            f"tip force whose open-loop stationary RMS tip deflection is {summary['forced_fraction']:g} δ₀, "
            f"{dur['forced']:g} s, the RMS after {dur['transient']:g} s. Cuts are against no control at the "
            "same δ₀ (a run that does not settle counts as settling at the end of its record).\n"]


def markdown(summary: dict) -> str:
    """The report section.

    Parameters
    ----------
    summary : dict
        The study's plain data (built by :func:`reproduce`: amplitudes, durations and the variants' rows).
    """
    nom = summary["variants"][0]
    lines = [*_introduction(summary), "**The paper's three findings, measured:**\n",
             markdown_table(["finding", "verdict", "measured"],
                            [[f["finding"], "**holds**" if f["holds"] else "**does not hold**", f["evidence"]]
                             for f in nom["findings"]]),
             f"**Sweep** ({nom['label']}):\n", markdown_table(_HEADER, [_cells(r) for r in nom["rows"]])]
    if len(summary["variants"]) > 1:
        top = nom["rows"][-1]["amplitude_mm"]
        lines += ["**Sensitivity** (each row its own bench, identification, design and sweep):\n",
                  markdown_table(["variant", "k_p [N·m/V]", "first saturating δ₀ [mm]",
                                  "linear cut settling / RMS [%]",
                                  f"at δ₀ = {top:g} mm: cut settling / RMS, no AW → AW [%]", "(1)", "(2)",
                                  "(3)", "anti-windup matters"],
                                 [_sensitivity_row(v) for v in summary["variants"]])]
    return "\n".join(lines)


def _sensitivity_row(v: dict) -> list[str]:
    aw, naw = _at(v["rows"], "H∞, anti-windup"), _at(v["rows"], "H∞, no anti-windup")
    verdicts = ["yes" if f["holds"] else "no" for f in v["findings"]]
    onset = "never" if v["onset_mm"] is None else f"{v['onset_mm']:g}"
    return [v["label"], f"{v['bench']['k_p_Nm_V']:.4f}", onset,
            f"{aw[0]['cut_settling_pct']:.0f} / {aw[0]['cut_rms_pct']:.0f}",
            f"{naw[-1]['cut_settling_pct']:.0f} / {naw[-1]['cut_rms_pct']:.0f} → "
            f"{aw[-1]['cut_settling_pct']:.0f} / {aw[-1]['cut_rms_pct']:.0f}", *verdicts,
            "yes" if v["findings"][2]["anti_windup"]["matters"] else "no"]


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

_STYLE = {"no control": ("k", "o"), "H∞, no anti-windup": ("C3", "s"), "H∞, anti-windup": ("C0", "^")}


def design_figure(study_: dict, out: Path) -> list[Path]:
    """The identified model against its PRBS experiment and the true arm; the tip compliance with and
    without the loop (the true arm, no saturation).

    Parameters
    ----------
    study_ : dict
        One variant's study (:func:`study`: its bench, design, sweep rows and kept time series).
    out : Path
        Folder to write the figure into.
    """
    from pkmctl.vibration import reduced_model as rm

    bench, d = study_["bench"], study_["design"]
    fr = rm.frequency_response(d.u, d.y, 1.0 / bench.Ts, d.u.size // 4)
    band = (fr.f_hz > 5) & (fr.f_hz < 950)
    f = np.geomspace(5.0, 990.0, 500)
    G = bench.model
    true = G.freqresp(f)
    fig, ax = subplots(1, 2, figsize=(13, 4.4))
    ax[0].loglog(fr.f_hz[band], np.abs(fr.response[band]), ".", ms=2, color="0.6",
                 label="experiment (PRBS, accelerometer noise)")
    ax[0].loglog(f, np.abs(true[:, 0, 0]), "k", lw=0.8, label="the bench's arm (both modes)")
    ax[0].loglog(f, np.abs(d.fit.freqresp(f)), "C0--",
                 label=f"reduced model: {d.fit.frequencies_hz[0]:.1f} Hz, ζ = {d.fit.damping[0]:.3f}")
    ax[0].set(xlabel="frequency [Hz]", ylabel="|accelerometer / amplifier input| [(m/s²)/V]",
              title="Identification on the bench")
    ax[1].loglog(f, 1e3 * np.abs(true[:, 1, 1]), "k", label="no control")
    ax[1].loglog(f, 1e3 * np.abs(_closed_compliance(G, d.design.K, f)), "C0", label="H∞ loop (linear range)")
    ax[1].set(xlabel="frequency [Hz]", ylabel="|tip deflection / tip force| [mm/N]",
              title="Tip compliance of the clamped arm")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    return save_figure(fig, out / "piezo_bench_design")


def _closed_compliance(G, K, f) -> np.ndarray:
    """Tip deflection per tip force with ``u = K y`` closed (``G``: inputs [v, w], outputs [y, tip])."""
    Gf, Kf = G.freqresp(f), K.freqresp(f)[:, 0, 0]
    return Gf[:, 1, 1] + Gf[:, 1, 0] * Kf * Gf[:, 0, 1] / (1 - Gf[:, 0, 0] * Kf)


def sweep_figure(study_: dict, out: Path) -> list[Path]:
    """Settling time, RMS, their cuts and the saturation against the amplitude, per controller.

    Parameters
    ----------
    study_ : dict
        One variant's study (:func:`study`: its bench, design, sweep rows and kept time series).
    out : Path
        Folder to write the figure into.
    """
    rows = study_["rows"]
    fig, ax = subplots(2, 2, figsize=(12, 8.5))
    for name, (color, marker) in _STYLE.items():
        sel = _at(rows, name)
        a = [r["amplitude_mm"] for r in sel]
        kw = {"color": color, "marker": marker, "label": name}
        ax[0, 0].semilogx(a, [1e3 * _settle(r) for r in sel], **kw)
        ax[0, 1].loglog(a, [r["forced"]["rms_tip_mm"] for r in sel], **kw)
        ax[1, 1].semilogx(a, [100 * r["forced"]["saturated_fraction"] for r in sel], **kw)
        if name != "no control":
            ax[1, 0].semilogx(a, [r["cut_settling_pct"] for r in sel], ls="--",
                              **{**kw, "label": f"{name}: settling"})
            ax[1, 0].semilogx(a, [r["cut_rms_pct"] for r in sel],
                              **{**kw, "label": f"{name}: white-force RMS"})
    ax[0, 0].set(xlabel="initial tip deflection δ₀ [mm]", title="Release test",
                 ylabel=f"settling time into ±{100 * BAND:g} % of δ₀ [ms]")
    ax[0, 1].set(xlabel=f"initial tip deflection δ₀ [mm] (white force: open-loop RMS {FORCED_FRACTION:g} δ₀)",
                 ylabel="RMS tip deflection [mm]", title="White-force test")
    ax[1, 0].axhline(0, color="k", lw=0.6)
    ax[1, 0].set(xlabel="initial tip deflection δ₀ [mm]", ylabel="cut against no control [%]",
                 title="What the loop buys")
    ax[1, 1].set(xlabel="initial tip deflection δ₀ [mm]", title="Saturation, white-force test",
                 ylabel="amplifier at its ±10 V input limit [% of the run]")
    for a in ax.ravel():
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    return save_figure(fig, out / "piezo_bench_sweep")


def time_figure(study_: dict, linear_mm: float, deep_mm: float, out: Path) -> list[Path]:
    """Release responses at a linear and a saturated amplitude: tip deflection and amplifier output.

    Parameters
    ----------
    study_ : dict
        One variant's study (:func:`study`: its bench, design, sweep rows and kept time series).
    linear_mm, deep_mm : float
        The linear and the saturated initial tip deflections shown (mm), among the kept ones.
    out : Path
        Folder to write the figure into.
    """
    kept = study_["kept"]
    fig, ax = subplots(2, 2, figsize=(13, 7.5), sharex=True)
    for j, a in enumerate((linear_mm, deep_mm)):
        for name, (color, _) in _STYLE.items():
            s = kept[("release", a, name)]
            ax[0, j].plot(1e3 * s["t"], 1e3 * s["tip_m"], color=color, lw=0.8, label=name)
            ax[1, j].plot(1e3 * s["t"], s["amplifier_output_V"], color=color, lw=0.8, label=name)
        for limit in (0.0, 400.0):
            ax[1, j].axhline(limit, color="0.5", lw=0.5, ls=":")
        ax[0, j].set(ylabel="tip deflection [mm]", title=f"Release from δ₀ = {a:g} mm")
        ax[1, j].set(xlabel="time [ms]", ylabel="amplifier output [V] (range 0–400 V)")
        ax[0, j].set_xlim(0, 250)
    for a in ax.ravel():
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return save_figure(fig, out / "piezo_bench_time")


def windup_figure(study_: dict, label: str, deep_mm: float, out: Path) -> list[Path]:
    """A variant whose controller winds up: its settling time against the amplitude, and its release from
    ``deep_mm`` mm, per controller.

    Parameters
    ----------
    study_ : dict
        One variant's study (:func:`study`: its bench, design, sweep rows and kept time series).
    label : str
        The variant's label, for the titles.
    deep_mm : float
        The initial tip deflection of the release shown (mm), a kept one.
    out : Path
        Folder to write the figure into.
    """
    fig, ax = subplots(1, 2, figsize=(13, 4.4))
    for name, (color, marker) in _STYLE.items():
        sel = _at(study_["rows"], name)
        ax[0].semilogx([r["amplitude_mm"] for r in sel], [1e3 * _settle(r) for r in sel], color=color,
                       marker=marker, label=name)
        s = study_["kept"][("release", deep_mm, name)]
        ax[1].plot(1e3 * s["t"], 1e3 * s["tip_m"], color=color, lw=0.8, label=name)
    ax[0].set(xlabel="initial tip deflection δ₀ [mm]", title=f"Release test, {label}",
              ylabel=f"settling time into ±{100 * BAND:g} % of δ₀ [ms]")
    ax[1].set(xlabel="time [ms]", ylabel="tip deflection [mm]", xlim=(0, 250),
              title=f"Release from δ₀ = {deep_mm:g} mm, {label}")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    return save_figure(fig, out / "piezo_bench_windup")


CAPTIONS = {
    "piezo_bench_windup": ("A controller that winds up (the narrow-band weight): without anti-windup its "
                           "settling time grows with the amplitude; with it, it does not"),
    "piezo_bench_design": ("The bench's identification (PRBS experiment, true arm, reduced model) and the "
                           "tip compliance with and without the H∞ loop"),
    "piezo_bench_sweep": ("Settling time, white-force RMS, their cuts against no control and the amplifier's "
                          "saturation against the amplitude, per controller"),
    "piezo_bench_time": ("Release responses at a linear and a saturated amplitude: tip deflection and "
                         "amplifier output"),
}
