"""Signals and FMU calls that do not return: nothing left running, nothing lost, the user told.

The C test FMU ``Sleeper`` (tests/c_fmu) sleeps in ``fmi2DoStep`` for ``sleep_for`` seconds from
``sleep_at`` on (forever when negative) and ends the simulation (``fmi2Discard`` with
``fmi2Terminated``) at ``terminate_at``; ``Fmi3Ports`` sleeps the same way in ``fmi3DoStep``.
The processes are real CLI processes; every wait is for something observable (a line, a row on
disk, a process gone), with generous time-outs for a loaded machine.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import observers
from test_cli import cli
from test_crash import children, staged_rows

ROOT = Path(__file__).resolve().parents[1]

SLEEPY = """\
name = "sleepy"
[experiment]
stop = {stop}
step = 1e-3
[[components]]
name = "{name}"
fmu = "{fmu}"
[components.parameters]
{parameters}
"""


@pytest.fixture(scope="session")
def sleepers(c_fmu_builder, tmp_path_factory) -> dict[int, Path]:
    """The FMI 2.0 Sleeper and the FMI 3.0 Fmi3Ports, by FMI version."""
    out = tmp_path_factory.mktemp("sleepers")
    return {2: c_fmu_builder.build_c_fmu(out, model="Sleeper"), 3: c_fmu_builder.build_c_fmu(out, model="Fmi3Ports")}


def spawn(*args: str, cwd: Path) -> subprocess.Popen:
    """The CLI as its console script starts it (``elevator_cosim.entry``)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", "from elevator_cosim.entry import main; main()", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)


def sleepy(tmp_path: Path, fmu: Path, stop: float = 1.0, name: str = "s", **parameters: float) -> Path:
    path = tmp_path / f"sleepy_{name}.toml"
    path.write_text(SLEEPY.format(stop=stop, name=name, fmu=fmu,
                                  parameters="\n".join(f"{k} = {v}" for k, v in parameters.items())))
    return path


def manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def gone(pid: int) -> bool:
    """Whether ``pid`` has ended (a zombie that nobody reaped has ended too)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


def wait_gone(pids: list[int], timeout: float) -> float:
    """Seconds until every one of ``pids`` has ended; fails after ``timeout``."""
    t0 = time.monotonic()
    while not all(gone(p) for p in pids):
        assert time.monotonic() - t0 < timeout, f"still running after {timeout} s: {[p for p in pids if not gone(p)]}"
        time.sleep(0.02)
    return time.monotonic() - t0


def all_children(pid: int) -> list[int]:
    """The children of every thread of ``pid`` (a Dask worker forks its runs on a worker thread)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(p) for p in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            pass
    return kids


def descendants(pid: int) -> list[tuple[int, int]]:
    """``(pid, depth)`` of every process below ``pid``."""
    out, todo = [], [(pid, 0)]
    while todo:
        parent, depth = todo.pop()
        kids = all_children(parent)
        out += [(k, depth + 1) for k in kids]
        todo += [(k, depth + 1) for k in kids]
    return out


