"""``pkmctl reproduce real-robot``: Table 4 (fitted) and Table 6 (held out) with the calibrated Par2,
beside the paper's values and the nominal simulation's."""

from __future__ import annotations

import json

import pytest


def test_every_paper_cell_is_written_with_ours_the_papers_and_the_nominal(reproduced):
    from pkmctl.experiments.real_robot import paper_cells

    entries = json.loads(reproduced.text("real-robot.json"))
    assert len(entries) == len(paper_cells()) == 14
    for e in entries:
        assert set(e) >= {"table", "run", "metric", "axis", "ours", "paper", "nominal", "fitted"}
        assert e["fitted"] == (e["table"] == "table4")
        assert len(e["ours"]) == len(e["paper"]) == len(e["nominal"]) == 2
        assert e["ours"] != e["nominal"]  # the overlay changes every cell


def test_the_nominal_cells_are_the_papers_tables_as_reproduced_bit_for_bit(reproduced):
    entries = json.loads(reproduced.text("real-robot.json"))
    table4 = json.loads(reproduced.text("metrics.json"))["runs"]
    for e in (e for e in entries if e["table"] == "table4"):
        assert e["nominal"] == table4[e["run"]]["measured"][e["metric"]][e["axis"]]


def test_the_calibrated_cells_are_what_the_overlays_record_claims(reproduced):
    from pkmctl.calibrate.overlays import overlay_record

    record = {(x["scenario"], x["metric"]): x["after"] for x in overlay_record("par2_real")["entries"]}
    entries = json.loads(reproduced.text("real-robot.json"))
    runs = {"PD": "table4_pd", "DM": "table4_dm"}
    for e in (e for e in entries if e["fitted"]):
        for i, v in enumerate(e["ours"]):
            claimed = record[(runs[e["run"]], f"measured.{e['metric']}.{e['axis']}[{i}]")]
            assert v == pytest.approx(claimed, abs=1e-9)


def test_the_section_marks_fitted_and_held_out_cells_and_is_in_the_report(reproduced):
    md = reproduced.text("real-robot.md")
    assert "— fitted" in md and "— held out" in md and "plausible" in md
    assert "The calibrated Par2 against the real robot" in reproduced.text("report.md")
    for stem in ("table4_pd", "table4_dm", "table6_abg", "table6_ll", "table6_hgo"):
        assert (reproduced.out / f"real_robot_{stem}.png").exists(), stem
