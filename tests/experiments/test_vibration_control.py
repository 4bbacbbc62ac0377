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
