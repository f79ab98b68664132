"""The master hosts FMI 3.0 co-simulation FMUs: our C test FMU ``tests/c_fmu/fmi3_ports.c``
(Float64, Float32, Int32, UInt8, UInt16, Int64, Boolean, Float64 arrays), alone and mixed with
the FMI 2.0 ``TypedPorts``.

Fast tests read the modelDescription only; the slow ones build the FMUs and compare the master
(Python loop and compiled kernel, bit for bit) with ``fmpy.simulate_fmu`` and a plain FMPy loop.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import fmi3
from cosim import kernel as K
from cosim.description import describe
from cosim.execution import Execution
from cosim.scenario import ScenarioError, load_scenario
from cosim.system import resolve_system

HERE = Path(__file__).resolve().parent
XML3 = HERE / "c_fmu" / "fmi3_ports.xml"
STARTS = {"u": 0.5, "k": 3, "b": True, "m": 7, "gain": 1.5}
SCALARS = ["y", "n", "count", "q", "tol", "x", "gain"]  # the kernel moves these (Float64, Int32, Boolean)
OTHERS = ["m2", "f", "z[1]", "z[2]", "z[3]"]  # UInt16, Float32, array elements: the Python loop


def toml_value(value) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else repr(value)


def single(fmu: Path, outputs=SCALARS, parameters=STARTS, extra: str = "") -> str:
    params = ", ".join(f'"{k}" = {toml_value(v)}' for k, v in parameters.items())
    outs = ", ".join(f'"f3.{o}"' for o in outputs)
    return f"""\
name = "fmi3"

[experiment]
stop = 1.0
step = 0.1

[[components]]
name = "f3"
fmu = "{fmu}"
parameters = {{ {params} }}
{extra}

[outputs]
variables = [{outs}]
"""


def resolve(tmp_path: Path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return resolve_system(load_scenario(path))


@pytest.fixture
def md_fmu(tmp_path) -> Path:
    """Fmi3Ports' modelDescription alone: enough to describe and validate."""
    path = tmp_path / "Fmi3Ports.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.write(XML3, "modelDescription.xml")
        zf.writestr("binaries/x86_64-linux/Fmi3Ports.so", b"")  # never loaded: validate checks it is there
    return path


# ----------------------------------------------------------------------------- descriptions, validation


def test_fmi3_types_map_onto_the_masters_kinds(md_fmu):
    v = describe(md_fmu).variables
    assert describe(md_fmu).fmi_version == "3.0"
    kinds = {name: (v[name].type, v[name].fmi_type) for name in ("y", "k", "b", "m", "m2", "f", "big")}
    assert kinds == {"y": ("Real", "Float64"), "k": ("Integer", "Int32"), "b": ("Boolean", "Boolean"),
                     "m": ("Integer", "UInt8"), "m2": ("Integer", "UInt16"), "f": ("Real", "Float32"),
                     "big": ("Int64", "Int64")}
    assert (v["m"].min, v["m"].max) == (0.0, 255.0) and v["k"].min is None
    assert v["u"].unit == "m/s" and (v["gain"].min, v["gain"].max) == (-10.0, 10.0)


def test_arrays_are_elements_with_structured_names_and_virtual_references(md_fmu):
    v = describe(md_fmu).variables
    assert "w" not in v and [n for n in v if n.startswith("w")] == ["w[1]", "w[2]", "w[3]"]
    assert [v[f"w[{j}]"].start for j in (1, 2, 3)] == ["1", "2", "3"]
    assert [fmi3.split_ref(v[f"z[{j}]"].value_reference) for j in (1, 2, 3)] == [(11, 0), (11, 1), (11, 2)]
    assert v["z[2]"].element == (1, 3) and fmi3.split_ref(v["y"].value_reference) == (2, None)
    assert v["z[3]"].dependencies == ("w[1]", "w[2]", "w[3]") and v["y"].dependencies == ("u",)
    assert fmi3.element_names("A", (2, 2)) == ["A[1,1]", "A[1,2]", "A[2,1]", "A[2,2]"]


