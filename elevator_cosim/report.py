"""``report.md`` and its PNG figures for the paper ensemble study: "Comparison with the paper".

Every number in the report is labelled as *ours* (computed here, from assumed
or calibrated inputs), *calibrated* (fitted to a figure of the paper) or
*paper* (quoted from its text). Figures are drawn with matplotlib's Agg backend.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from components.aero import AeroCoefficients, AeroLoad  # noqa: E402
from components.dynamics import ElevatorDynamics  # noqa: E402
from components.metrics import RESPONSE_NAMES, constant_speed_window  # noqa: E402
from components.params import PAPER_K_C_MAX, PAPER_K_C_MIN, PAPER_K_C_PRELOAD, PAPER_PEAK_SPEED  # noqa: E402
from elevator_cosim.plots import amplitude_spectrum, line_envelope, moving_mean, save_figure  # noqa: E402
from elevator_cosim.paper_study import PAPER_MAX_ABS_CHANGE, VARIANTS, PaperVariant  # noqa: E402
from elevator_cosim.study import ROLLER_GROUPS  # noqa: E402

LABELS = {"a_cx": "a_cx [m/s²]", "a_cy": "a_cy [m/s²]", "alpha_y": "α_y [rad/s²]", "alpha_z": "α_z [rad/s²]"}
DESIGN_TEXT = {
    "paired": "paired (both cases with seed s)",
    "unpaired": "unpaired (fixed seed s, time-varying seed s+N)",
    "fixed_vs_fixed": "fixed_vs_fixed (fixed seed s vs fixed seed s+N: the null comparison, no stiffness change)",
}


def _fmt(x: float, digits: int = 3) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def _pct(x: float) -> str:
    return "—" if x is None or math.isnan(x) else f"{x:+.2f}"


# --------------------------------------------------------------------------- k_c figures


def stiffness_figures(variant: PaperVariant) -> dict[str, float]:
    """k_c at the preload and the quasi-static extremes at the paper's peak speed 6.3 m/s [N/m]."""
    dyn = ElevatorDynamics(variant.params, stiffness_mode="quasi_static", variant=variant.model)
    loads = AeroLoad(coefficients=AeroCoefficients(C_hx=variant.C_hx)).loads(np.array([0.0]),
                                                                            np.array([PAPER_PEAK_SPEED]))[0]
    k = dyn.contacts.secant(dyn.static_contact_forces(loads))
    k0 = dyn.contacts.k_pre
    loaded = max(k[i - 1] for i in ROLLER_GROUPS["loaded 3/6/7/10"])
    unloaded = min(k[i - 1] for i in ROLLER_GROUPS["unloaded 1/4/9/12"])
    y = k[[i - 1 for i in ROLLER_GROUPS["y-rollers 2/5/8/11"]]]
    return {"k_pre": k0, "k_max": float(k.max()), "k_min": float(k.min()),
            "loaded_pct": 100 * (loaded / k0 - 1), "unloaded_pct": 100 * (unloaded / k0 - 1),
            "y_pct": float(100 * np.max(np.abs(y / k0 - 1)))}


def stiffness_table(variants: Sequence[str]) -> list[str]:
    """Markdown table of the k_c figures of each variant beside the paper's."""
    lines = ["| variant | k_c(F_pre) [N/m] | k_c range at 6.3 m/s [N/m] | loaded 3/6/7/10 | unloaded 1/4/9/12 | "
             "y-rollers 2/5/8/11 | source |", "|---|---|---|---|---|---|---|"]
    for name in variants:
        v = VARIANTS[name]
        f = stiffness_figures(v)
        source = "calibrated (E_r, C_hx fitted)" if v.calibrated else "ours (assumed E_r, C_hx = 1.2)"
        lines.append(f"| {name} | {f['k_pre']:.4g} | {f['k_min']:.4g} – {f['k_max']:.4g} | "
                     f"{f['loaded_pct']:+.2f} % | {f['unloaded_pct']:+.2f} % | {f['y_pct']:+.2f} % | {source} |")
    lines.append(f"| paper | {PAPER_K_C_PRELOAD:.4g} (implied: 1.404/1.052) | {PAPER_K_C_MIN:.4g} – "
                 f"{PAPER_K_C_MAX:.4g} | +5.2 % | −4.3 % (implied: 1.277/1.3346) | \"+4.23 %\" (see below) | paper |")
    return lines


