"""elevator_cosim.plots.line_envelope: the points a plot of a long line shows (fast tier)."""

import numpy as np
import pytest

from elevator_cosim.plots import line_envelope


def _columns(t: np.ndarray, n_columns: int) -> np.ndarray:
    """Column of every point as line_envelope documents it (the last edge in the last column)."""
    return np.clip(np.floor((t - t[0]) / (t[-1] - t[0]) * n_columns).astype(int), 0, n_columns - 1)


@pytest.mark.parametrize("n_columns", [1, 7, 300, 825])
def test_every_column_keeps_its_min_max_first_and_last(n_columns):
    rng = np.random.default_rng(n_columns)
    t = np.linspace(0.0, 22.0, 22001)
    y = np.cumsum(rng.normal(size=t.size)) + 5.0 * np.sin(40.0 * t)  # a random walk with a fast ripple
    te, ye = line_envelope(t, y, n_columns)
    assert len(te) <= 4 * n_columns < len(t)
    assert np.all(np.diff(te) > 0)  # in time order, no point twice
    kept = np.searchsorted(t, te)
    np.testing.assert_array_equal(t[kept], te)  # only original points, unchanged
    np.testing.assert_array_equal(y[kept], ye)
    full = _columns(t, n_columns)
    drawn = full[kept]
    for c in range(n_columns):
        mine, theirs = y[full == c], ye[drawn == c]
        assert theirs.min() == mine.min() and theirs.max() == mine.max(), c
        assert theirs[0] == mine[0] and theirs[-1] == mine[-1], c  # enters and leaves where the line does


def test_short_lines_and_nan_gaps():
    t = np.arange(10.0)
    y = np.arange(10.0) ** 2
    te, ye = line_envelope(t, y, 3)  # 10 points <= 4 per column: all kept
    np.testing.assert_array_equal(te, t)
    t = np.linspace(0.0, 1.0, 1001)
    y = np.sin(t)
    y[500] = np.nan
    te, ye = line_envelope(t, y, 10)
    assert np.isnan(ye).sum() == 1 and te[np.isnan(ye)][0] == t[500]  # the gap stays


@pytest.mark.parametrize("t, y, n, field", [
    (np.arange(5.0), np.arange(4.0), 2, "t and y"),
    (np.arange(5.0), np.arange(5.0), 0, "n_columns"),
    (np.array([0.0, 2.0, 1.0]), np.arange(3.0), 2, "non-decreasing"),
])
def test_bad_input_names_the_field(t, y, n, field):
    with pytest.raises(ValueError, match=field):
        line_envelope(t, y, n)


def test_warm_up_leaves_no_pyplot_figure():
    """It runs on a thread beside the main one: it must not touch pyplot's figures."""
    import matplotlib.pyplot as plt

    from elevator_cosim.plots import warm_up

    before = plt.get_fignums()
    warm_up()
    assert plt.get_fignums() == before


@pytest.mark.slow  # two full run figures (~3 s)
def test_run_figure_titles_where_matplotlib_puts_them(tmp_path, monkeypatch):
    """plot_run places its titles at y = 1 (skipping matplotlib's search): the same pixels as without."""
    import matplotlib.axes
    import matplotlib.image
    import pandas as pd

    from elevator_cosim.plots import plot_run

    t = np.linspace(0.0, 22.0, 2201)
    rng = np.random.default_rng(0)
    columns = {"time": t}
    for name in ("a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z"):
        columns[f"dyn.{name}"] = rng.normal(size=t.size) * 0.05
    for i in range(1, 13):
        columns[f"dyn.f_c{i}"] = 40.0 + rng.normal(size=t.size)
        columns[f"dyn.k_c{i}"] = 1.3e5 + 1e3 * np.sin(t + i)
    frame = pd.DataFrame(columns)
    plot_run(frame, tmp_path / "ours.png")
    set_title = matplotlib.axes.Axes.set_title

    def automatic(self, label, *args, y=None, **kwargs):  # what matplotlib does without y
        return set_title(self, label, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "set_title", automatic)
    plot_run(frame, tmp_path / "auto.png")
    ours, auto = (matplotlib.image.imread(tmp_path / f"{n}.png") for n in ("ours", "auto"))
    assert ours.shape == auto.shape and np.array_equal(ours, auto)


@pytest.mark.slow  # three small figures (~2 s)
def test_a_figure_laid_out_ahead_draws_the_same(tmp_path):
    """run lays plot_run's figure out while its child steps: the same pixels; laid out for other columns: unused."""
    import matplotlib.image
    import pandas as pd

    from elevator_cosim.plots import plot_run, prepare_run

    t = np.linspace(0.0, 1.0, 200)
    frame = pd.DataFrame({"time": t, "dyn.a_cx": np.sin(9 * t), "dyn.k_c1": 1e5 + t, "dyn.k_c3": 1e5 - t})
    plot_run(frame, tmp_path / "fresh.png")
    ahead = prepare_run(list(frame.columns))
    plot_run(frame, tmp_path / "ahead.png", ahead)
    other = prepare_run(["time", "plant.y"])
    plot_run(frame, tmp_path / "other.png", other)
    fresh, laid, mismatched = (matplotlib.image.imread(tmp_path / f"{n}.png") for n in ("fresh", "ahead", "other"))
    assert np.array_equal(fresh, laid) and np.array_equal(fresh, mismatched)
    assert len(ahead.figure.axes[0].lines) == 1 and not other.figure.axes[0].lines  # drawn into ahead, not other


