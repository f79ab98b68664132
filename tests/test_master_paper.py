"""The master over our three FMUs against the monolithic runner (same steps).

Gauss–Seidel in scenario order (sources first) must reproduce the monolithic
run; Jacobi must equal the monolithic integrator fed with one-step delayed
sources, and its distance to the monolithic run must shrink at first order.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_timevarying.toml"


def _paper(stop: float, step: float, algorithm: str):
    from cosim.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    sc.experiment = dataclasses.replace(sc.experiment, stop=stop, step=step, algorithm=algorithm)
    return sc


@pytest.fixture(scope="module")
def resolver(tmp_path_factory):
    """Builds our FMUs into a private folder: the shared build folder may be
    rebuilt by another process while these tests run."""
    from fmus import build

    folder = tmp_path_factory.mktemp("paper_fmus")

    def resolve(spec, scenario_dir):
        from cosim.scenario import default_fmu_resolver

        if spec.startswith("builtin:"):
            return build.builtin_fmu_path(spec.split(":", 1)[1], build_dir=folder)
        return default_fmu_resolver(spec, scenario_dir)

    return resolve


def _run(sc, resolver):
    from cosim.execution import Execution
    from cosim.system import resolve_system

    with Execution(resolve_system(sc, resolver)) as ex:
        return ex.run()


def _mono_config(stop: float, step: float):
    from components.monolithic import MonolithicConfig

    return MonolithicConfig(stiffness_mode="quasi_static", dt=step, t_start=0.0, t_stop=stop)


COLUMNS = ("a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z")


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_gauss_seidel_reproduces_monolithic(resolver):
    from components.monolithic import run_monolithic

    stop, step = 1.0, 1e-3
    df = _run(_paper(stop, step, "gauss-seidel"), resolver)
    mono = run_monolithic(_mono_config(stop, step))
    assert len(df) == len(mono)
    for col in COLUMNS:
        assert _rel(df[f"dyn.{col}"].to_numpy(), mono[col].to_numpy()) < 1e-9, col


def test_jacobi_is_monolithic_with_one_step_delayed_sources(resolver):
    from components import monolithic as m
    from components.aero import AERO_NAMES
    from components.rail import EXCITATION_NAMES

    stop, step = 1.0, 1e-3
    df = _run(_paper(stop, step, "jacobi"), resolver)
    cfg = _mono_config(stop, step)
    t = m.time_grid(cfg.t_start, cfg.t_stop, cfg.dt)
    sig = m.source_signals(cfg, t)

    def delayed(names):
        x = np.column_stack([sig[n] for n in names])
        return np.vstack([x[:1], x[:-1]])

    out = m._integrate(cfg, t, delayed(AERO_NAMES), delayed(EXCITATION_NAMES), None)
    for k, col in enumerate(m.OUTPUT_NAMES):
        if col in COLUMNS:
            assert _rel(df[f"dyn.{col}"].to_numpy(), out[:, k]) < 1e-9, col


def test_jacobi_converges_at_first_order(resolver):
    from components.monolithic import run_monolithic

    stop = 1.0
    errors = []
    for step in (4e-3, 2e-3, 1e-3):
        df = _run(_paper(stop, step, "jacobi"), resolver)
        mono = run_monolithic(_mono_config(stop, step))
        errors.append(_rel(df["dyn.a_cx"].to_numpy(), mono["a_cx"].to_numpy()))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(1.6 < r < 2.5 for r in ratios), (errors, ratios)


def test_event_retunes_the_aero_coefficient(resolver):
    from cosim.spec import Event, VariableRef

    sc = _paper(2.0, 1e-3, "gauss-seidel")
    sc.events = [Event(1.0, VariableRef("aero", "C_hx"), "set", 2.4)]  # a tunable parameter
    df = _run(sc, resolver)
    v, F = df["aero.v"].to_numpy(), df["aero.F_hx"].to_numpy()
    # the event acts from the step starting at 1 s: F_hx(t > 1 s) uses the new coefficient
    C = np.where(df["time"].to_numpy() > 1.0 + 1e-9, 2.4, 1.2)
    np.testing.assert_allclose(F, 0.5 * C * 1.225 * v**2 * 3.8, rtol=1e-12)
