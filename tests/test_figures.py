"""safetime_env.figures on real (small) ablation episodes: one colour and marker per
fallback, one line style per filter, the spread over seeds as error bars, at least five
loss levels, the legend outside the axes; the sweep leaves the table's cells alone."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import ablation, figures

FALLBACKS = ["stop", "safe_time"]
FILTERS = [None, "cbf"]


@pytest.fixture(scope="module")
def records():
    grid = {"fallback": FALLBACKS, "filter": FILTERS, "dropout": ["ge_loss0.3_burst10"], "policy": ["random"]}
    tasks = ablation.make_tasks(grid, seeds=2, max_cycles=12)
    sweep = ablation.figure_tasks(tasks)
    recs = ablation.run_ablation(tasks + sweep, workers=1, progress=False)
    return recs[:len(tasks)], recs[len(tasks):], tasks, sweep


def test_figure_tasks_add_only_the_missing_loss_levels(records):
    grid_recs, sweep_recs, tasks, sweep = records
    assert len(sweep) == (len(ablation.FIGURE_LOSSES) - 1) * len(FALLBACKS) * len(FILTERS) * 2
    assert all(t.dropout.burst == ablation.FIGURE_BURST for t in sweep)
    assert {t.dropout.loss for t in sweep} == set(ablation.FIGURE_LOSSES) - {0.3}
    assert ablation.figure_tasks(tasks + sweep) == []  # nothing left to add
    assert len(ablation.FIGURE_LOSSES) >= 5
    # the table is the grid's: the sweep's episodes are not in its cells
    cells = ablation.summarize(grid_recs)
    assert {c["dropout"] for c in cells} == {"ge_loss0.3_burst10"}
    # the same task gives the same record, whichever list it ran in (seeded, independent)
    again = ablation.run_task(tasks[0])
    assert again == grid_recs[0]


def test_figure_encodes_fallback_filter_and_spread(records):
    grid_recs, sweep_recs, _, _ = records
    recs = grid_recs + sweep_recs
    fig = figures.ablation_figure(recs, "random")
    axes = fig.axes
    assert len(axes) == 4
    colours, styles, markers = {}, {}, {}
    for ax, (metric, _) in zip(axes, figures.POLICY_METRICS["random"]):
        containers = ax.containers
        assert len(containers) == len(FALLBACKS) * len(FILTERS)
        expect = figures.series(recs, "random", metric, ablation.FIGURE_BURST)
        for cont in containers:
            line = cont.lines[0]
            fb, flt = cont.get_label().rsplit(", filter ", 1)
            colours.setdefault(fb, set()).add(line.get_color())
            markers.setdefault(fb, set()).add(line.get_marker())
            styles.setdefault(flt, set()).add(line.get_linestyle())
            x, y = line.get_data()
            s = expect[(fb, flt)]
            assert len(x) == len(ablation.FIGURE_LOSSES) >= 5
            assert np.allclose(np.sort(x) - s["loss"], x[0] - s["loss"][0])  # the series' own offset
            assert np.allclose(y, s["mean"], equal_nan=True)
            # error bars: mean +- the standard deviation over the seeds, from the records
            for k, loss in enumerate(s["loss"]):
                vals = [figures._value(r, metric) for r in recs if r["fallback"] == fb and r["filter"] == flt
                        and r["policy"] == "random" and r["nominal_loss"] == loss
                        and r["nominal_burst"] == ablation.FIGURE_BURST]
                vals = [v for v in vals if not np.isnan(v)]
                assert len(vals) <= 2
                if vals:
                    assert s["std"][k] == pytest.approx(np.std(vals))
            segs = cont.lines[2][0].get_segments()
            spans = [abs(seg[1][1] - seg[0][1]) for seg in segs if len(seg) == 2]  # NaN points: none
            finite = np.isfinite(s["std"]) & np.isfinite(s["mean"])
            assert np.allclose(sorted(spans), sorted(2 * s["std"][finite]))
    assert all(len(c) == 1 for c in colours.values()) and len({next(iter(c)) for c in colours.values()}) == 2
    assert all(len(m) == 1 for m in markers.values()) and len({next(iter(m)) for m in markers.values()}) == 2
    assert all(len(v) == 1 for v in styles.values()) and styles["none"] != styles["cbf"]

    # one legend, outside every axes: laid out as savefig does (Agg), then measured
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    for ax in axes:  # right of every axes (and of their tick labels)
        assert box.x0 >= ax.get_tightbbox(renderer).x1, ax.get_title()
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == ["stop", "safe_time", "filter none", "filter cbf"]


def test_plot_ablation_writes_a_png_per_policy(records, tmp_path):
    grid_recs, sweep_recs, _, _ = records
    (tmp_path / "ablation_random.png").write_bytes(b"old")
    paths = figures.plot_ablation(grid_recs + sweep_recs, tmp_path)
    assert set(paths) == {"plot_random"}
    assert paths["plot_random"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ablation_random.png"]
    assert figures.ablation_figure(grid_recs, "random") is None  # one loss level: no line to draw