def test_a_scenario_validates_against_an_fmi3_description(tmp_path, md_fmu):
    system = resolve(tmp_path, single(md_fmu, outputs=SCALARS + OTHERS))
    assert [c.variable for c in system.columns] == SCALARS + OTHERS
    with pytest.raises(ScenarioError, match=r"gain.*10"):
        resolve(tmp_path, single(md_fmu, parameters={"gain": 20.0}))
    with pytest.raises(ScenarioError, match=r"m.*255"):
        resolve(tmp_path, single(md_fmu, parameters={"m": 300}))


def test_units_of_fmi3_variables_are_checked_on_connections(tmp_path, md_fmu):
    text = single(md_fmu).replace('[outputs]', f'[[components]]\nname = "g"\nfmu = "{md_fmu}"\n\n[outputs]')
    text = text.replace('[experiment]', 'connections = [ { from = "f3.y", to = "g.u" } ]\n\n[experiment]')
    with pytest.raises(ScenarioError, match=r"unit mismatch: f3.y is \[m\], g.u is \[m/s\]"):
        resolve(tmp_path, text)


def test_int64_is_settable_but_never_recorded(tmp_path, md_fmu):
    system = resolve(tmp_path, single(md_fmu, parameters={"big": 2**40}))
    assert dict(system.component("f3").parameters)["big"] == 2**40
    with pytest.raises(ScenarioError) as info:
        resolve(tmp_path, single(md_fmu, outputs=["big_out"]))
    assert "\n" not in str(info.value) and "Int64" in str(info.value)
    default = resolve(tmp_path, single(md_fmu, outputs=[]).replace('variables = []', ''))
    assert "big_out" not in [c.variable for c in default.columns] and "z[2]" in [c.variable for c in default.columns]


def test_inspect_shows_fmi3_types_and_elements(md_fmu):
    from elevator_cosim.cli import inspect_lines

    text = "\n".join(inspect_lines(md_fmu))
    assert "FMI 3.0, co-simulation" in text
    assert any(line.split()[:4] == ["z[2]", "output", "continuous", "Float64"] for line in inspect_lines(md_fmu))
    assert any(line.split()[:4] == ["m", "input", "discrete", "UInt8"] for line in inspect_lines(md_fmu))


# ----------------------------------------------------------------------------- runs (built FMUs)


