"""elevator_cosim.background: work beside the runner, its result and its error handed back."""

import threading

import pytest

from elevator_cosim.background import Background


def test_result_waits_for_the_work_and_returns_its_value():
    gate = threading.Event()
    job = Background(lambda x, y=0: gate.wait(5) and x + y, 2, y=3)
    assert not job.done()
    gate.set()
    assert job.result() == 5 and job.done()


def test_an_error_of_the_work_is_raised_by_result_not_lost():
    def fail():
        raise ValueError("figure: bad data")

    job = Background(fail)
    with pytest.raises(ValueError, match="figure: bad data"):
        job.result()


def test_the_thread_is_a_daemon_so_an_interrupted_study_does_not_wait_for_it():
    gate = threading.Event()
    job = Background(gate.wait, 5, name="figures")
    thread = next(t for t in threading.enumerate() if t.name == "figures")
    assert thread.daemon
    gate.set()
    job.result()


def _square(x):
    return x * x


def _fail():
    raise ValueError("figure: bad data")


def _die():
    import os

    os._exit(7)


def test_a_forked_worker_runs_its_calls_in_order_values_and_errors_handed_back():
    from elevator_cosim.background import ForkedWorker

    with ForkedWorker("figures") as worker:
        first, failing, last = worker.submit(_square, 12), worker.submit(_fail), worker.submit(_square, 3)
        assert last.result() == 9 and first.result() == 144  # any order of asking
        with pytest.raises(ValueError, match="figure: bad data"):
            failing.result()
        process = worker._process
    assert not process.is_alive() and process.exitcode == 0  # ended by leaving the context


def test_a_worker_that_dies_without_a_word_is_a_runtime_error_naming_it():
    from elevator_cosim.background import ForkedWorker

    with ForkedWorker("paper figures") as worker:
        with pytest.raises(RuntimeError, match=r"paper figures: the process ended without a result \(exit code 7\)"):
            worker.submit(_die).result()


def _sleep(seconds):
    import time

    time.sleep(seconds)
    return seconds


def test_the_child_ignores_ctrl_c_its_parent_ends_it():
    import os
    import signal
    import time

    from elevator_cosim.background import ForkedWorker

    with ForkedWorker("figures") as worker:
        job = worker.submit(_sleep, 0.6)
        time.sleep(0.2)  # the child is in the call
        os.kill(worker._process.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
        try:
            value = job.result()
        except KeyboardInterrupt:  # as pytest.fail, not as the session's own interrupt
            value = "interrupted"
        assert value == 0.6


def test_an_interrupted_study_ends_the_child_at_once():
    import time

    from elevator_cosim.background import ForkedWorker

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with ForkedWorker("figures") as worker:
            worker.submit(_sleep, 30)
            process = worker._process
            raise KeyboardInterrupt
    assert time.perf_counter() - t0 < 3 and not process.is_alive()
