"""What the figures show, read back from the drawn figure."""
from itertools import combinations

import matplotlib.pyplot as plt
import pytest

import hdd_bench.reports.plots as plots


@pytest.mark.parametrize("ceilings", [{"random": 62.0, "sine40": 89.5, "shock": 90.3},
                                      {"random": 62.0, "sine40": 90.3, "shock": 89.5},
                                      {"random": 88.0, "sine40": 88.6, "shock": 89.1}])
def test_close_wiener_ceilings_keep_their_labels_apart_and_off_the_other_lines(tmp_path, monkeypatch, ceilings):
    drawn = []

    def keep(fig, path):
        fig.tight_layout()
        drawn.append(fig)
        return path
    monkeypatch.setattr(plots, "save_figure", keep)
    t = [0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    series = {f"random held, {p}": (t, [c * (1 - 0.5 ** (i + 1)) for i in range(len(t))]) for p, c in ceilings.items()}
    plots.training_study(series, ceilings, "test", tmp_path / "t.png")
    fig = drawn[0]
    ax = fig.axes[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    labels = {t.get_text().split(", ")[1]: t.get_window_extent(renderer) for t in ax.texts
              if t.get_text().startswith("Wiener")}
    assert set(labels) == set(ceilings)
    for a, b in combinations(labels.values(), 2):
        assert not a.overlaps(b)
    for name, box in labels.items():
        for other, pct in ceilings.items():
            y = ax.transData.transform((1.0, pct))[1]
            assert other == name or not box.y0 < y < box.y1, f"the {other} ceiling runs through the {name} label"
        assert box.y1 <= ax.get_window_extent(renderer).y1 + 1, f"the {name} label leaves the axes"
    plt.close(fig)
