"""The compiled step kernel (cosim.kernel) against the Python loop of the master.

Every comparison is exact: the kernel makes the same FMI calls in the same order
with the same float operations, so a frame from one path must equal the other's
bit for bit. Three tiers: FMI-level fakes (ctypes callbacks with scripted
statuses, through the real ``Slave`` status checks), the built test FMUs, and
our three FMUs on the paper scenario.
"""
from __future__ import annotations

import ctypes
import dataclasses
import logging
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import kernel as K
from cosim.algorithm import ComponentWiring, FixedStepAlgorithm
from cosim.errors import FMUError
from cosim.execution import Execution, Interrupted
from cosim.observers import CSVObserver
from cosim.slave import CFunctions, Slave
from cosim.spec import Event, Experiment, VariableRef
from cosim.system import resolve_system
from fmu_sources.helpers import comp, conn, get_fmus, resolver_for, scenario

ROOT = Path(__file__).resolve().parents[1]

needs_kernel = pytest.mark.skipif(K.library() is None, reason="no C compiler for the step kernel")
pytestmark = needs_kernel


# ----------------------------------------------------------------------------- FMI-level fakes

DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
REAL_IO = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                           ctypes.POINTER(ctypes.c_double))


class CallbackSlave(Slave):
    """A :class:`Slave` whose three hot FMI functions are ctypes callbacks into a toy model.

    State ``x``; ``doStep``: ``x = x * 0.5 + u0 * h + t``; outputs ``(x, x * u0 + 0.1)``.
    ``statuses`` maps ``(function, call number)`` to the status to return; ``calls``
    logs every call, so both master paths can be compared call by call.
    """

    def __init__(self, name: str, calls: list, statuses: dict | None = None) -> None:
        super().__init__("none.fmu", name, description=object(), logging_on=False)
        self.x, self.u = 1.0, [0.0, 0.0]
        self.calls, self.statuses = calls, statuses or {}
        self.count = {"setReal": 0, "doStep": 0, "getReal": 0}
        self.fmu = object()  # "open"
        self.phase = "running"
        self._component = id(self)
        self._do_step = DO_STEP(self._step)
        self._get_real = REAL_IO(self._get)
        self._set_real = REAL_IO(self._set)

    def _status(self, function: str) -> int:
        self.count[function] += 1
        return self.statuses.get((function, self.count[function]), 0)

    def _step(self, c, t, h, no_prior):
        self.calls.append((self.name, "doStep", t, h))
        self.x = self.x * 0.5 + self.u[0] * h + t
        return self._status("doStep")

    def _get(self, c, vr, n, values):
        out = (self.x, self.x * self.u[0] + 0.1)
        for k in range(n):
            values[k] = out[vr[k]]
        self.calls.append((self.name, "getReal", tuple(values[k] for k in range(n))))
        return self._status("getReal")

    def _set(self, c, vr, n, values):
        for k in range(n):
            self.u[vr[k]] = values[k]
        self.calls.append((self.name, "setReal", tuple(values[k] for k in range(n))))
        return self._status("setReal")

    def enter_initialization_mode(self) -> None:
        pass

    def exit_initialization_mode(self) -> None:
        pass

    def close(self) -> None:
        pass


def _fake_wiring():
    return [
        ComponentWiring("a", outputs=("x", "y"), output_refs=(0, 1)),
        ComponentWiring("b", outputs=("x", "y"), output_refs=(0, 1), inputs=("u0", "u1"), input_refs=(0, 1),
                        sources=(("a", "x"), ("a", "y")), factor=(1.5, 1.0), offset=(0.25, 0.0)),
        ComponentWiring("c", outputs=("x",), output_refs=(0,), inputs=("u0",), input_refs=(0,),
                        sources=(("b", "y"),), factor=(1.0,), offset=(0.0,)),
    ]


