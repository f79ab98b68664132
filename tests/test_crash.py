"""A crash loses nothing: supervised runs, the black box, rows on disk, signals.

The C test FMU ``CfdSurrogate`` (tests/c_fmu) crashes (a NULL write, SIGSEGV)
from ``crash_at`` on and never returns from ``doStep`` from ``hang_at`` on.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import blackbox
from elevator_cosim import supervise
from elevator_cosim.cli import main
from test_cli import FAILING, cli

ROOT = Path(__file__).resolve().parents[1]

# test_cli's failing aero -> cfd system, with the crash or hang hook instead of fail_at
SCENARIO = FAILING.replace("stop = 1.0", "stop = {stop}").replace("fail_at = 0.3", "{hook} = {at}")


def scenario(tmp_path: Path, cfd: Path, hook: str = "crash_at", at: float = 0.3, stop: float = 1.0) -> Path:
    path = tmp_path / f"{hook}.toml"
    path.write_text(SCENARIO.format(cfd=cfd, hook=hook, at=at, stop=stop))
    return path


def spawn(*args: str, cwd: Path, new_group: bool = False) -> subprocess.Popen:
    """The CLI in a process of its own (``new_group``: leading a process group, as a shell's job)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "elevator_cosim.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=cwd, start_new_session=new_group)


def staged_rows(tmp_path: Path, name: str = "out", at_least: int = 1, timeout: float = 90.0) -> Path:
    """The staging folder of a running run once its results.csv holds ``at_least`` rows."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for path in tmp_path.glob(f".{name}.partial-*/results.csv"):
            if path.read_bytes().count(b"\n") > at_least:
                return path.parent
        time.sleep(0.1)
    raise AssertionError("the run never streamed rows")


def children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(p) for p in text.split()]


def manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


# ----------------------------------------------------------------------------- the black box


def test_black_box_decodes_kernel_and_python_records():
    box = blackbox.BlackBox()
    assert box.record() == blackbox.Record(None, None, None)  # nothing recorded yet
    box.register(["aero", "cfd"], start=0.0, h=1e-3)
    s = box.struct
    s.comp, s.func, s.step = 1, blackbox.DO_STEP, 15000  # what the kernel stores
    assert box.record() == blackbox.Record("cfd", "fmi2DoStep", 15.0)
    box.kernel_reads(["aero"], ["fmi2GetInteger"])
    s.comp, s.func = 0, blackbox.READ  # the kernel's READ op 0
    assert box.record() == blackbox.Record("aero", "fmi2GetInteger", 15.0)
    box.enter(box.index("cfd"), blackbox.FUNCTION_ID["fmi2ExitInitializationMode"], None)
    assert box.record() == blackbox.Record("cfd", "fmi2ExitInitializationMode", None)
    before = box.head()
    box.enter(0, blackbox.FUNCTION_ID["fmi2SetReal"], 0.5)
    assert box.head() != before and box.record().where() == "in fmi2SetReal at t = 0.500 s"


@pytest.mark.slow
def test_the_box_is_shared_with_a_forked_child():
    box = blackbox.BlackBox()
    box.register(["a"], 0.0, 0.1)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - child
        box.enter(0, blackbox.DO_STEP, 2.5)
        os._exit(0)
    os.waitpid(pid, 0)
    assert box.record() == blackbox.Record("a", "fmi2DoStep", 2.5)


@pytest.mark.slow
def test_supervised_returns_results_and_reraises_errors():
    assert supervise.supervised(lambda: np.arange(3).sum()) == 3
    with pytest.raises(ZeroDivisionError):
        supervise.supervised(lambda: 1 / 0)
    with pytest.raises(supervise.Crashed, match=r"crashed \(SIGABRT\)"):
        supervise.supervised(lambda: os.abort())


@pytest.mark.slow
def test_meanwhile_runs_in_the_parent_beside_the_child_and_is_joined():
    """run's figure imports: a parent thread while the child works, finished on return, never in the child."""
    parent, done = os.getpid(), []

    def meanwhile():
        time.sleep(0.2)  # longer than the child's work: supervised must wait for it
        done.append(os.getpid())

    def child():
        return os.getpid(), [t.name for t in threading.enumerate()]

    pid, threads = supervise.supervised(child, meanwhile=meanwhile)
    assert pid != parent and "supervise-meanwhile" not in threads
    assert done == [parent]
    assert supervise.supervised(lambda: 7, meanwhile=lambda: 1 / 0) == 7  # its error is the caller's later


@pytest.mark.slow
def test_the_child_of_run_imports_neither_pandas_nor_matplotlib(tmp_path, builtin_fmus):
    """Both are the parent's, imported while the child steps; the child's Rows come back a DataFrame."""
    code = f"""
import sys
from pathlib import Path
import numpy as np
from elevator_cosim import running, supervise
from elevator_cosim.cli import _Progress, open_system
real = running.execute

def spy(*args, **kwargs):  # what the child has imported once it has run
    out = real(*args, **kwargs)
    args[2]["imported"] = sorted({{m.split(".")[0] for m in sys.modules}} & {{"pandas", "matplotlib"}})
    return out

running.execute = spy
with open_system({str(ROOT / "scenarios" / "paper_timevarying.toml")!r}, ["experiment.stop=0.05"]) as system:
    csv, loop = Path({str(tmp_path / "r.csv")!r}), {{}}
    results, error = supervise.execute_supervised(system, _Progress(False), loop, csv)
    assert "pandas" in sys.modules and loop["imported"] == [], loop  # the parent's: unpickling the Rows
import pandas as pd
assert error is None and isinstance(results, pd.DataFrame) and len(results) == 51, (error, type(results))
np.testing.assert_array_equal(pd.read_csv(csv).to_numpy(), results.to_numpy())
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]


@pytest.mark.slow
def test_unsupervised_run_writes_the_same_artefacts(tmp_path, capsys, builtin_fmus, monkeypatch):
    """ELEVCOSIM_SUPERVISE=0: the run in this process, its results a DataFrame as the child's."""
    scenario = str(ROOT / "scenarios" / "paper_timevarying.toml")
    args = ["run", scenario, "--set", "experiment.stop=0.05", "--no-progress", "--no-plot"]
    assert main([*args, "-o", str(tmp_path / "sup")]) == 0
    monkeypatch.setenv(supervise.ENV_SWITCH, "0")
    assert main([*args, "-o", str(tmp_path / "in")]) == 0
    summaries = [line for line in capsys.readouterr().out.splitlines() if "peak" in line]
    assert len(summaries) == 6 and summaries[:3] == summaries[3:]
    assert (tmp_path / "sup" / "results.csv").read_bytes() == (tmp_path / "in" / "results.csv").read_bytes()


# ----------------------------------------------------------------------------- run: crash and hang


def test_a_signal_deferred_between_fork_and_forwarding_still_reaches_the_child(monkeypatch):
    """Ctrl-C that lands in the parent after the fork but before it forwards signals: the
    parent's deferred flag is set, and the child must hear of it (it used to run to its end)."""
    from cosim.execution import deferred_interrupts

    real_fork = os.fork

    def fork_then_ctrl_c() -> int:
        pid = real_fork()
        if pid:
            signal.raise_signal(signal.SIGINT)  # the parent's deferred handler: a flag only
        return pid

    def child() -> str:
        from cosim import execution

        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            if execution.active_stop_flag().is_set():
                return "stopped"
            time.sleep(0.01)
        return "never told"

    monkeypatch.setattr(os, "fork", fork_then_ctrl_c)
    with deferred_interrupts() as flag:
        assert supervise.supervised(child) == "stopped"
        assert flag.is_set()


@pytest.mark.slow
def test_a_ctrl_c_after_one_that_came_before_the_fork_is_the_second_an_abort():
    """The first Ctrl-C set the caller's flag before the fork (the child starts stopped); the next
    one is the second: the parent aborts the child and says so. It used to forward it as a first,
    which the stopped child took as its second: it aborted itself, and the parent, not knowing,
    reported ``crashed (exit status 75)`` (CI, test_signals' random double Ctrl-C)."""
    from cosim.execution import deferred_interrupts

    def child() -> str:
        time.sleep(20.0)  # e.g. the FMUs' teardown of a run that stopped at once
        return "never aborted"

    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    with deferred_interrupts() as flag:
        flag.set()
        timer.start()
        t0 = time.monotonic()
        with pytest.raises(supervise.Aborted):
            supervise.supervised(child)
    timer.join()
    assert time.monotonic() - t0 < 10.0


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["1", "0"], ids=["kernel", "python-loop"])
def test_crashing_fmu_fails_the_run_with_one_line_and_the_rows(tmp_path, capsys, builtin_fmus, cfd_fmu,
                                                               monkeypatch, kernel):
    monkeypatch.setenv("ELEVCOSIM_KERNEL", kernel)
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", str(scenario(tmp_path, cfd_fmu)), "-o", str(out), "--no-progress")
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert "component cfd crashed (SIGSEGV) in fmi2DoStep at t = 0.300 s" in last and "Traceback" not in err
    df = pd.read_csv(out / "results.csv")
    assert df["time"].iloc[-1] == pytest.approx(0.3) and len(df) == 301  # every row up to the crashed step
    m = manifest(out)
    assert m["status"] == "failed: component cfd crashed (SIGSEGV) in fmi2DoStep at t = 0.300 s"
    assert m["rows"] == 301
    assert not list(tmp_path.glob(".out.partial-*"))