# --------------------------------------------------------------------------- figures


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
    save_figure(fig, path, dpi=DPI)
    return path


#: resolution of the report's figures [dots per inch]
DPI = 110


def _envelope_columns(width_in: float) -> int:
    """Envelope columns of a panel at most ``width_in`` inches wide: two per pixel, so the drawn band
    is the full line's (:func:`elevator_cosim.plots.line_envelope`)."""
    return int(2 * width_in * DPI)


def plot_contact_groups(varying: pd.DataFrame, path: Path) -> Path:
    """Contact force (0.5 s mean) and k_c of every roller, one column per roller group (Figs. 9-10)."""
    t = varying["time"].to_numpy()
    # one y scale per row: the y-rollers' flat k_c then reads as flat, not as rounding noise
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5), sharex=True, sharey="row")
    columns = _envelope_columns(14 / 3)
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
    save_figure(fig, path, dpi=DPI)
    return path


def plot_response(frames: Mapping[str, pd.DataFrame], name: str, path: Path) -> Path:
    """Time history and 0-5 Hz amplitude spectrum (log scale) of one response, both cases (Figs. 11-18)."""
    fig, (ax_t, ax_f) = plt.subplots(2, 1, figsize=(10, 6.5))
    for case, df in frames.items():
        t, x = df["time"].to_numpy(), df[name].to_numpy()
        ax_t.plot(*line_envelope(t, x, _envelope_columns(10)), lw=0.5, label=f"{case.replace('_', '-')} k_c")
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
    save_figure(fig, path, dpi=DPI)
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


# --------------------------------------------------------------------------- tables


def table4(summary: pd.DataFrame, variant: str, statistic: str = "max_abs") -> list[str]:
    """Markdown Table 4 equivalent: mean % change with its 95 % CI, sd, 5-95 % range, per design."""
    sub = summary[(summary["variant"] == variant) & (summary["statistic"] == statistic)]
    designs = list(dict.fromkeys(sub["design"]))
    head = "| signal | " + " | ".join(f"{d}: mean [95 % CI] (sd; 5–95 %)" for d in designs) + " | paper |"
    lines = [head, "|---" * (len(designs) + 2) + "|"]
    for name in RESPONSE_NAMES:
        cells = []
        for d in designs:
            r = sub[(sub["design"] == d) & (sub["signal"] == name)]
            if r.empty:
                cells.append("—")
                continue
            r = r.iloc[0]
            cells.append(f"{_pct(r['mean'])} [{_pct(r['ci_low'])}, {_pct(r['ci_high'])}] "
                         f"({_fmt(r['sd'])}; {_pct(r['p5'])} … {_pct(r['p95'])}), n={int(r['n'])}")
        paper = PAPER_MAX_ABS_CHANGE.get(name) if statistic == "max_abs" else None
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {'—' if paper is None else f'+{paper:.2f}'} |")
    return lines


def ride_table(runs: pd.DataFrame, variant: str) -> list[str]:
    """Markdown table of the W_d ride figures [mg], ensemble mean ± sd per case, whole run and constant speed."""
    ok = runs[(runs["variant"] == variant) & (runs["error"].fillna("").astype(str) == "")]
    lines = ["| signal | case | max p-p, whole run | A95 p-p, whole run | max p-p, constant speed | "
             "A95 p-p, constant speed |", "|---|---|---|---|---|---|"]
    for name in ("a_cx", "a_cy"):
        for case, group in ok.groupby("case", sort=False):
            cells = []
            for fig in ("wd_max_pp_mg", "wd_a95_pp_mg", "wd_max_pp_mg_const", "wd_a95_pp_mg_const"):
                x = group[f"{name}.{fig}"].astype(float)
                cells.append(f"{_fmt(x.mean())} ± {_fmt(x.std())}" if x.notna().any() else "—")
            lines.append(f"| {name} | {case} | " + " | ".join(cells) + " |")
    return lines


# --------------------------------------------------------------------------- the report


