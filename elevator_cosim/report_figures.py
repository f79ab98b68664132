"""The figures of ``report.md`` (matplotlib, Agg backend): histograms of the changes and the
time histories of one recorded pair.

Apart from :mod:`elevator_cosim.report` (the text), so that a study that draws its figures in a
child process (:class:`elevator_cosim.background.ForkedWorker`) does not import matplotlib itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from components.metrics import RESPONSE_NAMES, constant_speed_window  # noqa: E402
from components.model import ROLLER_GROUPS  # noqa: E402
from elevator_cosim.paper_study import PAPER_MAX_ABS_CHANGE  # noqa: E402
from elevator_cosim.plots import (Margins, amplitude_spectrum, envelope_columns, line_envelope,  # noqa: E402
                                  moving_mean, save_figure)

LABELS = {"a_cx": "a_cx [m/s²]", "a_cy": "a_cy [m/s²]", "alpha_y": "α_y [rad/s²]", "alpha_z": "α_z [rad/s²]"}
#: resolution of the report's figures [dots per inch]
DPI = 110
#: layouts of the report's figures (room for 7-character tick labels at 10 pt, and the axis labels)
HISTOGRAM_MARGINS = Margins(left=0.62, right=0.15, bottom=0.6, top=0.72, wgap=0.45)
CONTACT_MARGINS = Margins(left=1.1, right=0.15, bottom=0.6, top=0.4, wgap=0.22, hgap=0.22)
RESPONSE_MARGINS = Margins(left=1.05, right=0.2, bottom=0.6, top=0.16, hgap=0.6)


def plot_histograms(changes: pd.DataFrame, variant: str, path: Path) -> Path:
    """Histograms of the % change of max |.| per signal and design, the paper's value marked."""
    sub = changes[changes["variant"] == variant]
    fig, axes = plt.subplots(1, len(RESPONSE_NAMES), figsize=(14, 3.6))
    for ax, name in zip(axes, RESPONSE_NAMES):
        col = f"{name}.max_abs"
        values = sub[col].dropna().to_numpy()
        # common bins, so that the narrow paired spread and the wide unpaired one compare at a glance
        bins = np.histogram_bin_edges(values, bins=min(40, max(10, values.size))) if values.size else 10
        for design, group in sub.groupby("design", sort=False):
            x = group[col].dropna().to_numpy()
            if x.size:
                # one filled outline per design, not a patch per bar: the same picture, drawn ~5x faster
                ax.hist(x, bins=bins, alpha=0.55, histtype="stepfilled", label=f"{design} (n={x.size})")
        if name in PAPER_MAX_ABS_CHANGE:
            ax.axvline(PAPER_MAX_ABS_CHANGE[name], color="k", ls="--", lw=1.2, label="paper")
        ax.set_title(f"max |{name}|")
        ax.set_xlabel("change, time-varying vs fixed [%]")
    axes[0].set_ylabel("pairs")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"variant {variant}: % change of the peak response over the ensemble")
    save_figure(fig, path, dpi=DPI, margins=HISTOGRAM_MARGINS)
    return path


def plot_contact_groups(varying: pd.DataFrame, path: Path) -> Path:
    """Contact force (0.5 s mean) and k_c of every roller, one column per roller group (Figs. 9-10)."""
    t = varying["time"].to_numpy()
    # one y scale per row: the y-rollers' flat k_c then reads as flat, not as rounding noise
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5), sharex=True, sharey="row")
    columns = envelope_columns(14 / 3, DPI)
    for j, (group, rollers) in enumerate(ROLLER_GROUPS.items()):
        for i in rollers:
            style = "-" if i <= 6 else "--"  # top shoes solid, bottom dashed
            axes[0, j].plot(*line_envelope(t, moving_mean(varying, f"f_c{i}").to_numpy(), columns), style,
                            lw=1, label=f"roller {i} ({'top' if i <= 6 else 'bottom'})")
            axes[1, j].plot(*line_envelope(t, varying[f"k_c{i}"].to_numpy(), columns), style, lw=1,
                            label=f"roller {i}")
        axes[0, j].set_title(group)
        axes[0, j].legend(fontsize=7)
        axes[1, j].legend(fontsize=7)
        axes[1, j].set_xlabel("time [s]")
    axes[0, 0].set_ylabel("contact force f_c, 0.5 s mean [N]")
    axes[1, 0].set_ylabel("contact stiffness k_c [N/m]")
    axes[1, 0].ticklabel_format(axis="y", useOffset=False)
    save_figure(fig, path, dpi=DPI, margins=CONTACT_MARGINS)
    return path


def plot_response(frames: Mapping[str, pd.DataFrame], name: str, path: Path) -> Path:
    """Time history and 0-5 Hz amplitude spectrum (log scale) of one response, both cases (Figs. 11-18)."""
    fig, (ax_t, ax_f) = plt.subplots(2, 1, figsize=(10, 6.5))
    for case, df in frames.items():
        t, x = df["time"].to_numpy(), df[name].to_numpy()
        ax_t.plot(*line_envelope(t, x, envelope_columns(10, DPI)), lw=0.5, label=f"{case.replace('_', '-')} k_c")
        f, amp = amplitude_spectrum(t, x)
        keep = (f > 0) & (f <= 5.0)
        ax_f.semilogy(f[keep], amp[keep], lw=0.8, label=f"{case.replace('_', '-')} k_c")
    ax_t.set_xlabel("time [s]")
    ax_t.set_ylabel(LABELS.get(name, name))
    ax_t.legend(fontsize=8)
    ax_f.set_xlabel("frequency [Hz]")
    ax_f.set_ylabel("amplitude (log scale)")
    ax_f.set_xlim(0, 5)
    ax_f.legend(fontsize=8)
    save_figure(fig, path, dpi=DPI, margins=RESPONSE_MARGINS)
    return path


def time_history_section(frames: Mapping[str, pd.DataFrame], fig_dir: Path, label: str) -> list[str]:
    """The report's time-history section: its lines, with the figures of ``frames`` drawn into ``fig_dir``.

    ``frames``: both cases of one ride (:func:`elevator_cosim.paper_study.recorded_pair`). It needs no
    ensemble result, so a study draws it while its runner works.
    """
    fig_dir.mkdir(parents=True, exist_ok=True)
    lines = [f"## Time histories ({label})", "",
             "Figs. 9/10 equivalents (contact force as 0.5 s means, k_c) and Figs. 11–18 equivalents "
             "(responses and their 0–5 Hz spectra on a log scale).", ""]
    contact = plot_contact_groups(frames["time_varying"], fig_dir / "contact.png")
    lines += [f"![contact force and stiffness](figures/{contact.name})", ""]
    for name in RESPONSE_NAMES:
        p = plot_response(frames, name, fig_dir / f"response_{name}.png")
        lines += [f"![{name}](figures/{p.name})", ""]
    t = frames["time_varying"]["time"].to_numpy()
    if "v" in frames["time_varying"]:
        window = constant_speed_window(t, frames["time_varying"]["v"].to_numpy())
        if window:
            lines += [f"Constant-speed window of this ride: {window[0]:.2f}–{window[1]:.2f} s.", ""]
    return lines