@pytest.mark.slow
def test_rows_before_the_crash_equal_an_undisturbed_run(tmp_path, capsys, builtin_fmus, cfd_fmu):
    crashed, ok = tmp_path / "crashed", tmp_path / "ok"
    assert cli(capsys, "run", str(scenario(tmp_path, cfd_fmu)), "-o", str(crashed), "--no-plot")[0] == 1
    code, _, err = cli(capsys, "run", str(scenario(tmp_path, cfd_fmu, at=-1.0)), "-o", str(ok), "--no-plot")
    assert code == 0, err
    head = (ok / "results.csv").read_bytes().splitlines()[:302]
    assert (crashed / "results.csv").read_bytes().splitlines() == head


@pytest.mark.slow
def test_hanging_fmu_is_killed_after_the_hang_timeout(tmp_path, capsys, builtin_fmus, cfd_fmu):
    out = tmp_path / "out"
    t0 = time.monotonic()
    code, _, err = cli(capsys, "run", str(scenario(tmp_path, cfd_fmu, "hang_at")), "-o", str(out),
                       "--no-progress", "--no-plot", "--hang-timeout", "1")
    assert code == 1 and time.monotonic() - t0 < 60, err
    assert "component cfd hung (no FMI call returned for 1 s; killed) in fmi2DoStep at t = 0.300 s" in err
    assert len(pd.read_csv(out / "results.csv")) == 301
    assert manifest(out)["status"].startswith("failed: component cfd hung")


