"""The slave pool: reset instances reused across executions give exactly the fresh-instance results;
failed or non-resettable instances are never reused. Fake slaves (fast) and the built FMUs (``slow``)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from cosim.errors import FMUError
from cosim.execution import Execution
from cosim.pool import SlavePool
from fmu_sources.fake import FakeSlave, fake_factory, fake_fmus
from fmu_sources.helpers import comp, conn, resolver_for, scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fakes(tmp_path_factory):
    return fake_fmus(tmp_path_factory.mktemp("pool_fakes"))


def lag_chain(slope=1.0, a=2.0, x0=0.0, t_fail=None):
    comps = [comp("r", "Ramp", slope=slope), comp("lag", "Lag", a=a, x0=x0)]
    conns = [conn("r.y", "lag.u")]
    outputs = ["r.y", "lag.x"]
    if t_fail is not None:
        comps.append(comp("f", "FailAfter", t_fail=t_fail))
        conns.append(conn("lag.x", "f.u"))
        outputs.append("f.y")
    return scenario(comps, conns, outputs=outputs, start=0.0, stop=1.0, step=0.01)


def run(fakes, sc, factory):
    from cosim.system import resolve_system

    with Execution(resolve_system(sc, resolver_for(fakes)), simulator_factory=factory) as ex:
        return ex.run()


# parameters differ from run to run, and a later run leaves a parameter at its default (x0):
# a pooled instance must not remember the previous run's values
RUNS = [dict(slope=2.0, a=3.0, x0=1.5), dict(slope=-1.0, a=0.5), dict(slope=2.0, a=3.0, x0=1.5), dict()]


def test_pooled_runs_equal_fresh_runs_exactly(fakes):
    fresh = [run(fakes, lag_chain(**kw), fake_factory()) for kw in RUNS]
    with SlavePool(fake_factory()) as pool:
        pooled = [run(fakes, lag_chain(**kw), pool) for kw in RUNS]
        assert pool.stats["opened"] == 2 and pool.stats["reused"] == 2 * (len(RUNS) - 1)
        assert pool.n_idle == 2
    for a, b in zip(fresh, pooled):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not fresh[0].equals(fresh[1]) and not fresh[0].equals(fresh[3])


def test_same_instances_are_reused_and_closed_with_the_pool(fakes):
    FakeSlave.opened.clear()
    with SlavePool(fake_factory()) as pool:
        for kw in RUNS[:2]:
            run(fakes, lag_chain(**kw), pool)
        assert len(FakeSlave.opened) == 2 and all(s.phase == "instantiated" for s in FakeSlave.opened)
    assert all(s.phase == "closed" for s in FakeSlave.opened)


def test_a_failed_instance_is_not_reused(fakes):
    FakeSlave.opened.clear()
    with SlavePool(fake_factory()) as pool:
        with pytest.raises(FMUError, match="deliberate failure"):
            run(fakes, lag_chain(t_fail=0.5), pool)
        failed = [s for s in FakeSlave.opened if s.name == "f"]
        assert failed[0].phase == "closed" and pool.stats["discarded"] == 1
        assert pool.n_idle == 2  # the healthy ramp and lag were reset and kept
        again = run(fakes, lag_chain(t_fail=10.0), pool)
        assert len([s for s in FakeSlave.opened if s.name == "f"]) == 2  # a fresh one for f
        assert pool.stats["reused"] == 2
    pd.testing.assert_frame_equal(again, run(fakes, lag_chain(t_fail=10.0), fake_factory()), check_exact=True)


class NoReset(FakeSlave):
    def reset(self) -> None:
        raise FMUError("fmi2Reset not supported", instance=self.name, function="reset", status=3)


def test_an_fmu_that_cannot_reset_gets_fresh_instances(fakes):
    base = fake_factory()

    def opener(component, logging_on):
        sim = base(component, logging_on)
        if component.name != "lag":
            return sim
        return NoReset(sim.model, sim.name, sim.description)

    FakeSlave.opened.clear()
    with SlavePool(opener) as pool:
        frames = [run(fakes, lag_chain(**kw), pool) for kw in RUNS[:3]]
        assert pool.stats["reset_failed"] == 1  # tried once, then never pooled again
        assert len([s for s in FakeSlave.opened if s.name == "lag"]) == 3
        assert pool.n_idle == 1
    for kw, df in zip(RUNS, frames):
        pd.testing.assert_frame_equal(df, run(fakes, lag_chain(**kw), fake_factory()), check_exact=True)


def test_closed_pool_refuses_and_max_idle_bounds_it(fakes):
    pool = SlavePool(fake_factory(), max_idle=1)
    run(fakes, lag_chain(), pool)
    assert pool.n_idle == 1 and pool.stats["discarded"] == 0
    pool.close()
    assert pool.n_idle == 0
    with pytest.raises(RuntimeError, match="closed"):
        run(fakes, lag_chain(), pool)
    with pytest.raises(ValueError, match="max_idle"):
        SlavePool(max_idle=-1)


def test_engine_simulate_through_the_pool_equals_fresh_instances(builtin_fmus):
    """The shipped FMUs: fmi2Reset (a new model object) then the next run's parameters, exactly as fresh."""
    from elevator_cosim import engine

    scenario_file = ROOT / "scenarios" / "paper_timevarying.toml"
    runs = [("rail.seed=3", "aero.C_hx=1.2"), ("rail.seed=4",), ("rail.seed=3", "aero.C_hx=1.2")]
    short = ("experiment.stop=0.1", "experiment.step=2e-3")
    fresh = [engine.simulate(scenario_file, short + r, pool=None) for r in runs]
    with SlavePool() as pool:
        pooled = [engine.simulate(scenario_file, short + r, pool=pool) for r in runs]
        assert pool.stats["reused"] == 2 * pool.stats["opened"] > 0
    for a, b in zip(fresh, pooled):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert not fresh[0].equals(fresh[1])


def test_a_clean_interrupt_reuses_and_an_abrupt_exit_does_not(fakes):
    from cosim.execution import Interrupted
    from cosim.system import resolve_system

    system = resolve_system(lag_chain(), resolver_for(fakes))
    with SlavePool(fake_factory({"lag": 0.3})) as pool:
        with pytest.raises(Interrupted):  # Ctrl-C inside lag's doStep: a clean stop after that step
            with Execution(system, simulator_factory=pool) as ex:
                ex.run()
        assert pool.n_idle == 2 and pool.stats["discarded"] == 0
        pd.testing.assert_frame_equal(run(fakes, lag_chain(), pool), run(fakes, lag_chain(), fake_factory()),
                                      check_exact=True)
        with pytest.raises(KeyboardInterrupt):  # not a clean stop: the instances' state is unknown
            with Execution(system, simulator_factory=pool) as ex:
                raise KeyboardInterrupt
        assert pool.n_idle == 0 and pool.stats["discarded"] == 2


def test_external_c_fmu_is_reused_with_equal_results(builtin_fmus, cfd_fmu):
    """An external C FMU (its own fmi2Reset) next to ours: pooled runs equal fresh runs."""
    from elevator_cosim import engine

    scenario_file = ROOT / "scenarios" / "external_aero.toml"
    runs = [("rail.seed=1",), ("rail.seed=2",)]
    short = ("experiment.stop=0.1", "experiment.step=2e-3")
    fresh = [engine.simulate(scenario_file, short + r, pool=None) for r in runs]
    with SlavePool() as pool:
        pooled = [engine.simulate(scenario_file, short + r, pool=pool) for r in runs]
        assert pool.stats["reused"] == pool.stats["opened"] == 4
    for a, b in zip(fresh, pooled):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
