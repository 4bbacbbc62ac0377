"""Figures are written whole, under the name asked for."""

from pathlib import Path

from pkmctl.plotting import image_path, save_figure, subplots


def test_a_dot_in_a_figure_s_name_is_kept(tmp_path):
    """A scenario ``a.b`` or a 15.5 G zoom keeps its whole name; two figures never overwrite each other."""
    assert image_path(Path("out/a.b_errors"), ".png") == Path("out/a.b_errors.png")
    assert image_path(Path("zoom_15.5G"), ".svg") == Path("zoom_15.5G.svg")
    assert image_path(Path("fig.png"), ".svg") == Path("fig.svg")
    files = []
    for name in ("a.b_errors", "a.b_torques"):
        fig, ax = subplots()
        ax.plot([0, 1], [0, 1], label="line")
        files += save_figure(fig, tmp_path / name, svg=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in files)
    assert len(files) == 4 and all(p.stat().st_size > 0 for p in files)