class Stderr:
    """A process's stderr read on a thread: the lines so far, and a wait for one."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stderr:
            self.lines.append(line)
        self.closed.set()

    def wait_for(self, text: str, timeout: float = 90.0) -> float:
        t0 = time.monotonic()
        while not any(text in line for line in self.lines):
            assert time.monotonic() - t0 < timeout and not self.closed.is_set(), f"no {text!r} in {self.text}"
            time.sleep(0.01)
        return time.monotonic() - t0

    @property
    def text(self) -> str:
        return "".join(self.lines)


def whole_lines(csv: Path) -> pd.DataFrame:
    data = csv.read_bytes()
    assert data.endswith(b"\n"), "the last line is cut"
    rows = pd.read_csv(csv)
    assert not rows.isna().any().any() and np.all(np.diff(rows["time"]) > 0)
    return rows


# ----------------------------------------------------------------------------- fast: the pieces


def test_the_exit_code_of_a_ctrl_c_imports_nothing(monkeypatch):
    """A Ctrl-C that cut ``import pandas`` short: working out the exit code must not import the
    master again (the half-imported pandas then raised an AttributeError: a traceback, exit 1)."""
    from elevator_cosim import cli as cli_module

    for name in ("cosim.execution", "cosim.errors", "pandas"):
        monkeypatch.setitem(sys.modules, name, None)  # importing any of them now raises
    assert cli_module._exit_code(KeyboardInterrupt()) == 130
    assert cli_module._exit_code(cli_module.Terminated()) == 143


def test_a_second_signal_waits_while_the_flag_is_held():
    from cosim.execution import Interrupted, deferred_interrupts

    with deferred_interrupts() as flag:
        with pytest.raises(Interrupted):
            with flag.holding():
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGINT)  # held: the block completes first
                done = True
        assert done and flag.is_set() and flag.count == 2


def test_the_black_box_names_the_fmi3_calls_the_kernel_makes():
    from cosim import blackbox

    box = blackbox.BlackBox()
    box.register(["two", "three"], start=0.0, h=1e-3, fmi3=[False, True])
    s = box.struct
    s.comp, s.func, s.step = 1, blackbox.DO_STEP, 200
    assert box.record() == blackbox.Record("three", "fmi3DoStep", 0.2)
    s.comp, s.func = 0, blackbox.DO_STEP
    assert box.record().function == "fmi2DoStep"
    s.comp, s.func = 1, blackbox.GET_REAL
    assert box.record().function == "fmi3GetFloat64"


# ----------------------------------------------------------------------------- 1. no orphans


@pytest.mark.slow
def test_kill_9_of_the_cli_ends_its_child_at_once_inside_a_call_that_never_returns(tmp_path, sleepers):
    proc = spawn("run", str(sleepy(tmp_path, sleepers[2], sleep_at=0.2, sleep_for=-1)), "-o", "out",
                 "--no-plot", cwd=tmp_path)
    folder = staged_rows(tmp_path, at_least=201)  # every row before the call that never returns
    (child,) = children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)  # the parent alone, not its group
    t0 = time.monotonic()
    proc.communicate(timeout=30)  # returns once the child, which holds the pipes too, is gone
    assert time.monotonic() - t0 < 3.0 and wait_gone([child], 3.0) < 3.0  # measured: ~0.3 s
    rows = whole_lines(folder / "results.csv")
    assert len(rows) == 201 and rows["time"].iloc[-1] == pytest.approx(0.2)


@pytest.mark.slow
def test_kill_9_of_a_sweep_on_dask_workers_leaves_no_process(tmp_path, sleepers):
    scenario = sleepy(tmp_path, sleepers[2], sleep_at=0.05, sleep_for=-1)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'scenario = "{scenario}"\n[vary]\n"s.u" = [1.0, 2.0]\n[metrics]\nsignals = ["s.y"]\n'
                     'statistics = ["max_abs"]\n')
    proc = spawn("sweep", str(sweep), "-o", "out", "--workers", "2", "--no-progress", cwd=tmp_path)
    deadline = time.monotonic() + 120
    while len([p for p, depth in descendants(proc.pid) if depth >= 2]) < 2:  # a supervised run per worker
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()[1]
        time.sleep(0.2)
    below = [p for p, _ in descendants(proc.pid)]
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert wait_gone(below, 10.0) < 10.0  # workers, their runs, Dask's helpers: none outlives the CLI


# ----------------------------------------------------------------------------- 2. long calls


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_ctrl_c_during_a_long_call_says_at_once_what_it_waits_for(tmp_path, sleepers, version):
    """The call returns after 4 s; the line comes at once, and the run stops after that step."""
    name = "m"
    proc = spawn("run", str(sleepy(tmp_path, sleepers[version], name=name, sleep_at=0.2, sleep_for=4.0)),
                 "-o", "out", "--no-plot", cwd=tmp_path)
    err = Stderr(proc)
    staged_rows(tmp_path, at_least=201)
    time.sleep(0.6)  # inside the call (its rows are on disk, it sleeps 4 s), for longer than 0.25 s
    proc.send_signal(signal.SIGINT)
    said = err.wait_for(f"stopping after component m returns from fmi{version}DoStep (Ctrl-C again to abort)")
    assert said < 2.0 and proc.poll() is None  # at once, while the call has not returned yet
    proc.wait(timeout=60)
    err.closed.wait(10)
    assert proc.returncode == 130, err.text
    assert "Traceback" not in err.text and err.text.count("stopping after") == 1
    m = manifest(tmp_path / "out")
    rows = whole_lines(tmp_path / "out" / "results.csv")
    assert m["status"] == "interrupted" and m["rows"] == len(rows) == 202  # the long step completed


@pytest.mark.slow
def test_sigterm_during_a_call_that_never_returns_aborts_after_the_grace(tmp_path, sleepers):
    proc = spawn("run", str(sleepy(tmp_path, sleepers[3], name="m", sleep_at=0.2, sleep_for=-1)), "-o", "out",
                 "--no-plot", "--term-grace", "1.5", cwd=tmp_path)
    err = Stderr(proc)
    staged_rows(tmp_path, at_least=201)
    time.sleep(0.6)  # the call has not returned for longer than 0.25 s: the line names it
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    assert err.wait_for("stopping after component m returns from fmi3DoStep (aborted after 1.5 s") < 2.0
    proc.wait(timeout=60)
    err.closed.wait(10)
    assert 1.5 <= time.monotonic() - t0 < 15.0  # the grace, then at once
    assert proc.returncode == 143, err.text
    last = err.text.strip().splitlines()[-1]
    assert "terminated (component m aborted in fmi3DoStep at t = 0.200 s (the 1.5 s SIGTERM grace ran out))" in last
    m = manifest(tmp_path / "out")
    assert m["status"] == "terminated" and m["rows"] == len(whole_lines(tmp_path / "out" / "results.csv")) == 201


# ----------------------------------------------------------------------------- 3. double Ctrl-C, 4. start-up


def _check_interrupted(tmp_path: Path, proc: subprocess.Popen, err: str, what: str) -> None:
    assert proc.returncode in (0, 130), f"{what}: exit {proc.returncode}\n{err}"
    assert "Traceback" not in err and "rror: [Errno" not in err, f"{what}:\n{err}"
    out = tmp_path / "out"
    if proc.returncode == 0 or not out.is_dir():  # done before the signals, or stopped before the run
        assert not list(tmp_path.glob(".out.partial-*")) or proc.returncode == 0, what
        return
    m = manifest(out)
    rows = whole_lines(out / "results.csv")
    complete = m["status"] == "ok" and len(rows) == m["experiment"]["steps"] + 1  # the signals came as it ended
    assert (m["status"] == "interrupted" or complete) and m["rows"] == len(rows), \
        f"{what}: {m['status']}, {m['rows']} rows in the manifest, {len(rows)} on disk"


@pytest.mark.slow
def test_two_ctrl_c_at_random_moments_never_lose_a_row_or_the_folder(tmp_path, sleepers):
    """Two SIGINTs 0-20 ms apart, at random moments from start-up to the end of the run (kernel blocks,
    the CSV stream, the hand-back, the manifest, the interpreter's shutdown); a seeded random."""
    rng = random.Random(27)
    scenario = sleepy(tmp_path, sleepers[2], stop=200.0)
    t_end = time.monotonic() + 25.0
    tries = 0
    while time.monotonic() < t_end or tries < 4:
        tries += 1
        for old in (tmp_path / "out", *tmp_path.glob(".out.*")):
            subprocess.run(["rm", "-rf", str(old)], check=True)
        proc = spawn("run", str(scenario), "-o", "out", "--no-plot", cwd=tmp_path)
        err = Stderr(proc)
        if rng.random() < 0.75:  # most tries: in the run (it takes about 1 s), or as it ends
            err.wait_for("rows go to")
            time.sleep(rng.uniform(0.0, 1.2))
        else:  # the others in start-up, from the CLI's first line on (before it, Python's own)
            time.sleep(rng.uniform(0.25, 0.8))
        first, gap = time.monotonic(), rng.uniform(0.0, 0.02)
        proc.send_signal(signal.SIGINT)
        time.sleep(max(0.0, first + gap - time.monotonic()))
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        err.closed.wait(10)
        _check_interrupted(tmp_path, proc, err.text, f"try {tries}, gap {gap * 1e3:.1f} ms")
    assert tries >= 4


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_at_any_moment_of_start_up_is_one_line(tmp_path, sleepers, signum):
    """From the CLI's own imports (the interpreter's start-up before its first line is Python's:
    0.09-0.17 s measured on the loaded machine) through pandas' and FMPy's to the first rows."""
    rng = random.Random(signum)
    # a run that outlasts the latest signal on any machine: its step at 0.5 s sleeps 3 s (an idle
    # machine starts and ends the plain 200 s ride within 1.5 s)
    scenario = sleepy(tmp_path, sleepers[2], stop=200.0, sleep_at=0.5, sleep_for=3.0)
    code = 130 if signum == signal.SIGINT else 143
    for k in range(4):
        proc = spawn("run", str(scenario), "-o", f"out{k}", "--no-plot", cwd=tmp_path)
        time.sleep(rng.uniform(0.25, 1.5))
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code and "Traceback" not in err, err
        assert err.strip().splitlines()[-1].startswith("elevator-cosim: error: "), err


# ----------------------------------------------------------------------------- 5. an FMU ends the run


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("kernel", ["1", "0"], ids=["kernel", "python-loop"])
def test_an_fmu_that_ends_the_simulation_ends_the_run_normally(tmp_path, capsys, sleepers, monkeypatch,
                                                                version, kernel):
    import fmpy

    monkeypatch.setenv("ELEVCOSIM_KERNEL", kernel)
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, "run", str(sleepy(tmp_path, sleepers[version], name="stair", terminate_at=0.5)),
                            "-o", str(out), "--no-plot", "--no-progress")
    assert code == 0, err
    assert "component stair ended the simulation at t = 0.5 s" in err  # the warning
    m = manifest(out)
    assert m["status"] == "ok: component stair ended the simulation at t = 0.5 s"
    assert m["master_loop"]["ended_by"] == ["stair", 0.5]
    if version == 2:  # Fmi3Ports records arrays: the Python loop (its kernel case is in test_fmi3_host)
        assert m["master_loop"]["step_kernel"] is (kernel == "1")
    ours = pd.read_csv(out / "results.csv")
    theirs = fmpy.simulate_fmu(str(sleepers[version]), stop_time=1.0, output_interval=1e-3,
                               start_values={"terminate_at": 0.5})
    assert ours["time"].iloc[-1] == pytest.approx(theirs["time"][-1]) == pytest.approx(0.5)
    assert m["rows"] == len(ours) == 501


