"""Figures of a study, in the spirit of the seed paper's Figs. 9-18.

Written with matplotlib's non-interactive Agg backend, so they work on a
machine without a screen.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from components.model import ROLLER_GROUPS  # noqa: E402  (not elevator_cosim.study: it imports the runners)

RESPONSES = {
    "a_cx": "X acceleration a_cx [m/s²]",
    "a_cy": "Y acceleration a_cy [m/s²]",
    "alpha_y": "angular acceleration about Y [rad/s²]",
    "alpha_z": "angular acceleration about Z [rad/s²]",
}

#: window of the moving mean of the contact forces and stiffnesses [s]
TREND_WINDOW = 0.5


def envelope_columns(width_in: float, dpi: float) -> int:
    """:func:`line_envelope` columns for a panel at most ``width_in`` inches wide at ``dpi``: two per pixel,
    so that the drawn band is the full line's."""
    return int(2 * width_in * dpi)


def line_envelope(t: np.ndarray, y: np.ndarray, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """The points of a line that a plot ``n_columns`` columns wide shows: per column, min, max, first, last.

    The ``t`` range is cut into ``n_columns`` columns of equal width (a point's column is
    ``floor((t - t[0]) / (t[-1] - t[0]) * n_columns)``, the last edge in the last column); of the points
    in each column the first, the last and those with the smallest and the largest
    ``y`` are kept, in their order (the M4 aggregation of Jugel et al., VLDB 2014).
    A line through them draws the same pixels as the full line when a column is at
    most a pixel wide: in each column it spans the same ``y`` range and enters and
    leaves at the same points. A NaN counts as the largest value of its column, so a
    gap stays a gap.

    Parameters
    ----------
    t : ndarray (n,)
        Non-decreasing abscissa (time [s]).
    y : ndarray (n,)
        Values, any unit.
    n_columns : int
        Columns (pixels) across the ``t`` range, >= 1.

    Returns
    -------
    (ndarray (m,), ndarray (m,))
        The kept points, ``m <= 4 n_columns`` (all ``n`` points if that is fewer).
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t and y must be 1-d of one length, got shapes {t.shape} and {y.shape}")
    if int(n_columns) < 1:
        raise ValueError(f"n_columns must be >= 1, got {n_columns}")
    if len(t) > 1 and not np.all(t[1:] >= t[:-1]):
        raise ValueError("t must be non-decreasing")
    n_columns = int(n_columns)
    if len(t) <= 4 * n_columns or t[-1] == t[0]:
        return t, y
    column = np.minimum(((t - t[0]) / (t[-1] - t[0]) * n_columns).astype(np.int64), n_columns - 1)
    first = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])  # t sorted: a column's points are contiguous
    last = np.r_[first[1:], len(t)] - 1
    by_value = np.lexsort((y, column))  # each column's points by y, the columns in the same places
    keep = np.unique(np.concatenate((first, last, by_value[first], by_value[last])))
    return t[keep], y[keep]


def warm_up() -> None:
    """Draw a small figure off-screen (no file) so that the first real one finds matplotlib's fonts,
    text and tick machinery loaded (~0.1 s of :func:`plot_run`); for a thread with nothing else to do.

    Uses no pyplot state (a bare ``Figure`` on an Agg canvas), so it may run beside the main thread.
    """
    fig = Figure(figsize=(2.0, 2.0))
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot([0.0, 1.0], [0.0, 1.0], lw=0.5, label="x")
    ax.set_title("a_cx [m/s²]", fontsize=8, loc="left")
    ax.legend(fontsize=6, loc="upper left")
    ax.tick_params(labelsize=7)
    ax.set_xlabel("time [s]", fontsize=8)
    fig.tight_layout()
    canvas.print_png(io.BytesIO())


@dataclass(frozen=True)
class Margins:
    """A figure's subplot layout in inches: the margins and the gaps between panels.

    For the figures drawn on every run or study: ``tight_layout`` measures every tick label to find
    them, about a third of such a figure's drawing time, and their contents vary too little to need
    it (``tests/test_plots.py`` checks that no text is clipped or reaches a neighbouring panel).

    Attributes
    ----------
    left, right, bottom, top : float
        Space between the panels and the figure's edges [in].
    wgap, hgap : float
        Space between neighbouring panels, across and down [in].
    """

    left: float
    right: float
    bottom: float
    top: float
    wgap: float = 0.0
    hgap: float = 0.0

    def apply(self, fig: Any) -> None:
        """Set ``fig``'s subplot parameters (its grid from its first axes) to these margins."""
        width, height = fig.get_size_inches()
        rows, cols = fig.axes[0].get_gridspec().get_geometry()
        panel_w = (width - self.left - self.right - (cols - 1) * self.wgap) / cols
        panel_h = (height - self.bottom - self.top - (rows - 1) * self.hgap) / rows
        if panel_w <= 0 or panel_h <= 0:
            raise ValueError(f"margins: {self} leave no room for {rows}x{cols} panels in {width}x{height} in")
        fig.subplots_adjust(left=self.left / width, right=1.0 - self.right / width, bottom=self.bottom / height,
                            top=1.0 - self.top / height, wspace=self.wgap / panel_w, hspace=self.hgap / panel_h)


def save_figure(fig: "plt.Figure", path: Path, dpi: int = 120, margins: Margins | None = None) -> None:
    """Lay out ``fig`` (``margins``, else ``tight_layout``), write it to ``path`` (PNG, quickly
    compressed) and close it (figures are never shown)."""
    if margins is None:
        fig.tight_layout()
    else:
        margins.apply(fig)
    # zlib level 1: a fifth of the encoding time of the default 6 for ~15 % more bytes
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def moving_mean(df: pd.DataFrame, col: str) -> pd.Series:
    """Centred :data:`TREND_WINDOW` moving mean of ``df[col]`` on its (uniform) ``time`` grid."""
    t = df["time"].to_numpy()
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    window = max(1, int(round(TREND_WINDOW / dt)))
    return df[col].rolling(window, center=True, min_periods=1).mean()


def amplitude_spectrum(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of ``x`` (n,) sampled at ``t`` (n,) [s]: (f [Hz], |X|)."""
    dt = float(t[1] - t[0])
    X = np.fft.rfft(x - np.mean(x))
    return np.fft.rfftfreq(len(x), dt), 2.0 * np.abs(X) / len(x)


def plot_contact(varying: pd.DataFrame, path: Path) -> Path:
    """Contact force and stiffness of every roller vs time (paper Figs. 9-10).

    The rail irregularity makes the raw contact forces a band tens of newtons
    wide; a centred 0.5 s moving mean shows the aero-driven trend the paper plots.
    """
    fig, (ax_f, ax_k) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i in range(1, 13):
        ax_f.plot(varying["time"], moving_mean(varying, f"f_c{i}"), lw=0.8, label=f"{i}")
        ax_k.plot(varying["time"], varying[f"k_c{i}"], lw=0.8)
    ax_f.set_ylabel("contact force f_c, 0.5 s mean [N]")
    ax_f.legend(ncol=6, fontsize=7, title="roller")
    ax_k.set_ylabel("contact stiffness k_c [N/m]")
    ax_k.set_xlabel("time [s]")
    save_figure(fig, path)
    return path


def plot_response(fixed: pd.DataFrame, varying: pd.DataFrame, name: str, path: Path) -> Path:
    """Time history and amplitude spectrum (0-5 Hz, log scale) of one response, both cases."""
    fig, (ax_t, ax_f) = plt.subplots(2, 1, figsize=(9, 6))
    for df, label in ((fixed, "fixed k_c"), (varying, "time-varying k_c")):
        ax_t.plot(df["time"], df[name], lw=0.5, label=label)
        f, amp = amplitude_spectrum(df["time"].to_numpy(), df[name].to_numpy())
        keep = (f > 0) & (f <= 5.0)
        ax_f.semilogy(f[keep], amp[keep], lw=0.7, label=label)
    ax_t.set_xlabel("time [s]")
    ax_t.set_ylabel(RESPONSES.get(name, name))
    ax_t.legend(fontsize=8)
    ax_f.set_xlabel("frequency [Hz]")
    ax_f.set_ylabel("amplitude")
    save_figure(fig, path)
    return path


def plot_study(fixed: pd.DataFrame, varying: pd.DataFrame, out_dir: Path) -> list[Path]:
    """Write all study figures as PNG into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [plot_contact(varying, out_dir / "contact.png")]
    paths += [plot_response(fixed, varying, name, out_dir / f"{name}.png") for name in RESPONSES]
    return paths


def plot_sweep(frame: pd.DataFrame, path: Path) -> Path:
    """Percent change of the peak responses and the k_c range over a swept parameter."""
    fig, (ax_c, ax_k) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    x = frame.index.to_numpy(dtype=float)
    for col in (c for c in frame.columns if c.startswith("max_abs_change_pct_")):
        ax_c.plot(x, frame[col], marker="o", label=col.removeprefix("max_abs_change_pct_"))
    ax_c.set_ylabel("max |response| change [%]\n(time-varying vs fixed k_c)")
    ax_c.legend(fontsize=8)
    ax_k.fill_between(x, frame["k_c_min"], frame["k_c_max"], alpha=0.3)
    ax_k.plot(x, frame["k_c_min"], marker="o")
    ax_k.plot(x, frame["k_c_max"], marker="o")
    ax_k.set_ylabel("k_c range [N/m]")
    ax_k.set_xlabel(frame.index.name or "parameter")
    save_figure(fig, path)
    return Path(path)


#: responses of our dynamics drawn one panel each by :func:`plot_run`
RUN_RESPONSES = ("a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z")
#: resolution of ``results.png`` [dots per inch]
RUN_DPI = 110
#: layout of ``results.png`` (room for 7-character tick labels at its 7 pt)
RUN_MARGINS = Margins(left=0.75, right=0.15, bottom=0.52, top=0.34, wgap=0.72, hgap=0.62)
_UNITS = {"a_cx": "m/s²", "a_cy": "m/s²", "alpha_x": "rad/s²", "alpha_y": "rad/s²", "alpha_z": "rad/s²"}


def _short(col: str) -> str:
    return col.rsplit(".", 1)[-1]


def _run_panels(columns: Sequence[str]) -> tuple[list, list]:
    """(left, right) panels of the result ``columns``: ``(label, [(column, legend label)], smoothed)``."""
    by_short = {_short(c): c for c in columns if c != "time"}
    left = [(f"{name} [{_UNITS[name]}]", [(by_short[name], None)], False)
            for name in RUN_RESPONSES if name in by_short]
    right = []
    for prefix, what in (("f_c", "contact force f_c [N]"), ("k_c", "contact stiffness k_c [N/m]")):
        for group in ROLLER_GROUPS.values():
            cols = [(by_short[f"{prefix}{i}"], f"roller {i}") for i in group if f"{prefix}{i}" in by_short]
            if cols:
                label = f"{what}, rollers {'/'.join(map(str, group))}, {TREND_WINDOW:g} s mean"
                right.append((label, cols, True))
    if not left and not right:
        left = [(c, [(c, None)], False) for c in columns if c != "time"][:8]
    return left, right


@dataclass
class RunFigure:
    """:func:`plot_run`'s figure laid out for a run's result columns, before its data (:func:`prepare_run`).

    Attributes
    ----------
    columns : list of str
        The result columns it was laid out for (``time`` first).
    figure : matplotlib.figure.Figure
    axes : ndarray of Axes, shape (rows, panel columns)
    panels : list of list
        Per panel column, ``(label, [(column, legend label)], smoothed)`` per panel.
    """

    columns: list[str]
    figure: Any
    axes: np.ndarray
    panels: list[list]


def prepare_run(columns: Sequence[str]) -> RunFigure | None:
    """The figure of :func:`plot_run` for these result columns without the data: the panels, their
    titles and the time labels (``None`` when there is nothing to draw).

    It needs no results, so ``run`` makes it on a thread while its simulation steps; it uses no
    pyplot state (a bare ``Figure`` on an Agg canvas), so that thread never meets the main one's figures.
    """
    left, right = _run_panels(list(columns))
    if not left and not right:
        return None
    panel_columns = [c for c in (left, right) if c]
    rows = max(len(c) for c in panel_columns)
    fig = Figure(figsize=(7.5 * len(panel_columns), 2.1 * rows + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, len(panel_columns), sharex=True, squeeze=False)
    for j, panels in enumerate(panel_columns):
        for i in range(rows):
            ax = axes[i, j]
            if i >= len(panels):
                ax.set_visible(False)
                continue
            # y given: matplotlib skips its search for decorations above the panel (there are none;
            # ~0.3 s of ten panels) and the title stays where it would be, pixel for pixel
            ax.set_title(panels[i][0], fontsize=8, loc="left", y=1.0)
            ax.tick_params(labelsize=7)
        last = min(len(panels), rows) - 1
        axes[last, j].set_xlabel("time [s]", fontsize=8)
        axes[last, j].xaxis.set_tick_params(labelbottom=True)
    _make_ticks(fig)
    return RunFigure(list(columns), fig, axes, panel_columns)


#: tick marks made ahead per axis (a linear axis' locator asks for at most ~11, two beyond its ends)
_TICKS_AHEAD = 12


def _make_ticks(fig: Figure) -> None:
    """Make the tick marks of ``fig``'s visible panels now, with their final properties, instead of in
    its first draw (~0.2 s of the ten panels of :func:`plot_run`); the draw uses as many as it needs."""
    for ax in fig.axes:
        if ax.get_visible():
            ax.xaxis.get_major_ticks(_TICKS_AHEAD)
            ax.yaxis.get_major_ticks(_TICKS_AHEAD)


def plot_run(df: pd.DataFrame, path: Path, prepared: RunFigure | None = None) -> Path | None:
    """Time histories of a run's results (``time``, ``component.variable`` columns).

    Our dynamics: one panel per response (a_cx, a_cy, alpha_x, alpha_y, alpha_z) on
    the left; on the right the contact forces and stiffnesses of the roller groups
    3/6/7/10, 1/4/9/12 and 2/5/8/11 as 0.5 s moving means (the raw traces are a band
    the rail irregularity makes tens of newtons wide), with legends. Any other system:
    the first 8 recorded variables, one panel each. Returns ``None`` when there is
    nothing to draw. ``prepared``: :func:`prepare_run` of these columns, made ahead (another
    layout is made anew).
    """
    if len(df) < 2:
        return None
    run = prepared if prepared is not None and prepared.columns == list(df.columns) else prepare_run(df.columns)
    if run is None:
        return None
    n_columns = envelope_columns(7.5, RUN_DPI)
    t = df["time"].to_numpy()
    for j, panels in enumerate(run.panels):
        for i, (_, cols, smoothed) in enumerate(panels):
            ax = run.axes[i, j]
            for col, legend in cols:
                y = moving_mean(df, col) if smoothed else df[col]
                t_drawn, y_drawn = line_envelope(t, y.to_numpy(), n_columns)
                ax.plot(t_drawn, y_drawn, lw=0.8 if smoothed else 0.5, label=legend or _short(col))
            if len(cols) > 1:
                ax.legend(fontsize=6, loc="upper left", ncol=len(cols))
    save_figure(run.figure, path, dpi=RUN_DPI, margins=RUN_MARGINS)
    return Path(path)