# ----------------------------------------------------------------------------- signals to a real CLI process


@pytest.mark.slow
def test_sigterm_ends_the_run_cleanly_with_143(tmp_path, builtin_fmus):
    proc = spawn("run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", "out", "--no-plot",
                 "--set", "experiment.stop=600", cwd=tmp_path)
    staged_rows(tmp_path, at_least=50)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "terminated" in err.strip().splitlines()[-1] and "Traceback" not in err
    m = manifest(tmp_path / "out")
    assert m["status"] == "terminated"
    assert m["rows"] == len(pd.read_csv(tmp_path / "out" / "results.csv")) > 50


@pytest.mark.slow
def test_sigkill_of_the_simulation_process_is_a_crash(tmp_path, builtin_fmus):
    """The OOM killer's case: the child dies by SIGKILL, the CLI reports it and keeps the rows."""
    proc = spawn("run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", "out", "--no-plot",
                 "--set", "experiment.stop=600", cwd=tmp_path)
    staged_rows(tmp_path, at_least=50)
    (child,) = children(proc.pid)
    os.kill(child, signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "crashed (SIGKILL) in fmi2" in err and "at t = " in err
    assert len(pd.read_csv(tmp_path / "out" / "results.csv")) > 50


@pytest.mark.slow
def test_kill_9_of_everything_leaves_the_rows_and_the_next_run_names_them(tmp_path, builtin_fmus):
    proc = spawn("run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", "out", "--no-plot",
                 "--set", "experiment.stop=600", cwd=tmp_path)
    folder = staged_rows(tmp_path, at_least=50)
    announced = next(line for line in proc.stderr if "rows go to" in line)
    assert str(folder) in announced  # the run said at its start where the rows go
    pids = [proc.pid, *children(proc.pid)]
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    time.sleep(0.5)
    assert (folder / "results.csv").read_bytes().count(b"\n") > 50
    with open(folder / "results.csv", "ab") as stream:  # what a kill in the middle of a write leaves
        stream.write(b"9.87,0.00012")
    again = spawn("run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", "out", "--no-plot",
                  "--set", "experiment.stop=0.01", cwd=tmp_path)
    _, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    assert f"an earlier run was killed; its rows are in {folder}" in err
    # a kill during a write of several pages can cut the last line: the next run cuts it off
    data = (folder / "results.csv").read_bytes()
    assert data.endswith(b"\n") and data.count(b"\n") > 50  # whole lines only
    rows = pd.read_csv(folder / "results.csv")
    assert np.all(np.diff(rows["time"]) > 0)
    assert folder.is_dir() and manifest(tmp_path / "out")["rows"] == 11  # the new run is not mixed in


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["starting", "stepping", "terminal"])
def test_ctrl_c_reaches_the_child_once_and_stops_it_cleanly(tmp_path, builtin_fmus, moment):
    """``terminal``: the SIGINT goes to the whole foreground process group, as a terminal's Ctrl-C
    does; the child (in a group of its own) gets it once, from the parent, and the step completes."""
    proc = spawn("run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", "out", "--no-plot",
                 "--set", "experiment.stop=600", cwd=tmp_path, new_group=moment == "terminal")
    staged_rows(tmp_path, at_least=0 if moment == "starting" else 200)
    if moment == "terminal":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Ctrl-C again" in err and "fmi2Fatal" not in err and "Traceback" not in err
    m = manifest(tmp_path / "out")
    rows = pd.read_csv(tmp_path / "out" / "results.csv")
    assert m["status"] == "interrupted" and m["rows"] == len(rows)
    if moment != "starting":  # the steps done, the one in progress included, are those of an undisturbed run
        stop = float(rows["time"].iloc[-1])
        assert main(["run", str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", str(tmp_path / "calm"), "--no-plot",
                     "--no-progress", "--set", f"experiment.stop={stop!r}"]) == 0
        calm = pd.read_csv(tmp_path / "calm" / "results.csv")
        pd.testing.assert_frame_equal(rows, calm, check_exact=True)


