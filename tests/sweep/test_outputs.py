"""The sweep's outputs: the metrics figure is drawn with fixed margins (no tight layout, whose extra
draw the end of every sweep waited for), so its labels must still fit, whatever the values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pkmctl.scenario import load_scenario
from pkmctl.sweep import SweepSpec
from pkmctl.sweep.outputs import HEADLINE, plot_metrics


def _figures(monkeypatch, tmp_path, scale: float, spec: SweepSpec) -> list:
    """The metrics figures of 2000 points of ``scale``-sized metrics, as drawn for their files."""
    drawn = []

    def keep(fig, path, **kwargs):
        drawn.append((fig, kwargs))
        return []

    monkeypatch.setattr("pkmctl.plotting.save_figure", keep)
    rng = np.random.default_rng(1)
    key = spec.keys()[0]
    frame = pd.DataFrame({"status": ["ok"] * 2000, key: rng.uniform(0.0, 1.5, 2000),
                          **{k: scale * rng.normal(size=2000) for k in HEADLINE}})
    for other, values in spec.grids[1:]:
        frame[other] = rng.choice(values, 2000)
    plot_metrics(frame, spec, load_scenario("table4_dm").to_dict(), tmp_path)
    assert len(drawn) == len(spec.keys()) and all(kwargs == {"tight": False} for _, kwargs in drawn)
    return [fig for fig, _ in drawn]


@pytest.mark.parametrize("scale", [1e-4, 0.013, 1.0, 3e3, -3e5])
@pytest.mark.parametrize("grid", [False, True])
def test_every_label_of_the_metrics_figure_is_inside_it_and_no_panel_overlaps_another(
        monkeypatch, tmp_path, scale, grid):
    if grid:
        spec = SweepSpec(grids=[("plant.payload", [0.0, 0.5, 1.5]), ("sensor.noise_counts", [0.0, 1.0, 2.0])])
    else:
        spec = SweepSpec(samples=[("plant.payload", "uniform", 0.0, 1.5)], n=2000, seed=0)
    for fig in _figures(monkeypatch, tmp_path, scale, spec):
        _check_layout(fig)


def _inside(inner, outer) -> bool:
    return (inner.x0 >= outer.x0 - 1 and inner.x1 <= outer.x1 + 1 and inner.y0 >= outer.y0 - 1
            and inner.y1 <= outer.y1 + 1)


def _check_layout(fig) -> None:
    """Every panel with its labels inside the figure, none over another or over the title."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    box = fig.bbox
    title = fig._suptitle.get_window_extent(renderer)
    assert _inside(title, box), f"the title at {title} is outside the figure {box}"
    panels = [ax.get_tightbbox(renderer) for ax in fig.axes if ax.axison]
    assert len(panels) == len(HEADLINE)
    for i, a in enumerate(panels):
        assert _inside(a, box), f"a panel's labels at {a} are outside the figure {box}"
        assert not a.overlaps(title), f"a panel at {a} is over the title at {title}"
        for b in panels[i + 1:]:
            assert not a.overlaps(b), f"panels overlap: {a} and {b}"
