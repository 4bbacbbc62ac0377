"""Section 7 on the flexible robot: vibrations grow from 15 to 20 G; the best remedy halves them."""

import json

from pkmctl.experiments import vibrations


def test_vibration_growth_and_remedies(tmp_path):
    vibrations.reproduce(tmp_path)
    data = json.loads((tmp_path / "vibrations.json").read_text())
    for observer, by_g in data["growth"].items():
        p2p = {g: v["platform_x_mm"]["peak_to_peak"] for g, v in by_g.items()}
        assert p2p["20.0"] > p2p["15.0"], observer
    chosen = data["remedies"]["chosen"]
    paper = chosen["paper (quintic, 0.125 s, no shaping)"]
    best = chosen["optimised (profile, timing and shaper)"]
    assert best["platform_p2p_mm"] <= 0.5 * paper["platform_p2p_mm"]
    for remedy in chosen.values():
        assert remedy["cycle_time_s"] == paper["cycle_time_s"]
        assert remedy["peak_torque_Nm"] <= 500
    held, free = data["modal"]["held_1_range_Hz"], data["modal"]["free_1_range_Hz"]
    assert held[1] < free[0]  # holding the rotors lowers the arm's frequency everywhere
    for name in ("vibrations.md", "vibrations_modal_map.png", "fig26_remedies_20G.png",
                 "fig23_25_vibration_zoom_20G.png"):
        assert (tmp_path / name).exists()