@pytest.mark.slow
def test_second_ctrl_c_kills_an_fmu_that_never_returns(tmp_path, builtin_fmus, cfd_fmu):
    proc = spawn("run", str(scenario(tmp_path, cfd_fmu, "hang_at", at=0.2)), "-o", "out", "--no-plot",
                 cwd=tmp_path)
    staged_rows(tmp_path, at_least=201)  # every row before the hang is on disk: the FMU hangs now
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "stopping after component cfd returns from fmi2DoStep (Ctrl-C again to abort)" in err
    assert "interrupted (component cfd aborted in fmi2DoStep at t = 0.200 s (second Ctrl-C)); the 201 rows" in err
    assert len(pd.read_csv(tmp_path / "out" / "results.csv")) == 201
    assert manifest(tmp_path / "out")["status"] == "interrupted" and manifest(tmp_path / "out")["rows"] == 201


# ----------------------------------------------------------------------------- ensembles


def _crash_specs(tmp_path: Path, cfd: Path, hook: str = "crash_at") -> list:
    from elevator_cosim.engine import RunSpec

    path = scenario(tmp_path, cfd, hook, at=-1.0, stop=0.4)
    return [RunSpec(labels=(("run", k),), scenario=str(path), signals=("cfd.F_hx",), statistics=("max_abs",),
                    overrides=(f"cfd.{hook}={0.2 if k == 2 else -1.0}", f"cfd.rho={1.0 + 0.1 * k}"))
            for k in range(4)]