# ----------------------------------------------------------------------------- 7. the kernel's block in progress


def test_the_block_journal_gives_the_lines_the_stream_would_have_written(tmp_path):
    csv = tmp_path / "results.csv"
    stream = observers.CSVObserver(csv)
    stream.start(["a.x", "a.y"], 100)
    values = np.random.default_rng(1).normal(size=(8, 2))
    first = np.array([0.5, -0.5])
    stream.record(0, 0.0, first)  # the start point (Python's), then the kernel's blocks
    journal = stream.block_journal(8, 2, 0.0, 0.1, 1)
    stream.record_block(np.arange(1, 4), 0.0 + np.arange(1, 4) * 0.1, values[:3])  # one block on disk
    journal.begin(3)  # the next block: 5 rows in the journal when the process dies
    journal.rows[:5] = values[3:]
    journal.header.count = 5
    assert observers.recover_block(csv) == 5 and not observers.journal_path(csv).exists()
    whole = tmp_path / "whole.csv"
    reference = observers.CSVObserver(whole)
    reference.start(["a.x", "a.y"], 100)
    reference.record(0, 0.0, first)
    reference.record_block(np.arange(1, 9), 0.0 + np.arange(1, 9) * 0.1, values)
    reference.finish()
    assert csv.read_bytes() == whole.read_bytes()
    assert observers.recover_block(csv) == 0  # nothing twice