def _fake_run(kernel: bool, algorithm: str = "gauss-seidel", statuses=None, steps: int = 40, dec: int = 1):
    """Run the fakes with the Python loop or the kernel; (calls, rows, error)."""
    calls: list = []
    sims = {w.name: CallbackSlave(w.name, calls, (statuses or {}).get(w.name)) for w in _fake_wiring()}
    exp = Experiment(start=0.5, stop=0.5 + steps * 0.1, step=0.1, algorithm=algorithm)
    alg = FixedStepAlgorithm(_fake_wiring(), sims, exp, steps)
    alg.initialize()
    record = np.array([alg.output_index("c", "x"), alg.output_index("b", "y"), alg.input_index("b", "u0")])
    rows: list = []
    error = None
    try:
        if kernel:
            k = alg.step_kernel(record, dec, block=7)

            def emit(idx, values):
                rows.extend((int(m), *v) for m, v in zip(idx, values.tolist()))

            n = 0
            while n < steps:
                n = alg.step_block(k, n, min(steps, n + 7), emit)
        else:
            for n in range(steps):
                alg.step(n)
                if (n + 1) % dec == 0:
                    rows.append((n + 1, *alg.space[record].tolist()))
    except FMUError as exc:
        error = exc
    return calls, rows, error, sims


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("dec", [1, 3])
def test_fakes_same_calls_same_values(algorithm, dec):
    py = _fake_run(False, algorithm, dec=dec)
    ck = _fake_run(True, algorithm, dec=dec)
    assert ck[0] == py[0]  # every call, its arguments and the values it moved
    assert ck[1] == py[1] and len(ck[1]) == 40 // dec
    assert [s.time for s in ck[3].values()] == [s.time for s in py[3].values()]


def test_fakes_program_order():
    calls = _fake_run(True, "gauss-seidel", steps=1)[0]
    assert [(c[0], c[1]) for c in calls[-8:]] == [
        ("a", "doStep"), ("a", "getReal"), ("b", "setReal"), ("b", "doStep"), ("b", "getReal"),
        ("c", "setReal"), ("c", "doStep"), ("c", "getReal")]
    calls = _fake_run(True, "jacobi", steps=1)[0]
    assert [c[1] for c in calls[-8:]] == ["setReal"] * 2 + ["doStep"] * 3 + ["getReal"] * 3


def test_warnings_are_logged_and_the_run_goes_on(caplog):
    statuses = {"b": {("doStep", 5): 1, ("getReal", 9): 1}, "c": {("setReal", 3): 1}}
    runs, logs = {}, {}
    for use in (False, True):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
            runs[use] = _fake_run(use, statuses=statuses)
        logs[use] = [(r.name, r.getMessage()) for r in caplog.records if r.name.startswith("cosim.fmu")]
    assert runs[True][2] is None and runs[True][0] == runs[False][0] and runs[True][1] == runs[False][1]
    # getReal also runs during initialization: its 9th call comes before the 5th doStep
    assert logs[True] == logs[False] == [("cosim.fmu.c", "fmi2SetReal returned fmi2Warning"),
                                         ("cosim.fmu.b", "fmi2GetReal returned fmi2Warning"),
                                         ("cosim.fmu.b", "fmi2DoStep returned fmi2Warning")]


@pytest.mark.parametrize("function, status", [("doStep", 2), ("getReal", 3), ("setReal", 4)])
def test_failure_raises_like_the_python_path_and_keeps_rows(function, status):
    statuses = {"b": {(function, 12): status}}
    py = _fake_run(False, statuses=statuses)
    ck = _fake_run(True, statuses=statuses)
    assert py[2] is not None and ck[2] is not None
    assert str(ck[2]) == str(py[2])
    assert (ck[2].instance, ck[2].function, ck[2].status, ck[2].time) == \
        (py[2].instance, py[2].function, py[2].status, py[2].time) == ("b", function, status, py[2].time)
    assert ck[0] == py[0]  # no call after the failing one
    assert ck[1] == py[1] and 0 < len(ck[1]) < 40  # the rows of the completed steps
    assert ck[3]["b"].phase == py[3]["b"].phase


