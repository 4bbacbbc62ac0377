"""The shipped calibrated Par2 (``--with par2_real``): found by name and by file, its record is what
its overlay runs, and the documented command regenerates it."""

from __future__ import annotations

import tomllib

import pytest

from tests.cli_server import pkmctl


def test_the_overlay_is_found_by_name_and_by_file_and_a_bad_name_is_refused():
    from pkmctl.calibrate.overlays import resolve_layer, shipped
    from pkmctl.errors import ScenarioError

    assert "par2_real" in shipped("overlays") and "table4_real" in shipped("metrics")
    path = resolve_layer("par2_real")
    assert resolve_layer(path) == path
    with pytest.raises(ScenarioError, match="par2_real"):
        resolve_layer("par2_unreal")


def test_tune_with_an_unknown_overlay_is_refused_in_one_line(tmp_path):
    out = tmp_path / "t"
    res = pkmctl("tune", "table4_dm", "--param", "controller.K=1:3", "--with", "par2_unreal",
                 "--out", str(out), timeout=300)
    assert res.returncode == 2, res.stderr
    lines = [line for line in res.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "par2_unreal" in lines[0], res.stderr
    assert not out.exists()


def test_the_overlay_laid_over_table4_gives_the_figures_its_record_claims():
    """The record shipped beside the overlay (its calibration.json) claims each Table 4 cell after
    the fit; the overlay over the shipped scenarios, run, gives them to 1e-9 mm."""
    from pkmctl.calibrate.overlays import overlay_record, resolve_layer
    from pkmctl.calibrate.targets import metric_at
    from pkmctl.loop import run_batch
    from pkmctl.scenario import load_scenario

    record = overlay_record("par2_real")
    names = sorted({e["scenario"] for e in record["entries"]})
    runs = dict(zip(names, run_batch([load_scenario(n, layers=[resolve_layer("par2_real")]) for n in names]),
                    strict=True))
    for e in record["entries"]:
        assert metric_at(runs[e["scenario"]].metrics(), e["metric"]) == pytest.approx(e["after"], abs=1e-9), e
    with open(resolve_layer("par2_real"), "rb") as fh:
        overlay = tomllib.load(fh)
    flat = {f"{s}.{k}": v for s, body in overlay.items() for k, v in body.items()}
    assert flat == {k: v for k, v in record["overlay"]}


@pytest.mark.slow
def test_the_documented_command_regenerates_the_shipped_overlay(tmp_path):
    """``pkmctl calibrate --to-metrics table4_real`` with the record's settings gives the shipped
    overlay's values (the differential evolution is seeded)."""
    from pkmctl.calibrate.metrics_fit import calibrate_to_metrics
    from pkmctl.calibrate.overlays import overlay_record
    from pkmctl.calibrate.targets import load_targets

    record = overlay_record("par2_real")
    s = record["settings"]
    cal = calibrate_to_metrics(load_targets("table4_real"), seed=s["seed"], maxiter=s["maxiter"],
                               popsize=s["popsize"])
    ours = dict(cal.overlay_items())
    for key, value in record["overlay"]:
        assert ours[key] == pytest.approx(value, rel=1e-6, abs=1e-6), key
    assert cal.cost == pytest.approx(record["cost"], rel=1e-9)