def _check_rows(rows: list[dict], what: str) -> None:
    rows = sorted(rows, key=lambda r: r["run"])
    assert [r["error"] == "" for r in rows] == [True, True, False, True], rows
    assert f"component cfd {what}" in rows[2]["error"] and "in fmi2DoStep at t = 0.200 s" in rows[2]["error"]
    assert all(r["cfd.F_hx.max_abs"] > 0 for r in rows if not r["error"])


@pytest.mark.slow
def test_in_process_ensemble_with_a_crash_and_a_hang(tmp_path, builtin_fmus, cfd_fmu, monkeypatch):
    from elevator_cosim import engine as eng

    _check_rows([r.row for r in eng.run_specs(_crash_specs(tmp_path, cfd_fmu), eng.Engine())], "crashed (SIGSEGV)")
    monkeypatch.setenv(supervise.ENV_HANG, "1")
    _check_rows([r.row for r in eng.run_specs(_crash_specs(tmp_path, cfd_fmu, "hang_at"), eng.Engine())], "hung")


@pytest.mark.slow
def test_crash_on_a_two_worker_cluster_is_one_row_and_no_worker_dies(tmp_path, builtin_fmus, cfd_fmu):
    from elevator_cosim import engine as eng

    specs = _crash_specs(tmp_path, cfd_fmu)
    local = {r.row["run"]: r.row for r in eng.run_specs(specs, eng.Engine())}
    with eng.Engine(workers=2) as engine:
        before = engine.client.run(os.getpid)
        rows = [r.row for r in eng.run_specs(specs, engine)]
        after = engine.client.run(os.getpid)
    _check_rows(rows, "crashed (SIGSEGV)")
    assert before == after  # the same two worker processes: none was restarted
    for row in rows:
        if not row["error"]:
            assert row["cfd.F_hx.max_abs"] == local[row["run"]]["cfd.F_hx.max_abs"]


# ----------------------------------------------------------------------------- isolated FMUs


def isolated(tmp_path: Path, cfd: Path, hook: str = "crash_at", at: float = 0.3) -> Path:
    path = scenario(tmp_path, cfd, hook, at)
    path.write_text(path.read_text().replace('fmu = "' + str(cfd) + '"\n', f'fmu = "{cfd}"\nprocess = "separate"\n'))
    return path


@pytest.mark.slow
@pytest.mark.parametrize("how", ["process", "--isolate"])
def test_crash_of_an_isolated_fmu_is_an_ordinary_failed_run(tmp_path, capsys, builtin_fmus, cfd_fmu, how):
    path = isolated(tmp_path, cfd_fmu) if how == "process" else scenario(tmp_path, cfd_fmu)
    extra = ["--isolate"] if how == "--isolate" else []
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", str(path), "-o", str(out), "--no-plot", "--no-progress", *extra)
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert "run failed: cfd.doStep at t=0.3 s: the FMU's process crashed (SIGSEGV)" in last
    assert "Traceback" not in err
    m = manifest(out)
    assert m["status"].startswith("failed: cfd.doStep at t=0.3 s") and m["rows"] == 301
    assert m["master_loop"] == {"step_kernel": False, "reason": 'cfd runs in a separate process (process = "separate")'}


def transport(monkeypatch, how: str) -> None:
    """An isolated FMU's step transport: spinning (the default), always sleeping (every reply
    after a wake-up: the fallback paths), or the plain pipe."""
    import cosim.isolated

    if how == "sleep":
        monkeypatch.setattr(cosim.isolated, "SPIN_SECONDS", 0.0)
    elif how == "pipe":
        monkeypatch.setenv("ELEVCOSIM_ISOLATED_SPIN", "0")