def write_report(out_dir: Path, manifest: Mapping[str, Any], runs: pd.DataFrame, changes: pd.DataFrame,
                 summary: pd.DataFrame, frames: Mapping[str, pd.DataFrame] | None,
                 frames_label: str = "", time_histories: Sequence[str] | None = None) -> Path:
    """Write ``report.md`` and its figures (``figures/*.png``) into ``out_dir``; returns the report path.

    ``time_histories``: the lines of :func:`time_history_section`, drawn before; else it is drawn
    here from ``frames`` (if any).
    """
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    variants = list(dict.fromkeys(runs["variant"]))
    failed = int((runs["error"].fillna("").astype(str) != "").sum())
    lines = ["# Comparison with the paper (Qin & Yang 2021)", "",
             "A comparison, not a reproduction: the paper's structural parameters (Table 3), aero coefficients "
             "(Table 2) and filter settings are lost, so every response number here is *ours*, from assumed "
             "or calibrated inputs; *paper* marks values quoted from its text.", "",
             f"* runs: {len(runs)} ({failed} failed), seeds {manifest.get('seeds_text')}, design "
             f"`{manifest.get('design')}`, ride {manifest.get('t_stop')} s at dt = {manifest.get('dt')} s, "
             f"backend {manifest.get('backend')}, wall time {manifest.get('wall_time_s', 0):.1f} s",
             "* designs: " + "; ".join(DESIGN_TEXT[d] for d in dict.fromkeys(changes["design"])),
             "* % change = 100 (time-varying − fixed) / fixed of each run's statistic; the interval is the "
             "Student-t 95 % confidence interval of the ensemble mean.", "",
             "## Contact stiffness", "",
             "Computed from the quasi-static contact equilibrium at 6.3 m/s (the same for every seed).", ""]
    lines += stiffness_table(variants)
    lines += ["", "The paper's range 1.277–1.404e5 N/m is read as unloaded minimum to loaded maximum, which "
              "implies k_c(F_pre) = 1.404e5/1.052 = 1.335e5 N/m. Its \"+4.23 % at rollers 2/5/8/11\" "
              "contradicts its own text (the y-rollers keep F_pre, Sec. 4.1–4.2); 1.277/1.3346 = −4.3 % "
              "suggests it is the drop of rollers 1/4/9/12. With Eq. 4 the unloaded rollers soften more than "
              "the loaded ones stiffen, so −4.3 % and +5.2 % cannot both hold: the calibration fits k_c(F_pre) "
              "and +5.2 % and reports the minimum it gives.", ""]
    lines += ["## Table 4 equivalent: % change of max |·|, time-varying vs fixed", ""]
    for v in variants:
        lines += [f"### {v}: {VARIANTS[v].description}", ""] + table4(summary, v) + [""]
        hist = plot_histograms(changes, v, fig_dir / f"hist_{v}.png")
        lines += [f"![histograms {v}](figures/{hist.name})", ""]
        lines += ["% change of the RMS (mean |·| in summary.csv):", ""] + table4(summary, v, "rms") + [""]
    lines += ["## Ride quality (ISO 18738-1 style, W_d per ISO 2631-1, milli-g)", "",
              "Ensemble mean ± sd over the seeds of each case; the constant-speed window is where |v| stays "
              "within 0.5 % of its maximum (7–9 s in the paper profile). The paper gives no ride-quality "
              "figure.", ""]
    for v in variants:
        lines += [f"### {v}", ""] + ride_table(runs, v) + [""]
    if time_histories is None and frames:
        time_histories = time_history_section(frames, fig_dir, frames_label)
    lines += list(time_histories or [])
    lines += ["## Where each number comes from", "",
              "* paper: F_pre = 40 N, σ = 0.6 mm, ρ, A, l_ref, the speed profile's phases and 6.3 m/s, the k_c "
              "range 1.277–1.404e5 N/m, +5.2 %, the response changes +16.97 / +8.04 / +15.13 %.",
              "* assumed (ours): all structural parameters except F_pre (Table 3 is lost), C_hx = 1.2, the "
              "Savitzky–Golay window 21 / order 3 at 1 ms, the jerk phases of the profile (README table).",
              "* calibrated: E_r and C_hx of the `calibrated` and `literal` variants "
              "(components.calibration.calibrate_to_paper).",
              "* printed: the `printed_signs` / `printed_matrices` variants use the paper's printed F_12 signs "
              "and K/C entries (README lists each).",
              "* computed: every % change, CI, ride figure and k_c value above.", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