def test_the_rows_the_python_loop_has_not_written_yet_survive_in_the_journal(tmp_path):
    csv = tmp_path / "results.csv"
    stream = observers.CSVObserver(csv, flush_every=4, flush_seconds=1e9)
    stream.start(["a.x"], 100)
    values = np.random.default_rng(2).normal(size=(7, 1))
    for n in range(7):  # 4 written, 3 pending when the process dies
        stream.record(n, 0.1 * n, values[n])
    assert csv.read_bytes().count(b"\n") == 1 + 4
    assert observers.recover_block(csv) == 3
    assert pd.read_csv(csv)["a.x"].tolist() == values[:, 0].tolist()


@pytest.mark.slow
@pytest.mark.parametrize("kernel, at", [("1", 0.1), ("1", 0.3), ("0", 0.3)],
                         ids=["kernel-first-block", "kernel-second-block", "python-loop"])
def test_a_crash_mid_block_loses_no_row(tmp_path, capsys, builtin_fmus, cfd_fmu, monkeypatch, kernel, at):
    """A long run (kernel blocks of 256 steps; the Python loop writes every 500 steps, 1000 rows or
    1 s) that crashes in the kernel's first or second block, or between two writes of the Python
    loop: every row up to the crashed step, the start point included."""
    from test_crash import scenario

    monkeypatch.setenv("ELEVCOSIM_KERNEL", kernel)
    out = tmp_path / "out"
    code, _, err = cli(capsys, "run", str(scenario(tmp_path, cfd_fmu, at=at, stop=100.0)), "-o", str(out),
                       "--no-plot", "--no-progress")
    assert code == 1 and f"crashed (SIGSEGV) in fmi2DoStep at t = {at:.3f} s" in err, err
    rows = whole_lines(out / "results.csv")
    assert len(rows) == manifest(out)["rows"] == round(at * 1000) + 1 and rows["time"].iloc[0] == 0.0
    assert not list(out.glob(".*.block"))