@pytest.mark.slow
@pytest.mark.parametrize("how", ["spin", "sleep", "pipe"])
def test_a_crash_is_found_on_every_step_transport(tmp_path, capsys, builtin_fmus, cfd_fmu, monkeypatch, how):
    transport(monkeypatch, how)
    code, _, err = cli(capsys, "run", str(isolated(tmp_path, cfd_fmu)), "-o", str(tmp_path / "out"),
                       "--no-plot", "--no-progress")
    assert code == 1 and "crashed (SIGSEGV)" in err and "t=0.3" in err, err
    assert len(pd.read_csv(tmp_path / "out" / "results.csv")) == 301


@pytest.mark.slow
@pytest.mark.parametrize("how", ["spin", "sleep", "pipe"])
def test_isolated_fmu_gives_the_same_bits(tmp_path, capsys, builtin_fmus, cfd_fmu, monkeypatch, how):
    transport(monkeypatch, how)
    same, separate = tmp_path / "same", tmp_path / "separate"
    assert cli(capsys, "run", str(scenario(tmp_path, cfd_fmu, at=-1.0)), "-o", str(same), "--no-plot")[0] == 0
    code, _, err = cli(capsys, "run", str(isolated(tmp_path, cfd_fmu, at=-1.0)), "-o", str(separate), "--no-plot")
    assert code == 0, err
    assert (same / "results.csv").read_bytes() == (separate / "results.csv").read_bytes()
    assert 'process = "separate"' in (separate / "scenario.toml").read_text()


@pytest.mark.slow
def test_hang_in_an_isolated_fmu_is_named(tmp_path, capsys, builtin_fmus, cfd_fmu):
    code, _, err = cli(capsys, "run", str(isolated(tmp_path, cfd_fmu, "hang_at")), "-o", str(tmp_path / "out"),
                       "--no-plot", "--no-progress", "--hang-timeout", "1")
    assert code == 1, err
    assert "component cfd hung (no FMI call returned for 1 s; killed) in fmi2DoStep at t = 0.300 s" in err


def test_process_must_be_same_or_separate(tmp_path, capsys, cfd_fmu):
    path = scenario(tmp_path, cfd_fmu)
    path.write_text(path.read_text().replace('fmu = "' + str(cfd_fmu) + '"\n', f'fmu = "{cfd_fmu}"\nprocess = "own"\n'))
    code, _, err = cli(capsys, "validate", str(path))
    assert code == 2 and "process" in err and "separate" in err


@pytest.mark.slow
def test_isolated_slave_behind_the_simulator_interface(cfd_fmu):
    from cosim.description import describe
    from cosim.errors import FMUError
    from cosim.isolated import IsolatedSlave
    from cosim.simulator import Simulator

    with IsolatedSlave(cfd_fmu, "cfd", describe(cfd_fmu)) as sim:
        assert isinstance(sim, Simulator) and sim.c_functions() is None and sim.pid != os.getpid()
        sim.setup_experiment(0.0, 1.0)
        sim.set_values({"rho": 2.0, "v": 3.0})
        sim.enter_initialization_mode()
        sim.exit_initialization_mode()
        out, v = np.zeros(2), np.array([4.0])
        read = sim.real_reader([8, 9], out)  # F_hx, C_hx
        write = sim.real_writer([7], v)
        read()  # no step yet: the server is asked
        assert out[0] == pytest.approx(0.5 * out[1] * 2.0 * 9.0 * 3.8)
        write()
        read()  # a write makes the outputs stale: asked again, after the pending write
        assert out[0] == pytest.approx(0.5 * out[1] * 2.0 * 16.0 * 3.8)
        sim.stepper()(0.0, 0.1)
        assert sim.get_values(["v", "rho"]) == {"v": 4.0, "rho": 2.0} and sim.time == pytest.approx(0.1)
        with pytest.raises(ValueError, match="no variable 'nope'"):
            sim.set_values({"nope": 1.0})
        sim.set_values({"crash_at": 0.0})
        with pytest.raises(FMUError, match=r"cfd.doStep at t=0.1 s: the FMU's process crashed \(SIGSEGV\)"):
            sim.stepper()(0.1, 0.1)
        assert not sim.healthy
    assert sim.pid is None
