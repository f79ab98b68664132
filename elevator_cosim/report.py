"""``report.md`` and its PNG figures for the paper ensemble study: "Comparison with the paper".

Every number in the report is labelled as *ours* (computed here, from assumed
or calibrated inputs), *calibrated* (fitted to a figure of the paper) or
*paper* (quoted from its text). The figures are :mod:`elevator_cosim.report_figures`' (matplotlib,
imported only where one is drawn here).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from components.aero import AeroCoefficients, AeroLoad
from components.dynamics import ElevatorDynamics
from components.metrics import RESPONSE_NAMES
from components.model import ROLLER_GROUPS
from components.params import PAPER_K_C_MAX, PAPER_K_C_MIN, PAPER_K_C_PRELOAD, PAPER_PEAK_SPEED
from elevator_cosim.paper_study import PAPER_MAX_ABS_CHANGE, VARIANTS, PaperVariant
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


def _figures():
    """:mod:`elevator_cosim.report_figures`, imported where a figure is drawn in this process (matplotlib)."""
    from elevator_cosim import report_figures

    return report_figures


def write_report(out_dir: Path, manifest: Mapping[str, Any], runs: pd.DataFrame, changes: pd.DataFrame,
                 summary: pd.DataFrame, frames: Mapping[str, pd.DataFrame] | None,
                 frames_label: str = "", time_histories: Sequence[str] | None = None,
                 histograms: Mapping[str, Path] | None = None) -> Path:
    """Write ``report.md`` and its figures (``figures/*.png``) into ``out_dir``; returns the report path.

    ``time_histories``: the lines of :func:`elevator_cosim.report_figures.time_history_section`,
    drawn before; else it is drawn here from ``frames`` (if any). ``histograms``: variant -> the
    path of its :func:`~elevator_cosim.report_figures.plot_histograms` figure, drawn before; else
    drawn here.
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
        hist = histograms[v] if histograms and v in histograms else _figures().plot_histograms(
            changes, v, fig_dir / f"hist_{v}.png")
        lines += [f"![histograms {v}](figures/{hist.name})", ""]
        lines += ["% change of the RMS (mean |·| in summary.csv):", ""] + table4(summary, v, "rms") + [""]
    lines += ["## Ride quality (ISO 18738-1 style, W_d per ISO 2631-1, milli-g)", "",
              "Ensemble mean ± sd over the seeds of each case; the constant-speed window is where |v| stays "
              "within 0.5 % of its maximum (7–9 s in the paper profile). The paper gives no ride-quality "
              "figure.", ""]
    for v in variants:
        lines += [f"### {v}", ""] + ride_table(runs, v) + [""]
    if time_histories is None and frames:
        time_histories = _figures().time_history_section(frames, fig_dir, frames_label)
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