def test_stop_flag_ends_the_block_after_the_step_in_progress():
    calls: list = []
    sims = {w.name: CallbackSlave(w.name, calls) for w in _fake_wiring()}
    alg = FixedStepAlgorithm(_fake_wiring(), sims, Experiment(stop=1.0, step=0.1), 10)
    alg.initialize()
    flag = ctypes.c_int32(1)
    kernel = alg.step_kernel(np.array([0]), 1, stop_flag=flag)
    rows = []
    assert alg.step_block(kernel, 0, 10, lambda idx, v: rows.extend(idx.tolist())) == 1
    assert rows == [1]
    flag.value = 0
    assert alg.step_block(kernel, 1, 10, lambda idx, v: rows.extend(idx.tolist())) == 10
    assert rows == list(range(1, 11))


def test_block_longer_than_the_buffer_is_cut():
    sims = {w.name: CallbackSlave(w.name, []) for w in _fake_wiring()}
    alg = FixedStepAlgorithm(_fake_wiring(), sims, Experiment(stop=2.0, step=0.1), 20)
    alg.initialize()
    kernel = alg.step_kernel(np.array([0]), 1, block=4)
    assert alg.step_block(kernel, 0, 20, lambda idx, v: None) == 4


def test_multi_rate_and_loops_are_not_for_the_kernel():
    sims = {w.name: CallbackSlave(w.name, []) for w in _fake_wiring()}
    wiring = _fake_wiring()
    wiring[0] = dataclasses.replace(wiring[0], multiple=2)
    alg = FixedStepAlgorithm(wiring, sims, Experiment(stop=1.0, step=0.1), 10)
    with pytest.raises(K.KernelUnavailable, match="multi-rate"):
        alg.step_kernel(np.array([0]), 1)


def test_c_functions_of_a_slave():
    sim = CallbackSlave("a", [])
    f = sim.c_functions()
    assert isinstance(f, CFunctions) and f.slave is sim and not f.python
    assert f.do_step == ctypes.cast(sim._do_step, ctypes.c_void_p).value
    sim.phase = "error"
    assert sim.c_functions() is None


# ----------------------------------------------------------------------------- the test FMUs


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """The test FMUs, built once: every test using them is marked slow (conftest's rule for building fixtures)."""
    return get_fmus(tmp_path_factory.mktemp("kernel_fmus"))


def _both(sc, fmus, observers=lambda: (), **kw):
    """Frames (and executions) of the Python loop and the kernel."""
    out = {}
    for use in (False, True):
        ex = Execution(resolve_system(sc, resolver_for(fmus)), list(observers()), kernel=use, **kw)
        with ex:
            out[use] = (ex.run(), ex)
        assert ex.kernel_used is use, ex.kernel_reason
    return out[False], out[True]


def _chain(**kw):
    return scenario(
        [comp("r", "Ramp", slope=0.7), comp("g", "Gain", k=2.0), comp("l", "Lag")],
        [conn("r.y", "g.u", 1.5, 0.25), conn("g.y", "l.u")],
        outputs=kw.pop("outputs", ["r.y", "g.y", "l.x", "g.u"]), **{"stop": 1.3, "step": 1e-3, **kw})


@pytest.mark.slow  # fmus builds the test FMUs
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_test_fmus_bit_identical(fmus, algorithm):
    (py, _), (ck, _) = _both(_chain(algorithm=algorithm), fmus)
    pd.testing.assert_frame_equal(py, ck, check_exact=True)
    assert len(ck) == 1301


@pytest.mark.slow  # fmus builds the test FMUs
def test_decimation_and_csv(fmus, tmp_path):
    paths = iter([tmp_path / "py.csv", tmp_path / "ck.csv", tmp_path / "py.parquet", tmp_path / "ck.parquet"])
    (py, _), (ck, _) = _both(_chain(interval=0.007), fmus,
                             observers=lambda: [CSVObserver(next(paths), decimation=3)])
    pd.testing.assert_frame_equal(py, ck, check_exact=True)
    assert len(ck) == 1300 // 7 + 1
    assert (tmp_path / "py.csv").read_text() == (tmp_path / "ck.csv").read_text()


