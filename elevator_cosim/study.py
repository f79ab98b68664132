"""Study tools: reproduction of the seed paper's comparison, parameter sweeps.

The paper (Qin & Yang 2021, Table 4 and Sec. 4) compares the fixed contact
stiffness with the time-varying one under the aero load. :func:`paper_study`
runs both cases -- monolithically (fast path) or as a co-simulation of the
shipped scenario files -- and :func:`paper_table` sets our numbers beside the
paper's. :func:`sweep` repeats the comparison over one parameter.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Literal

import pandas as pd

from components.aero import AeroCoefficients, AeroLoad
from components.metrics import percent_change, response_statistics, ride_quality, stiffness_range
from components.model import ROLLER_GROUPS  # noqa: F401 -- re-exported (elevator_cosim.report)
from components.monolithic import MonolithicConfig, run_monolithic
from components.params import DEFAULT_PARAMS

log = logging.getLogger(__name__)

Backend = Literal["monolithic", "cosim"]
Progress = Callable[[int, int], None]

#: The paper's reported figures (Sec. 4.2-4.3, Conclusions).
PAPER_FIGURES = {
    "k_c_min": 1.277e5,
    "k_c_max": 1.404e5,
    "k_c_increase_loaded_pct": 5.2,
    "max_abs_change_pct": {"a_cx": 16.97, "a_cy": 8.04, "alpha_y": 15.13},
}
LOADED_ROLLERS = ROLLER_GROUPS["loaded 3/6/7/10"]
#: stiffness mode -> shipped scenario of that paper case
PAPER_SCENARIOS = {"fixed": "paper_fixed", "quasi_static": "paper_timevarying"}


@dataclass
class PaperStudy:
    """Both runs of the paper's comparison and their statistics.

    Attributes
    ----------
    fixed, varying : pandas.DataFrame
        Runs with unprefixed columns (``a_cx``, ``k_c3``, ...).
    stats_fixed, stats_varying : pandas.DataFrame
        :func:`components.metrics.response_statistics` of each run.
    change : pandas.DataFrame
        Percent change varying vs fixed [%].
    ride_fixed, ride_varying : pandas.DataFrame
        :func:`components.metrics.ride_quality` (W_d-weighted peak-to-peak) of each run.
    """

    fixed: pd.DataFrame
    varying: pd.DataFrame
    stats_fixed: pd.DataFrame = field(init=False)
    stats_varying: pd.DataFrame = field(init=False)
    change: pd.DataFrame = field(init=False)
    ride_fixed: pd.DataFrame = field(init=False)
    ride_varying: pd.DataFrame = field(init=False)

    def __post_init__(self) -> None:
        self.stats_fixed = response_statistics(self.fixed)
        self.stats_varying = response_statistics(self.varying)
        self.change = percent_change(self.stats_fixed, self.stats_varying)
        self.ride_fixed = ride_quality(self.fixed)
        self.ride_varying = ride_quality(self.varying)

    @property
    def k_c_range(self) -> tuple[float, float]:
        """Contact stiffness range of the time-varying run [N/m]."""
        return stiffness_range(self.varying)

    @property
    def k_c_increase_loaded_pct(self) -> float:
        """Peak increase of k_c on the loaded rollers 3/6/7/10 over the preload value [%]."""
        cols = [f"k_c{i}" for i in LOADED_ROLLERS]
        k0 = float(self.fixed["k_c3"].iloc[0])
        return 100.0 * (float(self.varying[cols].to_numpy().max()) - k0) / k0


def strip_prefix(df: pd.DataFrame) -> pd.DataFrame:
    """Drop ``component.`` prefixes from co-simulation result columns (first occurrence wins)."""
    renamed = {c: c.split(".", 1)[1] if "." in c else c for c in df.columns}
    out = df.rename(columns=renamed)
    return out.loc[:, ~out.columns.duplicated()]


def _run_monolithic(mode: str, t_stop: float, dt: float, C_hx: float | None,
                    params_changes: dict, progress: Progress | None) -> pd.DataFrame:
    aero = AeroLoad() if C_hx is None else AeroLoad(coefficients=AeroCoefficients(C_hx=C_hx))
    cfg = MonolithicConfig(params=DEFAULT_PARAMS.replace(**params_changes), stiffness_mode=mode,
                           dt=dt, t_stop=t_stop, aero=aero)
    return run_monolithic(cfg, progress)


def _run_cosim(mode: str, t_stop: float, dt: float, C_hx: float | None,
               params_changes: dict, progress: Progress | None) -> pd.DataFrame:
    from cosim.execution import Execution
    from cosim.scenario import load_scenario
    from cosim.system import resolve_system
    from elevator_cosim.resolver import fmu_resolver, shipped_scenario

    if mode not in PAPER_SCENARIOS:
        raise ValueError(f"the co-simulation backend runs the paper cases {sorted(PAPER_SCENARIOS)}, not {mode!r}")
    overrides = [f"dyn.{k}={v!r}" for k, v in params_changes.items()]
    if C_hx is not None:
        overrides.append(f"aero.C_hx={C_hx!r}")
    overrides += [f"experiment.stop={t_stop!r}", f"experiment.step={dt!r}"]
    # every change goes through the one validation path: a new ResolvedSystem
    system = resolve_system(load_scenario(shipped_scenario(PAPER_SCENARIOS[mode])), fmu_resolver)
    system = system.with_overrides(overrides)
    with Execution(system) as execution:
        return strip_prefix(execution.run(progress=progress))


def run_case(mode: str, backend: Backend = "monolithic", t_stop: float = 22.0, dt: float = 1e-3,
             C_hx: float | None = None, params_changes: dict | None = None,
             progress: Progress | None = None) -> pd.DataFrame:
    """One run of the paper set-up with stiffness ``mode``; columns without prefixes."""
    runners = {"monolithic": _run_monolithic, "cosim": _run_cosim}
    if backend not in runners:
        raise ValueError(f"backend must be one of {sorted(runners)}, got {backend!r}")
    return runners[backend](mode, t_stop, dt, C_hx, dict(params_changes or {}), progress)


def paper_study(backend: Backend = "monolithic", t_stop: float = 22.0, dt: float = 1e-3,
                progress: Progress | None = None, **kwargs) -> PaperStudy:
    """Run the fixed and the time-varying (quasi-static) case and compare them."""
    fixed = run_case("fixed", backend, t_stop, dt, progress=progress, **kwargs)
    varying = run_case("quasi_static", backend, t_stop, dt, progress=progress, **kwargs)
    return PaperStudy(fixed, varying)


def paper_table(study: PaperStudy) -> pd.DataFrame:
    """Our figures beside the paper's (the paper's Table 4 itself is lost; its text gives these)."""
    k_lo, k_hi = study.k_c_range
    rows = [("k_c min [N/m]", k_lo, PAPER_FIGURES["k_c_min"]),
            ("k_c max [N/m]", k_hi, PAPER_FIGURES["k_c_max"]),
            ("k_c increase, rollers 3/6/7/10 [%]", study.k_c_increase_loaded_pct,
             PAPER_FIGURES["k_c_increase_loaded_pct"])]
    for name in ("a_cx", "a_cy", "alpha_y", "alpha_z"):
        paper = PAPER_FIGURES["max_abs_change_pct"].get(name, float("nan"))
        rows.append((f"max |{name}| change [%]", float(study.change.loc[name, "max_abs"]), paper))
        rows.append((f"RMS {name} change [%]", float(study.change.loc[name, "rms"]), float("nan")))
    ride_change = percent_change(study.ride_fixed, study.ride_varying)
    for name in study.ride_varying.index:
        rows.append((f"{name} W_d max p-p, time-varying [mg]", float(study.ride_varying.loc[name, "max_pp_mg"]),
                     float("nan")))
        rows.append((f"{name} W_d A95 p-p, time-varying [mg]", float(study.ride_varying.loc[name, "a95_pp_mg"]),
                     float("nan")))
        rows.append((f"{name} W_d A95 p-p change [%]", float(ride_change.loc[name, "a95_pp"]), float("nan")))
    return pd.DataFrame(rows, columns=["quantity", "this model", "paper"]).set_index("quantity")


def sweep(parameter: str, values: list[float], t_stop: float = 22.0, dt: float = 1e-3,
          progress: Progress | None = None) -> pd.DataFrame:
    """Percent change (time-varying vs fixed) of the peak responses over one parameter.

    Parameters
    ----------
    parameter : str
        ``"C_hx"`` or any :class:`~components.params.ElevatorParams` field.
    values : list of float
        Values to try.

    Returns
    -------
    pandas.DataFrame
        Index = values; columns = max-abs percent change of each response and the k_c range.
    """
    if parameter != "C_hx" and parameter not in DEFAULT_PARAMS.as_dict():
        raise ValueError(f"unknown sweep parameter {parameter!r}")
    rows = {}
    for i, value in enumerate(values):
        kw = {"C_hx": value} if parameter == "C_hx" else {"params_changes": {parameter: value}}
        study = paper_study("monolithic", t_stop, dt, **kw)
        row = study.change["max_abs"].add_prefix("max_abs_change_pct_").to_dict()
        row["k_c_min"], row["k_c_max"] = study.k_c_range
        rows[value] = row
        if progress is not None:
            progress(i + 1, len(values))
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = parameter
    return frame