@pytest.fixture(scope="module")
def fmus(c_fmu_builder, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fmi3")
    return {m: c_fmu_builder.build_c_fmu(out, model=m) for m in ("Fmi3Ports", "TypedPorts")}


def run(system, kernel: bool):
    with Execution(system, kernel=kernel, logging_on=False) as ex:
        frame = ex.run()
    return frame, ex


def run_both(system, expect_kernel: bool = True) -> tuple[pd.DataFrame, Execution]:
    """The Python loop's frame, after checking the kernel (or its fallback) gives the same bits."""
    python, _ = run(system, kernel=False)
    compiled, ex = run(system, kernel=True)
    if K.library() is not None and expect_kernel:
        assert ex.kernel_used, ex.kernel_reason
    pd.testing.assert_frame_equal(compiled, python, check_exact=True)
    return python, ex


def fmpy_reference(fmu: Path, outputs: list[str]) -> pd.DataFrame:
    from fmpy import simulate_fmu

    names = sorted({o.partition("[")[0] for o in outputs})
    result = simulate_fmu(str(fmu), stop_time=1.0, output_interval=0.1, start_values=dict(STARTS), output=names)
    columns = {}
    for o in outputs:
        name, _, index = o.partition("[")
        columns[f"f3.{o}"] = result[name][:, int(index[:-1]) - 1] if index else result[name]
    return pd.DataFrame({"time": result["time"], **{k: np.asarray(v, dtype=float) for k, v in columns.items()}})


def assert_equals_simulate_fmu(ours: pd.DataFrame, reference: pd.DataFrame) -> None:
    """Bit for bit, but the state ``x``, which integrates h: ``simulate_fmu`` steps by
    ``t_next - t`` (0.1 give or take an ulp), the master by exactly 0.1 (its integer grid)."""
    assert np.allclose(ours["f3.x"], reference["f3.x"], rtol=1e-15, atol=1e-16)
    assert ours["f3.x"].iloc[-1] > 0.0
    pd.testing.assert_frame_equal(ours.drop(columns="f3.x"), reference.drop(columns="f3.x"), check_exact=True)


def test_fmi3_fmu_in_a_scenario_equals_simulate_fmu_through_the_kernel(tmp_path, fmus):
    system = resolve(tmp_path, single(fmus["Fmi3Ports"]))
    ours, ex = run_both(system)
    assert_equals_simulate_fmu(ours, fmpy_reference(fmus["Fmi3Ports"], SCALARS))
    assert ours["f3.count"].iloc[-1] == 10 and set(ours["f3.q"]) == {0.0, 1.0}


@pytest.mark.slow
def test_an_isolated_fmi3_component_gives_the_in_process_bits(tmp_path, fmus):
    same, _ = run(resolve(tmp_path, single(fmus["Fmi3Ports"])), kernel=False)
    separate, ex = run(resolve(tmp_path, single(fmus["Fmi3Ports"], extra='process = "separate"')), kernel=True)
    assert not ex.kernel_used and "separate process" in ex.kernel_reason
    pd.testing.assert_frame_equal(separate, same, check_exact=True)


def test_arrays_and_other_types_equal_simulate_fmu_and_name_why_no_kernel(tmp_path, fmus):
    system = resolve(tmp_path, single(fmus["Fmi3Ports"], outputs=SCALARS + OTHERS))
    ours, ex = run_both(system, expect_kernel=False)
    assert_equals_simulate_fmu(ours, fmpy_reference(fmus["Fmi3Ports"], SCALARS + OTHERS))
    if K.library() is not None:
        assert not ex.kernel_used
        assert ex.kernel_reason in ("f3.m2 is an FMI 3.0 UInt16; the kernel moves Float64, Int32, Boolean only",
                                    "f3.f is an FMI 3.0 Float32; the kernel moves Float64, Int32, Boolean only",
                                    "f3.z[1] is an element of an FMI 3.0 array; the kernel moves scalar variables only")


def test_terminate_simulation_ends_the_run_after_that_step_as_simulate_fmu(tmp_path, fmus):
    from fmpy import simulate_fmu

    starts = {**STARTS, "terminate_at": 0.45}
    system = resolve(tmp_path, single(fmus["Fmi3Ports"], parameters=starts))
    ours, ex = run_both(system)
    assert ex.terminated_early and ours["time"].iloc[-1] == pytest.approx(0.5)
    reference = simulate_fmu(str(fmus["Fmi3Ports"]), stop_time=1.0, output_interval=0.1, start_values=starts,
                             output=["count"])
    assert np.array_equal(ours["f3.count"].to_numpy(), reference["count"].astype(float))


MIXED_CONNECTIONS = [("p.X[1]", "f3.u"), ("p.y_int", "f3.k"), ("p.y_bool", "f3.b"),
                     ("f3.y", "c.a.b[1].c"), ("f3.n", "c.u_int"), ("f3.q", "c.u_bool")]
MIXED_COLUMNS = ["p.X[1]", "f3.y", "f3.n", "f3.q", "f3.count", "c.X[1]", "c.y_int", "c.y_bool"]


def mixed(fmus: dict[str, Path], connections=MIXED_CONNECTIONS, columns=MIXED_COLUMNS, events: str = "") -> str:
    conns = "".join(f'  {{ from = "{a}", to = "{b}" }},\n' for a, b in connections)
    outs = ", ".join(f'"{o}"' for o in columns)
    return f"""\
name = "mixed"
connections = [
{conns}]

[experiment]
stop = 1.0
step = 0.1

[[components]]
name = "p"
fmu = "{fmus['TypedPorts']}"
parameters = {{ u_int = 3, u_bool = true, "a.b[1].c" = 0.25 }}

[[components]]
name = "f3"
fmu = "{fmus['Fmi3Ports']}"
parameters = {{ gain = 0.5 }}

[[components]]
name = "c"
fmu = "{fmus['TypedPorts']}"

[outputs]
variables = [{outs}]
{events}
"""


class PlainLoop:
    """An independent reference: FMPy's FMU2Slave / FMU3Slave by hand, Gauss-Seidel p, f3, c."""

    def __init__(self, fmus: dict[str, Path], tmp: Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.md = {k: read_model_description(str(p)) for k, p in fmus.items()}
        self.vars = {k: {v.name: v for v in md.modelVariables} for k, md in self.md.items()}
        self.model = {"p": "TypedPorts", "f3": "Fmi3Ports", "c": "TypedPorts"}
        self.fmus = {}
        for name, model in self.model.items():
            folder = extract(str(fmus[model]), unzipdir=str(tmp / f"plain_{name}"))
            cls = FMU3Slave if model == "Fmi3Ports" else FMU2Slave
            md = self.md[model]
            f = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=model, instanceName=name)
            f.instantiate()
            if model == "TypedPorts":
                f.setupExperiment(tolerance=1e-5, startTime=0.0, stopTime=1.0)
            self.fmus[name] = f

    def _var(self, ref: str):
        comp, _, name = ref.partition(".")
        return comp, self.vars[self.model[comp]][name], self.fmus[comp]

    def get(self, ref: str) -> float:
        comp, v, f = self._var(ref)
        kind = {"Float64": "Real", "Int32": "Integer"}.get(v.type, v.type)
        getter = getattr(f, {"Real": "getFloat64" if comp == "f3" else "getReal",
                             "Integer": "getInt32" if comp == "f3" else "getInteger",
                             "Boolean": "getBoolean"}[kind])
        return float(getter([v.valueReference])[0])

    def set(self, ref: str, value) -> None:
        comp, v, f = self._var(ref)
        kind = {"Float64": "Real", "Int32": "Integer"}.get(v.type, v.type)
        if kind == "Real":
            (f.setFloat64 if comp == "f3" else f.setReal)([v.valueReference], [float(value)])
        elif kind == "Boolean":
            f.setBoolean([v.valueReference], [bool(value)])
        else:
            (f.setInt32 if comp == "f3" else f.setInteger)([v.valueReference], [int(value)])

    def run(self, starts: dict[str, object], connections, columns, n_steps=10, h=0.1) -> pd.DataFrame:
        for ref, value in starts.items():
            self.set(ref, value)

        def transfer(comp: str) -> None:
            for src, dst in connections:
                if dst.startswith(comp + "."):
                    self.set(dst, self.get(src))

        self.fmus["f3"].enterInitializationMode(startTime=0.0, stopTime=1.0)
        for name in ("p", "c"):
            self.fmus[name].enterInitializationMode()
        for comp in self.model:
            transfer(comp)
            self.fmus[comp].exitInitializationMode()
            for ref, value in starts.items():  # unconnected inputs again, as FMPy does after initialization
                c, v, _ = self._var(ref)
                if c == comp and v.causality == "input":
                    self.set(ref, value)
        rows = [[0.0] + [self.get(c) for c in columns]]
        for n in range(n_steps):
            for comp in self.model:
                transfer(comp)
                self.fmus[comp].doStep(currentCommunicationPoint=n * h, communicationStepSize=h)
            rows.append([(n + 1) * h] + [self.get(c) for c in columns])
        for f in self.fmus.values():
            f.terminate()
            f.freeInstance()
        return pd.DataFrame(rows, columns=["time", *columns])


def test_mixed_fmi2_fmi3_system_equals_a_plain_fmpy_loop_in_both_master_loops(tmp_path, fmus):
    system = resolve(tmp_path, mixed(fmus))
    ours, _ = run_both(system)
    starts = {"p.u_int": 3, "p.u_bool": True, "p.a.b[1].c": 0.25, "f3.gain": 0.5}
    reference = PlainLoop(fmus, tmp_path).run(starts, MIXED_CONNECTIONS, MIXED_COLUMNS)
    pd.testing.assert_frame_equal(ours.drop(columns="time"), reference.drop(columns="time"), check_exact=True)
    assert ours["c.y_int"].iloc[-1] != ours["c.y_int"].iloc[1]  # the integers travel through f3


def test_array_elements_connect_element_wise_with_events(tmp_path, fmus):
    connections = [("p.X[1]", "f3.w[2]"), ("f3.z[2]", "c.a.b[1].c")]
    events = """
[[events]]
time = 0.5
target = "f3.w[3]"
set = 10.0

[[events]]
time = 0.3
target = "f3.k"
bias = 4
"""
    columns = ["p.X[1]", "f3.z[1]", "f3.z[2]", "f3.z[3]", "f3.n", "c.X[1]"]
    system = resolve(tmp_path, mixed(fmus, connections=connections, columns=columns, events=events))
    ours, ex = run_both(system, expect_kernel=False)
    if K.library() is not None:
        assert ex.kernel_reason == "f3.w[2] is an element of an FMI 3.0 array; the kernel moves scalar variables only"
    steps = np.arange(len(ours))
    # u = 0 keeps x = 0: z[j] = j w[j]; w[1] keeps its start, w[2] follows p, w[3] is set at t = 0.5
    assert (ours["f3.z[1]"] == 1.0).all()
    assert np.array_equal(ours["f3.z[2]"].to_numpy(), 2.0 * ours["p.X[1]"].to_numpy())
    assert np.array_equal(ours["f3.z[3]"].to_numpy(), np.where(steps >= 6, 30.0, 9.0))
    assert np.array_equal(ours["f3.n"].to_numpy(), steps + np.where(steps >= 4, 4, 0))  # n = k + count


def test_ssp_round_trip_with_an_fmi3_component(tmp_path, fmus):
    from cosim.ssp import export_ssp, import_ssp

    scenario = load_scenario(_write(tmp_path, mixed(fmus)))
    ssp = export_ssp(scenario, tmp_path / "mixed.ssp")
    with zipfile.ZipFile(ssp) as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
    assert 'name="n" kind="output"' in ssd and 'name="z[2]" kind="output"' in ssd
    again = import_ssp(ssp, tmp_path / "extracted")
    first, _ = run(resolve_system(scenario), kernel=True)
    second, _ = run(resolve_system(again), kernel=True)
    pd.testing.assert_frame_equal(first, second[first.columns], check_exact=True)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mixed.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_an_algebraic_loop_of_fmi3_fmus_iterates_with_their_fmu_state(tmp_path, fmus):
    fmu = fmus["Fmi3Ports"]
    text = f"""\
name = "loop"
connections = [ {{ from = "f3.y", to = "g.u", factor = 2.0 }}, {{ from = "g.y", to = "f3.u", factor = 2.0 }} ]

[experiment]
stop = 1.0
step = 0.1
fixed_point = true
max_iterations = 100

[[components]]
name = "f3"
fmu = "{fmu}"
parameters = {{ gain = 0.25, u = 1.0 }}

[[components]]
name = "g"
fmu = "{fmu}"
parameters = {{ gain = -0.25 }}

[outputs]
variables = ["f3.u", "f3.y", "g.u", "g.y", "f3.count"]
"""
    ours, ex = run_both(resolve(tmp_path, text), expect_kernel=False)
    assert ex.kernel_reason == "algebraic loops iterated at every step"
    # converged (the units differ: factor 2): both ends of each loop connection agree, and each
    # FMU stepped once per step (its state was restored between sweeps)
    assert np.allclose(ours["f3.u"], 2.0 * ours["g.y"], rtol=1e-8, atol=1e-12)
    assert np.allclose(ours["g.u"], 2.0 * ours["f3.y"], rtol=1e-8, atol=1e-12)
    assert np.array_equal(ours["f3.count"].to_numpy(), np.arange(len(ours)))


def test_a_pooled_fmi3_instance_is_reset_between_runs(tmp_path, fmus):
    from cosim.pool import SlavePool

    system = resolve(tmp_path, single(fmus["Fmi3Ports"], parameters={**STARTS, "terminate_at": 0.75}))
    frames = []
    with SlavePool() as pool:
        for _ in range(2):
            with Execution(system, simulator_factory=pool, logging_on=False) as ex:
                frames.append(ex.run())
            assert ex.terminated_early
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)
    assert frames[1]["f3.count"].iloc[-1] == 8


def test_an_fmi3_error_names_instance_function_and_the_fmus_message(fmus):
    from cosim.errors import FMUError
    from cosim.slave3 import Slave3

    with Slave3(fmus["Fmi3Ports"], "x") as slave:
        slave.set_values({"w[2]": 5.0, "k": 4, "b": True, "big": 2**40})
        assert slave.get_values(["w[1]", "w[2]", "w[3]", "n", "b", "big"]) == {
            "w[1]": 1.0, "w[2]": 5.0, "w[3]": 3.0, "n": 4, "b": True, "big": 2**40}
        with pytest.raises(ValueError, match=r"x.m \(UInt8\): 256 is outside \[0, 255\]"):
            slave.set_values({"m": 256})
        with pytest.raises(FMUError) as info:
            slave.set_values({"y": 1.0})
    assert (info.value.instance, info.value.function) == ("x", "setFloat64")
    assert "variable 2 cannot be set" in str(info.value)