# ----------------------------------------------------------------------------- 6. SSM and SSD types


def test_an_ssm_maps_one_source_to_several_targets(tmp_path):
    from cosim.ssp import import_ssp
    from test_ssp_foreign import SSM, SSV, component, fake_fmu, flat_system, oms, ssd

    for name in ("A", "B"):
        fake_fmu(tmp_path, name)
    (tmp_path / "resources" / "p.ssv").write_text(
        f'<?xml version="1.0"?><ssv:ParameterSet {SSV} version="1.0" name="p"><ssv:Parameters>'
        '<ssv:Parameter name="gain"><ssv:Real value="2.0"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>',
        encoding="utf-8")
    (tmp_path / "resources" / "p.ssm").write_text(
        f'<?xml version="1.0"?><ssm:ParameterMapping {SSM} version="1.0">'
        '<ssm:MappingEntry source="gain" target="k"><ssc:LinearTransformation factor="10"/></ssm:MappingEntry>'
        '<ssm:MappingEntry source="gain" target="u"/></ssm:ParameterMapping>', encoding="utf-8")
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv">'
               '<ssd:ParameterMapping source="resources/p.ssm"/></ssd:ParameterBinding></ssd:ParameterBindings>')
    system = flat_system(oms(0.1)).replace(component("a", "A"), component("a", "A", binding))
    assert import_ssp(ssd(tmp_path, system)).component("a").parameters == {"k": 20.0, "u": 2.0}


def test_an_ssd_connector_of_another_type_than_its_variable_is_refused_in_one_line(tmp_path, capsys):
    from test_ssp_foreign import component, fake_fmu, flat_system, oms, ssd

    for name in ("A", "B"):
        fake_fmu(tmp_path, name)
    system = flat_system(oms(0.1)).replace(component("a", "A"), component("a", "A").replace(
        '<ssd:Connector name="y" kind="output"><ssc:Real/>', '<ssd:Connector name="y" kind="output"><ssc:Integer/>'))
    code, _, err = cli(capsys, "validate", str(ssd(tmp_path, system)))
    assert code == 2 and "Traceback" not in err
    assert "connector a.y is declared Integer in the SSD, but the variable y of A.fmu is Real" in err
    assert len(err.strip().splitlines()) == 1