@pytest.mark.slow  # fmus builds the test FMUs
def test_events_on_connections_and_parameters(fmus):
    events = [Event(0.25, VariableRef("g", "u"), "bias", 0.5), Event(0.5, VariableRef("g", "k"), "set", -1.0),
              Event(0.5, VariableRef("l", "u"), "set", 3.0), Event(0.9, VariableRef("g", "u"), "set", 0.125)]
    (py, _), (ck, _) = _both(_chain(events=events), fmus)
    pd.testing.assert_frame_equal(py, ck, check_exact=True)
    assert ck["g.u"].iloc[-1] == 0.125


@pytest.mark.slow  # fmus builds the test FMUs
def test_progress_calls_are_the_same(fmus):
    calls = {False: [], True: []}
    for use in (False, True):
        with Execution(resolve_system(_chain(stop=2.0), resolver_for(fmus)), kernel=use) as ex:
            ex.run(progress=lambda s, n, use=use: calls[use].append((s, n)))
    assert calls[True] == calls[False] and calls[True][-1] == (2000, 2000)


class RowObserver:
    """A third-party observer without ``record_block``."""

    def __init__(self):
        self.rows = []

    def start(self, columns, n_points):
        self.columns = list(columns)

    def record(self, step_index, time, values):
        assert not values.flags.writeable
        self.rows.append((step_index, time, *values.tolist()))

    def finish(self):
        pass


@pytest.mark.slow  # fmus builds the test FMUs
def test_observer_without_record_block_gets_every_row(fmus):
    observers = [RowObserver(), RowObserver()]
    (py, ex_py), (ck, ex_ck) = _both(_chain(interval=0.002), fmus, observers=lambda: [observers.pop(0)])
    a, b = ex_py.observers[-1].rows, ex_ck.observers[-1].rows
    assert a == b and len(b) == 651 and isinstance(b[1][0], int) and isinstance(b[1][1], float)


@pytest.mark.slow  # fmus builds the test FMUs
def test_failing_fmu_keeps_rows_and_names_the_call(fmus, tmp_path):
    sc = scenario(
        [comp("r", "Ramp"), comp("f", "FailAfter", t_fail=0.5), comp("g", "Gain", k=2.0)],
        [conn("r.y", "f.u"), conn("f.y", "g.u")], outputs=["r.y", "f.y", "g.y"], stop=1.0, step=0.01)
    errors, frames, disk = {}, {}, {}
    for use in (False, True):
        path = tmp_path / f"{use}.csv"
        ex = Execution(resolve_system(sc, resolver_for(fmus)), [CSVObserver(path)], kernel=use)
        with pytest.raises(FMUError) as info:
            with ex:
                ex.run()
        assert ex.kernel_used is use
        errors[use], frames[use], disk[use] = info.value, ex.results(), path.read_text()
    err = errors[True]
    assert (err.instance, err.function, err.status) == ("f", "doStep", 2)
    assert str(err) == str(errors[False]) and err.time == errors[False].time
    assert str(err).startswith("f.doStep at t=0.51 s returned fmi2Discard: deliberate failure")
    pd.testing.assert_frame_equal(frames[True], frames[False], check_exact=True)
    pd.testing.assert_frame_equal(err.results, frames[True])
    assert len(frames[True]) == 52 and disk[True] == disk[False]


@pytest.mark.slow  # fmus builds the test FMUs
def test_recorded_variables_outside_the_space(fmus):
    """Integer and Boolean outputs, Real parameters: read by the kernel on recording steps only."""
    sc = _chain(outputs=["r.y", "r.steps", "g.k", "f.raise_error", "l.x", "f.t_fail"], interval=0.003)
    sc.components.append(comp("f", "FailAfter", t_fail=100.0))
    sc.connections.append(conn("l.x", "f.u"))
    (py, _), (ck, ex) = _both(sc, fmus)
    pd.testing.assert_frame_equal(py, ck, check_exact=True)
    assert ck["r.steps"].iloc[-1] == 1299 and ck["f.t_fail"].iloc[-1] == 100.0
    assert [r.type for r in ex._kernel.reads] == ["Integer", "Real", "Real", "Boolean"]  # as the Python calls