# ----------------------------------------------------------------------------- fixed layouts


def _drawn_figures(monkeypatch, module) -> list:
    """The figures ``module``'s save_figure saves from now on (still drawable after their close)."""
    from elevator_cosim import plots

    saved, save = [], plots.save_figure

    def keep(fig, path, dpi=120, margins=None):
        save(fig, path, dpi, margins)
        saved.append(fig)

    monkeypatch.setattr(module, "save_figure", keep)
    return saved


def _check_layout(fig, what: str) -> None:
    """No text outside the figure, and no panel's labels, ticks, title or legend over another panel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)  # a closed pyplot figure has lost its own
    canvas.draw()  # at the figure's own dpi, as its bbox (savefig's renderer had the file's)
    renderer = canvas.get_renderer()
    width, height = fig.get_size_inches()
    drawn = fig.get_tightbbox(renderer)  # [in]: every artist drawn (not the ticks beyond an axis' limits)
    assert drawn.x0 >= -0.005 and drawn.y0 >= -0.005 and drawn.x1 <= width + 0.005 and drawn.y1 <= height + 0.005, \
        f"{what}: something is cut at the edge ({drawn} in {width} x {height} in)"
    axes = [ax for ax in fig.axes if ax.get_visible()]
    for ax in axes:
        decorated = ax.get_tightbbox(renderer)
        for other in axes:
            if other is not ax:
                panel = other.get_window_extent(renderer)
                assert not decorated.overlaps(panel), f"{what}: panel {ax.get_title(loc='left') or ax.get_title()!r} " \
                                                      f"reaches panel {other.get_title(loc='left') or other.get_title()!r}"


def _run_frame(scale: float, offset: float) -> "pd.DataFrame":
    import pandas as pd

    t = np.linspace(0.0, 22.0, 2201)
    rng = np.random.default_rng(1)
    columns = {"time": t}
    for name in ("a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z"):
        columns[f"dyn.{name}"] = offset + scale * rng.normal(size=t.size)
    for i in range(1, 13):
        columns[f"dyn.f_c{i}"] = -offset + 40.0 * scale + rng.normal(size=t.size)
        columns[f"dyn.k_c{i}"] = 1.2345e5 * scale + 1e3 * np.sin(t + i)
    return pd.DataFrame(columns)


@pytest.mark.slow  # four run figures (~4 s)
@pytest.mark.parametrize("scale, offset", [(0.05, 0.0), (1.0, 0.0), (1e-7, 0.0), (2.5e3, -1.7e5)])
def test_run_figure_margins_clip_nothing_for_any_magnitude(tmp_path, monkeypatch, scale, offset):
    from elevator_cosim import plots

    saved = _drawn_figures(monkeypatch, plots)
    plots.plot_run(_run_frame(scale, offset), tmp_path / "results.png")
    _check_layout(saved[0], f"results.png (scale {scale:g}, offset {offset:g})")


@pytest.mark.slow  # a recorded pair of 3 s rides and the report's six figures (~5 s)
def test_report_figure_margins_clip_nothing(tmp_path, monkeypatch):
    import pandas as pd

    from elevator_cosim import paper_study as ps
    from elevator_cosim import report_figures

    saved = _drawn_figures(monkeypatch, report_figures)
    frames = ps.recorded_pair("ours", 3, 3.0, 1e-3, True)
    report_figures.time_history_section(frames, tmp_path, "a 3 s ride")
    rng = np.random.default_rng(2)
    changes = pd.DataFrame({"variant": "ours", "design": ["paired"] * 300 + ["unpaired"] * 300,
                            **{f"{n}.max_abs": rng.standard_t(2, 600) * 40.0 for n in report_figures.RESPONSE_NAMES}})
    report_figures.plot_histograms(changes, "ours", tmp_path / "histograms.png")
    assert len(saved) == 2 + len(report_figures.RESPONSE_NAMES)
    for fig in saved:
        _check_layout(fig, fig.axes[0].get_title() or fig.axes[0].get_ylabel())


def test_margins_that_leave_no_room_name_the_field():
    from matplotlib.figure import Figure

    from elevator_cosim.plots import Margins

    fig = Figure(figsize=(2.0, 2.0))
    fig.subplots(1, 2)
    with pytest.raises(ValueError, match="margins"):
        Margins(left=1.0, right=0.5, bottom=0.2, top=0.2, wgap=1.0).apply(fig)


@pytest.mark.slow  # two run figures (~2 s)
def test_ticks_made_ahead_draw_the_same_pixels(tmp_path, monkeypatch):
    import matplotlib.image

    from elevator_cosim import plots

    frame = _run_frame(0.05, 0.0)
    plots.plot_run(frame, tmp_path / "ahead.png")
    monkeypatch.setattr(plots, "_make_ticks", lambda fig: None)
    plots.plot_run(frame, tmp_path / "in_draw.png")
    ahead, in_draw = (matplotlib.image.imread(tmp_path / f"{n}.png") for n in ("ahead", "in_draw"))
    assert ahead.shape == in_draw.shape and np.array_equal(ahead, in_draw)
