"""The FMI floor: cost per step of three trivial Python FMUs wired like the paper scenario.

Three pythonfmu slaves that do nothing but copy numbers, with the interfaces of
our FMUs: ``Src`` (8 outputs, like AeroLoad), ``Rail`` (input ``z``, 12
outputs ``e_1..e_12``), ``Dyn`` (17 inputs ``F_hx..M_rm``, ``e_1..e_12``, 10
outputs). The master (``cosim.execution.Execution``, Gauss–Seidel) moves the
paper scenario's 18 connections each step (z, 5 loads, 12 excitations) and
records 19 columns (time + the 18 connected sources; the same count as the
paper scenario's F_hx, v, z and the car outputs). Everything the master times
is FMI traffic: what remains when the physics costs nothing. The master runs
twice: with its compiled step kernel (``cosim.kernel``: the loop in C, one
ctypes call per block of steps) and with its Python loop (``kernel=False``).

Each FMU is built twice from the same script: with pythonfmu 0.7.0's own wrapper
binary ("stock") and with ours (``fmus.wrapper.install_wrapper``). Both variants
run in fresh subprocesses of this script (the stock wrapper may abort its host at
exit), one after the other, and the ratio is printed. Also a bare FMPy loop
(``setReal``/``doStep``/``getReal`` with lists) on the same FMUs, and the same
8 FMI calls per step made directly with preallocated ctypes arrays ("raw FMI
calls": the floor under any Python master).

Usage::

    python benchmarks/bench_fmi_floor.py            # 5000 steps of 1 ms
    python benchmarks/bench_fmi_floor.py --steps 20000 --repeat 3
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LOADS = ["F_hx", "F_hy", "M_pm", "M_ym", "M_rm"]
EXC = [f"e_{i}" for i in range(1, 13)]
DYN_OUT = ["a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z", "x_cf", "y_cf", "theta_x", "theta_y", "theta_z"]

_SLAVE = '''\
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for var in {inputs!r}:
            setattr(self, var, 0.0)
            self.register_variable(Real(var, causality=Fmi2Causality.input))
        for var in {outputs!r}:
            setattr(self, var, 0.0)
            self.register_variable(Real(var, causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        {body}
        return True
'''
SLAVES = {
    "Src": ([], ["v", "z", "a_z"] + LOADS, "self.z = current_time + step_size"),
    "Rail": (["z"], EXC, "self.e_1 = self.z"),
    "Dyn": (LOADS + EXC, DYN_OUT, "self.a_cx = self.e_1"),
}


def build(folder: Path) -> dict[str, dict[str, Path]]:
    """Build the three FMUs with both wrappers; ``{variant: {name: path}}``."""
    from pythonfmu.builder import FmuBuilder

    from fmus.wrapper import compile_wrapper, install_wrapper

    binary = compile_wrapper(folder / "wrapper.so")
    paths: dict[str, dict[str, Path]] = {"stock": {}, "ours": {}}
    for name, (inputs, outputs, body) in SLAVES.items():
        script = folder / "src" / f"{name}.py"
        script.parent.mkdir(parents=True, exist_ok=True)
        script.write_text(_SLAVE.format(name=name, inputs=inputs, outputs=outputs, body=body))
        for variant in paths:
            fmu = Path(FmuBuilder.build_FMU(script, dest=folder / variant))
            paths[variant][name] = install_wrapper(fmu, binary=binary) if variant == "ours" else fmu
    return paths


def scenario(steps: int):
    from cosim.spec import ComponentSpec, Connection, Experiment, OutputSpec, Scenario, VariableRef

    conns = [("src", "z", "rail", "z")] + [("src", v, "dyn", v) for v in LOADS] + [("rail", e, "dyn", e) for e in EXC]
    return Scenario(
        name="fmi_floor",
        components=[ComponentSpec("src", "floor:Src"), ComponentSpec("rail", "floor:Rail"),
                    ComponentSpec("dyn", "floor:Dyn")],
        connections=[Connection(VariableRef(a, b), VariableRef(c, d)) for a, b, c, d in conns],
        experiment=Experiment(start=0.0, stop=steps * 1e-3, step=1e-3),
        outputs=OutputSpec([VariableRef(a, b) for a, b, _, _ in conns], None),
        events=[],
    )


def time_master(paths: dict[str, Path], steps: int, kernel: bool = True) -> float:
    """Seconds of ``Execution.run`` (initialization and stepping), with or without the compiled kernel."""
    from cosim.execution import Execution
    from cosim.system import resolve_system

    def resolve(spec: str, scenario_dir):
        return paths[spec.split(":", 1)[1]]

    with Execution(resolve_system(scenario(steps), resolve), kernel=kernel) as ex:
        t0 = time.perf_counter()
        ex.run()
        elapsed = time.perf_counter() - t0
    if ex.kernel_used != kernel:
        sys.exit(f"the master did not use the kernel: {ex.kernel_reason}")
    return elapsed


def time_bare(paths: dict[str, Path], steps: int, raw: bool = False) -> float:
    """A hand-written Gauss–Seidel loop over the same 8 FMI calls per step.

    ``raw``: the C functions called directly with preallocated ctypes arrays (no
    FMPy list conversions): what remains is the FMI calls themselves.
    """
    import shutil

    import fmpy
    from fmpy.fmi2 import FMU2Slave

    fmus, dirs = {}, []
    try:
        for name, path in paths.items():
            md = fmpy.read_model_description(str(path), validate=False)
            d = fmpy.extract(str(path))
            dirs.append(d)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmus[name] = (fmu, {v.name: v.valueReference for v in md.modelVariables})
        src, vs = fmus["Src"]
        rail, vr = fmus["Rail"]
        dyn, vd = fmus["Dyn"]
        src_out = [vs[n] for n in ["z"] + LOADS]
        rail_in, rail_out = [vr["z"]], [vr[e] for e in EXC]
        dyn_in = [vd[n] for n in LOADS + EXC]
        if raw:
            return _raw_loop(src, rail, dyn, src_out, rail_in, rail_out, dyn_in, steps)
        t0 = time.perf_counter()
        for n in range(steps):
            t = n * 1e-3
            src.doStep(t, 1e-3)
            s = src.getReal(src_out)
            rail.setReal(rail_in, s[:1])
            rail.doStep(t, 1e-3)
            e = rail.getReal(rail_out)
            dyn.setReal(dyn_in, s[1:] + e)
            dyn.doStep(t, 1e-3)
        elapsed = time.perf_counter() - t0
        for fmu, _ in fmus.values():
            fmu.terminate()
            fmu.freeInstance()
        return elapsed
    finally:
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


def _raw_loop(src, rail, dyn, src_out, rail_in, rail_out, dyn_in, steps: int) -> float:
    import ctypes

    def refs(values):
        return (ctypes.c_uint * len(values))(*values)

    s_vr, r_in, r_vr, d_vr = refs(src_out), refs(rail_in), refs(rail_out), refs(dyn_in)
    s_val, r_val, d_val = (ctypes.c_double * 6)(), (ctypes.c_double * 12)(), (ctypes.c_double * 17)()
    r_z = (ctypes.c_double * 1)()
    fs, fr, fd = src.dll, rail.dll, dyn.dll
    cs, cr, cd = src.component, rail.component, dyn.component
    t0 = time.perf_counter()
    for n in range(steps):
        t = n * 1e-3
        fs.fmi2DoStep(cs, t, 1e-3, 1)
        fs.fmi2GetReal(cs, s_vr, 6, s_val)
        r_z[0] = s_val[0]
        fr.fmi2SetReal(cr, r_in, 1, r_z)
        fr.fmi2DoStep(cr, t, 1e-3, 1)
        fr.fmi2GetReal(cr, r_vr, 12, r_val)
        ctypes.memmove(d_val, ctypes.byref(s_val, 8), 5 * 8)
        ctypes.memmove(ctypes.byref(d_val, 40), r_val, 12 * 8)
        fd.fmi2SetReal(cd, d_vr, 17, d_val)
        fd.fmi2DoStep(cd, t, 1e-3, 1)
    elapsed = time.perf_counter() - t0
    for fmu in (src, rail, dyn):
        fmu.terminate()
        fmu.freeInstance()
    return elapsed


def child(paths_json: str, steps: int, repeat: int) -> None:
    paths = {k: Path(v) for k, v in json.loads(paths_json).items()}
    master = min(time_master(paths, steps) for _ in range(repeat))
    python = min(time_master(paths, steps, kernel=False) for _ in range(repeat))
    bare = min(time_bare(paths, steps) for _ in range(repeat))
    raw = min(time_bare(paths, steps, raw=True) for _ in range(repeat))
    print(json.dumps({"master": master, "python": python, "bare": bare, "raw": raw}), flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=1, help="keep the fastest of N runs of each")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child(args.child, args.steps, args.repeat)
        return
    with tempfile.TemporaryDirectory() as tmp:
        print("building the trivial FMUs (stock pythonfmu wrapper and ours) ...", flush=True)
        # in a subprocess: pythonfmu's builder imports the scripts, which must not stay in this process
        code = ("import json, sys; sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + '/benchmarks'); "
                "from bench_fmi_floor import build; from pathlib import Path; "
                "print(json.dumps({k: {n: str(p) for n, p in v.items()} for k, v in build(Path(sys.argv[2])).items()}))")
        out = subprocess.run([sys.executable, "-c", code, str(ROOT), tmp], capture_output=True, text=True, check=True)
        variants = json.loads(out.stdout.strip().splitlines()[-1])
        results = {}
        for variant in ("stock", "ours"):
            run = subprocess.run([sys.executable, __file__, "--child", json.dumps(variants[variant]),
                                  "--steps", str(args.steps), "--repeat", str(args.repeat)],
                                 capture_output=True, text=True)
            lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
            if not lines:
                sys.exit(f"{variant} run failed (exit {run.returncode}):\n{run.stderr[-2000:]}")
            results[variant] = json.loads(lines[-1])
            note = f"  (child exit status {run.returncode} after reporting)" if run.returncode else ""
            r = {k: v / args.steps * 1e6 for k, v in results[variant].items()}
            print(f"{variant:5s}  master (kernel) {r['master']:7.2f} us/step   master (Python loop) "
                  f"{r['python']:7.2f} us/step   bare FMPy loop {r['bare']:7.2f} us/step   "
                  f"raw FMI calls {r['raw']:7.2f} us/step{note}")
        for kind in ("master", "python", "bare", "raw"):
            ratio = results["ours"][kind] / results["stock"][kind]
            print(f"ours / stock ({kind:6s}) {ratio:6.3f}")
        ours = results["ours"]
        print(f"ours: master kernel / Python loop {ours['master'] / ours['python']:6.3f}   "
              f"kernel / raw FMI calls {ours['master'] / ours['raw']:6.3f}")
        print(f"target: master with our wrapper <= 8 us/step -> "
              f"{results['ours']['master'] / args.steps * 1e6:.2f} us/step")


if __name__ == "__main__":
    main()