def test_a_failing_read_keeps_the_rows_before():
    calls: list = []
    sims = {w.name: CallbackSlave(w.name, calls, {"b": {("getReal", 30): 3}}.get(w.name)) for w in _fake_wiring()}
    alg = FixedStepAlgorithm(_fake_wiring(), sims, Experiment(stop=4.0, step=0.1), 40)
    alg.initialize()
    read = K.KernelRead("b", "Real", [1], sims["b"].c_functions())
    kernel = alg.step_kernel(np.array([0, -1]), 2, reads=[read])
    rows = []
    with pytest.raises(FMUError) as info:
        alg.step_block(kernel, 0, 40, lambda idx, v: rows.extend(zip(idx.tolist(), v.tolist())))
    # b's getReal: 3 calls in initialization, then per step one fetch, plus the read on even steps
    assert (info.value.instance, info.value.function, info.value.status) == ("b", "getReal", 3)
    assert [m for m, _ in rows] == list(range(2, 2 * len(rows) + 1, 2)) and rows
    read_values = [c[2][0] for c in calls if c[:2] == ("b", "getReal") and len(c[2]) == 1]
    assert [v[1] for _, v in rows] == read_values[:len(rows)] and len(read_values) == len(rows) + 1


@pytest.mark.slow  # fmus builds the test FMUs
def test_environment_switch(fmus, monkeypatch):
    monkeypatch.setenv(K.ENV_SWITCH, "0")
    with Execution(resolve_system(_chain(stop=0.1), resolver_for(fmus))) as ex:
        ex.run()
    assert not ex.kernel_used and K.ENV_SWITCH in ex.kernel_reason


@pytest.mark.slow  # fmus builds the test FMUs
def test_no_compiler_falls_back_with_one_log_line(fmus, monkeypatch, tmp_path, caplog):
    monkeypatch.setenv(K.ENV_CACHE, str(tmp_path / "cache"))  # nothing compiled there yet
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr(K, "_which", lambda name: None)
    monkeypatch.setattr(K, "_fallback_dir", lambda: tmp_path / "tmp")
    K.reset_library()
    try:
        with caplog.at_level(logging.INFO, logger="cosim.kernel"):
            frames = [Execution(resolve_system(_chain(stop=0.1), resolver_for(fmus))) for _ in range(2)]
            for ex in frames:
                with ex:
                    ex.run()
        assert not any(ex.kernel_used for ex in frames)
        assert "could not be compiled" in frames[0].kernel_reason
        lines = [r.getMessage() for r in caplog.records if r.name == "cosim.kernel"]
        assert len(lines) == 1 and "no C compiler" in lines[0]
    finally:
        K.reset_library()


