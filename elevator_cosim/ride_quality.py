"""ISO 18738-1 style ride quality of any results CSV (``elevator-cosim ride-quality``).

For each acceleration column: the ISO 2631-1 weighting of its axis (W_d
horizontal, W_k vertical, band-limited 0.4-100 Hz), then the maximum and the A95
of the peak-to-peak values, in m/s2 and milli-g; for the whole record and, when a
speed column is given, for the constant-speed window.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

from elevator_cosim.choices import AXES
from elevator_cosim.cli import command

if TYPE_CHECKING:
    import pandas as pd


def ride_quality_report(df: pd.DataFrame, signals: Sequence[str], axis: str = "horizontal",
                        speed: str | None = None) -> dict[str, Any]:
    """The ride-quality JSON content of ``signals`` [m/s2] of a table with a ``time`` column [s].

    Parameters
    ----------
    df : pandas.DataFrame
    signals : sequence of str
        Acceleration columns.
    axis : str
        ``"horizontal"`` (W_d) or ``"vertical"`` (W_k).
    speed : str, optional
        Speed column [m/s]; adds the constant-speed window.
    """
    from components.metrics import AXIS_WEIGHTING, constant_speed_window, peak_to_peak_summary

    if axis not in AXIS_WEIGHTING:
        raise ValueError(f"--axis must be one of {sorted(AXIS_WEIGHTING)}, got {axis!r}")
    if "time" not in df:
        raise ValueError("the CSV has no 'time' column")
    for col in list(signals) + ([speed] if speed else []):
        if col not in df:
            raise ValueError(f"the CSV has no column {col!r} (columns: {', '.join(map(str, df.columns[:20]))})")
    if not signals:
        raise ValueError("give at least one --signal COLUMN")
    weighting = AXIS_WEIGHTING[axis]
    t = df["time"].to_numpy(dtype=float)
    window = constant_speed_window(t, df[speed].to_numpy(dtype=float)) if speed else None
    out: dict[str, Any] = {
        "weighting": f"{'W_d' if weighting == 'Wd' else 'W_k'} (ISO 2631-1, band-limited 0.4-100 Hz)",
        "axis": axis, "method": "ISO 18738-1 style: max and A95 of the weighted peak-to-peak values",
        "constant_speed_window_s": list(window) if window else None, "signals": {}}
    for col in signals:
        x = df[col].to_numpy(dtype=float)
        entry = {"whole_run": _figures(peak_to_peak_summary(t, x, weighting))}
        if speed:
            entry["constant_speed"] = _figures(peak_to_peak_summary(t, x, weighting, window)) if window else None
        out["signals"][col] = entry
    return out


def _figures(summary: dict[str, float]) -> dict[str, dict[str, float]]:
    return {"max_peak_to_peak": {"m/s2": summary["max_pp"], "mg": summary["max_pp_mg"]},
            "a95_peak_to_peak": {"m/s2": summary["a95_pp"], "mg": summary["a95_pp_mg"]}}


def _ride_quality_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ride-quality RESULTS.csv --signal COL ... [--axis] [--speed COL] [-o FILE]``."""
    p.add_argument("results", type=Path, help="a CSV with a 'time' column [s], e.g. results.csv or a measurement")
    p.add_argument("--signal", action="append", required=True, metavar="COL", help="acceleration column [m/s2]; repeatable")
    p.add_argument("--axis", choices=AXES, default="horizontal",
                   help="horizontal: W_d (default); vertical: W_k")
    p.add_argument("--speed", metavar="COL", default=None, help="speed column [m/s]: adds the constant-speed window")
    p.add_argument("-o", "--output", type=Path, default=None, help="also write the JSON to this file")


@command("ride-quality", "ISO 18738-1 style ride quality (W_d / W_k peak-to-peak) of any CSV with a time column",
         configure=_ride_quality_args)
def cmd_ride_quality(args: argparse.Namespace) -> int:
    """``ride-quality``: print (and optionally write) the JSON."""
    if not args.results.exists():
        raise FileNotFoundError(f"no such results file: {args.results}")
    import pandas as pd

    report = ride_quality_report(pd.read_csv(args.results), args.signal, args.axis, args.speed)
    report["source"] = str(args.results)
    text = json.dumps(report, indent=2)
    if args.output is not None:
        args.output.write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0
