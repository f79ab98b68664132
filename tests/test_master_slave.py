"""Slave lifecycle, typed access, error wrapping; dependency graph; error messages."""
from __future__ import annotations

import numpy as np
import pytest

from cosim.errors import CosimError, FMUError
from cosim.graph import find_algebraic_loops
from cosim.slave import Slave, describe
from fmu_sources.helpers import get_fmus


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return get_fmus(tmp_path_factory.mktemp("master_fmus"))


@pytest.mark.slow
def test_describe_reads_variables_and_dependencies(fmus):
    d = describe(fmus["Sum"])
    assert [v.name for v in d.inputs] == ["u1", "u2"]
    assert d.variables["y"].dependencies == ("u1", "u2")
    assert d.variables["y"].causality == "output" and d.variables["y"].type == "Real"
    assert d.can_get_and_set_state
    assert describe(fmus["Lag"]).variables["x"].dependencies == ()
    assert describe(fmus["Ramp"]).variables["steps"].type == "Integer"


def test_describe_missing_file(tmp_path):
    with pytest.raises(FMUError, match="cannot read FMU"):
        describe(tmp_path / "nope.fmu")


@pytest.mark.slow
def test_slave_lifecycle_and_batched_real_access(fmus):
    with Slave(fmus["Gain"], "g") as s:
        folder = s.unzip_dir
        assert folder.is_dir()
        s.setup_experiment(0.0, 1.0)
        s.set_values({"k": 3, "b": 0.5})
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        u, y = s.real_refs(["u"]), s.real_refs(["y"])
        s.set_real(u, np.array([2.0]))
        s.do_step(0.0, 0.1)
        assert s.get_real(y)[0] == pytest.approx(6.5)
        assert s.get_values(["k"]) == {"k": 3.0}
    assert not folder.exists()
    assert s.phase == "closed"


@pytest.mark.slow
def test_typed_setting_rejects_bad_values(fmus):
    with Slave(fmus["Gain"], "g") as s:
        with pytest.raises(ValueError, match=r"g\.k \(Real\)"):
            s.set_values({"k": "abc"})
        with pytest.raises(ValueError, match="has no variable"):
            s.set_values({"nope": 1.0})
        with pytest.raises(ValueError, match="not Real"):
            Slave.real_refs(Slave(fmus["Ramp"], "r"), ["steps"])


@pytest.mark.slow
def test_failed_do_step_raises_fmu_error_and_still_frees(fmus):
    with Slave(fmus["FailAfter"], "f") as s:
        folder = s.unzip_dir
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        s.do_step(0.0, 0.5)
        with pytest.raises(FMUError) as info:
            s.do_step(0.5 + 1e-9, 0.5)
    assert info.value.status == 2 and info.value.function == "doStep"
    assert "deliberate failure" in str(info.value)
    assert not folder.exists()


@pytest.mark.slow
def test_state_round_trip(fmus):
    with Slave(fmus["Lag"], "l") as s:
        s.setup_experiment(0.0)
        s.set_values({"x0": 1.0, "a": 1.0})
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        x = s.real_refs(["x"])
        state = s.get_state()
        s.do_step(0.0, 0.1)
        first = s.get_real(x)[0]
        s.set_state(state)
        s.do_step(0.0, 0.1)
        assert s.get_real(x)[0] == first
        s.free_state(state)


def test_error_message_format():
    err = CosimError("boom", instance="dyn", function="doStep", status=3, time=1.234)
    assert str(err) == "dyn.doStep at t=1.234 s returned fmi2Error: boom"
    assert err.status_name == "fmi2Error"
    assert str(CosimError("plain")) == "plain"


def test_loops_named_from_first_component():
    ft = {"a": {"y": ["u"]}, "b": {"y": ["u"]}, "c": {"y": []}}
    loops = find_algebraic_loops(ft, [("a.y", "b.u"), ("b.y", "a.u"), ("c.y", "a.u")], ["a", "b", "c"])
    assert [str(lp) for lp in loops] == ["a.y -> b.u -> b.y -> a.u -> a.y"]
    assert loops[0].components == ("a", "b")


def test_no_loop_without_feedthrough():
    ft = {"a": {"y": []}, "b": {"y": ["u"]}}
    assert find_algebraic_loops(ft, [("a.y", "b.u"), ("b.y", "a.u")], ["a", "b"]) == []


def test_self_loop():
    loops = find_algebraic_loops({"a": {"y": ["u"]}}, [("a.y", "a.u")], ["a"])
    assert [str(lp) for lp in loops] == ["a.y -> a.u -> a.y"]


def test_cycle_check_agrees_with_the_strongly_connected_components():
    """has_cycle lets a loop-free system skip scipy: it must see every cycle the SCCs see."""
    from cosim.graph import has_cycle, strongly_connected

    rng = np.random.default_rng(4)
    cyclic = 0
    for _ in range(300):
        n = int(rng.integers(1, 8))
        graph = {f"n{i}": [f"n{j}" for j in range(n) if rng.random() < 0.2] for i in range(n)}
        by_scc = any(len(scc) > 1 or scc[0] in graph[scc[0]] for scc in strongly_connected(graph))
        assert has_cycle(graph) == by_scc, graph
        cyclic += by_scc
    assert 30 < cyclic < 270  # both kinds were tried