def test_compile_failure_falls_back(monkeypatch, tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("this is not C\n")
    monkeypatch.setenv(K.ENV_CACHE, str(tmp_path / "cache"))
    monkeypatch.setattr(K, "SOURCE", bad)
    K.reset_library()
    try:
        assert K.library() is None
        with pytest.raises(K.KernelUnavailable, match="failed"):
            K.build()
    finally:
        K.reset_library()


def test_cached_library_is_reused(monkeypatch, tmp_path):
    monkeypatch.setenv(K.ENV_CACHE, str(tmp_path))
    first = K.build()
    stamp = first.stat().st_mtime_ns
    assert K.build() == first and first.stat().st_mtime_ns == stamp
    assert first.parent == tmp_path and not list(tmp_path.glob(".*.tmp"))


@pytest.mark.slow  # fmus builds the test FMUs
def test_sigint_during_a_block_stops_after_that_step(fmus, monkeypatch):
    sc = _chain(stop=200.0, outputs=["r.y", "l.x"])
    blocks = []
    run = K.StepKernel.run

    def spy(self, n0, n1, emit):
        blocks.append((n1, run(self, n0, n1, emit)))
        return blocks[-1][1]

    monkeypatch.setattr(K.StepKernel, "run", spy)

    killers = []

    def progress(step, total):
        if step == 0:  # from another process, as a terminal's Ctrl-C (a thread here would need the GIL)
            killers.append(subprocess.Popen(["sh", "-c", f"sleep 0.3; kill -INT {os.getpid()}"]))

    with Execution(resolve_system(sc, resolver_for(fmus))) as ex:
        with pytest.raises(Interrupted) as info:
            ex.run(progress=progress)
    killers[0].wait(10)
    assert ex.kernel_used
    rows = info.value.results
    m = len(rows) - 1
    assert 0 < m < 200_000 and info.value.time == pytest.approx(m * 1e-3)
    # only the last block may end early: where the handler, run inside an FMU's Python code,
    # set the kernel's flag (unless the signal came between two blocks)
    assert blocks[-1][1] == m and all(r == a for a, r in blocks[:-1])
    np.testing.assert_allclose(rows["r.y"], 0.7 * rows["time"], rtol=1e-12)


@pytest.mark.slow  # fmus builds the test FMUs
def test_timings(fmus):
    with Execution(resolve_system(_chain(stop=0.2), resolver_for(fmus)), timings=True) as ex:
        ex.run()
    t = ex.timings()
    assert set(t) == {"r", "g", "l"} and all(v["steps"] == 200 for v in t.values())
    assert all(v["doStep"] > 0 for v in t.values()) and t["r"]["setReal"] == 0.0
    with Execution(resolve_system(_chain(stop=0.2), resolver_for(fmus))) as ex:
        ex.run()
    assert ex.timings() == {}


@pytest.mark.slow  # fmus builds the test FMUs
def test_other_threads_run_during_a_long_block(fmus):
    """With the GIL held (Python FMUs), the FMUs' own Python code still lets other threads run."""
    import time

    ticks, done = [], threading.Event()

    def tick():
        while not done.is_set():
            time.sleep(0.001)
            ticks.append(time.perf_counter())

    n = 20_000
    with Execution(resolve_system(_chain(stop=n * 1e-3), resolver_for(fmus))) as ex:
        ex.initialize()
        kernel = ex.algorithm.step_kernel(np.array([0]), n, block=n)  # one block of about 0.25 s
        assert kernel.holds_gil
        thread = threading.Thread(target=tick)
        thread.start()
        try:
            time.sleep(0.01)
            t0 = time.perf_counter()
            assert ex.algorithm.step_block(kernel, 0, n, lambda idx, v: None) == n
            t1 = time.perf_counter()
        finally:
            done.set()
            thread.join()
    during = [t for t in ticks if t0 < t < t1]
    # a thread starved for the whole block would tick once; this one ticks every few ms
    assert len(during) >= min(10, (t1 - t0) / 0.02), (len(during), t1 - t0)


# ----------------------------------------------------------------------------- our FMUs


@pytest.fixture(scope="module")
def paper_resolver(fmu_paths):
    from cosim.scenario import default_fmu_resolver

    def resolve(spec, scenario_dir):
        if spec.startswith("builtin:"):
            return fmu_paths[spec.split(":", 1)[1]]
        return default_fmu_resolver(spec, scenario_dir)

    return resolve


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_paper_scenario_bit_identical(paper_resolver, algorithm):
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "paper_timevarying.toml")
    sc.experiment = dataclasses.replace(sc.experiment, stop=0.3, algorithm=algorithm)
    sc.events = [Event(0.1, VariableRef("aero", "C_hx"), "set", 2.4)]
    frames = []
    for use in (False, True):
        with Execution(resolve_system(sc, paper_resolver), kernel=use) as ex:
            frames.append(ex.run())
        assert ex.kernel_used is use
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)
    assert len(frames[1]) == 301


def test_c_fmu_releases_the_gil(cfd_fmu, paper_resolver):
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "external_aero.toml")
    sc.experiment = dataclasses.replace(sc.experiment, stop=0.2)
    frames = []
    for use in (False, True):
        with Execution(resolve_system(sc, paper_resolver), kernel=use) as ex:
            frames.append(ex.run())
    assert ex.kernel_used and not ex._kernel.holds_gil
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)
