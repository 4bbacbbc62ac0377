"""``pkmctl reproduce vibration-control``, reduced to 20 G without the robustness and scheduling cases."""

import json

import pytest

from pkmctl.experiments.vibration_control import reproduce


@pytest.mark.slow
def test_reduced_vibration_control_writes_its_section_and_measures_the_remedies(tmp_path):
    files = reproduce(tmp_path, g_levels=(20.0,), robustness=False, scheduled=False)
    names = {p.name for p in files}
    assert {"vibration-control.md", "vibration-control.json", "vibration_control_design.png",
            "vibration_control_remedies.png", "vibration_control_saturation.png",
            "vibration_control_lqg.png"} <= names
    assert all(p.exists() and p.stat().st_size > 0 for p in files)
    data = json.loads((tmp_path / "vibration-control.json").read_text())
    design = data["designs"][0]
    assert design["stable"]
    claimed, achieved, best = design["epsilon_claimed"], design["epsilon_achieved"], design["epsilon_max"]
    assert claimed <= achieved * (1 + 1e-9) <= best * (1 + 1e-6)
    rows = data["remedies"]["20.0"]
    none = rows["no remedy (DM + HGO)"]["platform_p2p_mm"]
    assert rows["no remedy (DM + HGO)"]["cut_pct"] == 0.0
    assert rows["best shaper (7.1)"]["platform_p2p_mm"] < none
    assert rows["end-point feedback (7.3)"]["platform_p2p_mm"] < none
    assert rows["piezo H∞, anti-windup"]["peak_piezo_V"] > 0.0
    assert rows["flexibility-aware LQG (7.3)"]["cut_pct"] >= 80.0
    assert rows["shaper + flexibility-aware LQG (7.3)"]["cut_pct"] >= 95.0
    met = {t["remedy"]: t["met"] for t in data["targets"]}
    assert met["flexibility-aware LQG (7.3)"] and met["shaper + flexibility-aware LQG (7.3)"]
    assert data["composite_design"]["closed_loop_spectral_radius"] < 1.0
    md = (tmp_path / "vibration-control.md").read_text()
    assert "ε_max" in md and "**Targets at 20 G**" in md and "| remedy |" in md
    assert "vibration_control_remedies.png" in md and "vibration_control_lqg.png" in md


def _row(p2p, cut, settling=0.01):
    return {"platform_p2p_mm": p2p, "cut_pct": cut, "settling_s": settling, "dwell_s": 0.075}


def test_the_targets_are_judged_on_the_rows_and_the_ceiling_is_what_the_rigid_robot_leaves():
    from pkmctl.experiments.vibration_control import COMPOSITE, targets

    remedies = {"20.0": {"no remedy (DM + HGO)": _row(1.0, 0.0, 0.075), "best shaper (7.1)": _row(0.5, 50.0),
                         COMPOSITE: _row(0.1, 90.0, 0.075), "piezo H∞, anti-windup": _row(0.9, 10.0),
                         f"shaper + {COMPOSITE}": _row(0.04, 96.0)}}
    robust = {c: {"no remedy (DM + HGO)": _row(base, 0.0), "piezo H∞, anti-windup": _row(base, 0.0),
                  COMPOSITE: _row(0.1, cut)} for c, base, cut in (("bending −20 %", 2.0, 95.0),
                                                                 ("bending +20 %", 0.25, 60.0))}
    rows = targets(remedies, robust, {"platform_p2p_mm": 0.125})
    first, shaped, piezo, lqg = rows
    assert first["remedy"] == COMPOSITE and not first["met"]  # 90 % but not settled within the dwell
    assert shaped["met"] and shaped["remedy"] == f"shaper + {COMPOSITE}"
    assert piezo["ceiling_pct"] == 50.0 and not piezo["met"]  # 1 − 0.125/0.25, the worst case
    assert lqg["cut_pct"] == 60.0 and lqg["met"] and "ceiling_pct" not in lqg
