"""The executors (evaluation.executors): outcomes, errors, phases, one numba thread per job."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from evaluation import blocks, presets, progress
from evaluation.data import collect_block
from evaluation.executors import LocalExecutor, make_executor
from evaluation.jobs import resolve


def square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_every_job_yields_its_outcome_and_a_failure_its_traceback(workers):
    outcomes = list(LocalExecutor(workers).run(square_or_fail, [(k,) for k in range(5)]))
    assert sorted(o.position for o in outcomes) == [0, 1, 2, 3, 4]
    by_position = {o.position: o for o in outcomes}
    assert [by_position[k].value for k in (0, 1, 2, 4)] == [0, 1, 4, 16]
    failed = by_position[3]
    assert failed.value is None and "ValueError: three is refused" in str(failed.error)
    assert "Traceback" in failed.trace and "square_or_fail" in failed.trace


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="workers must be at least 1"):
        LocalExecutor(0)
    with pytest.raises(ValueError, match=r"unknown executor 'dask'; valid: \['local', 'ray'\]"):
        make_executor("dask")
    with pytest.raises(ValueError, match="--address is for the Ray executor"):
        make_executor("local", address="auto")


@pytest.mark.parametrize("numba_first", [False, True])
def test_one_numba_thread_whether_numba_is_imported_or_not(numba_first):
    code = (
        ("import numba; numba.njit(lambda: 1)(); " if numba_first else "")
        + "from evaluation.executors import single_thread; single_thread(); "
        "import numba; f = numba.njit(lambda x: x + 1); f(1); print(numba.get_num_threads())"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "1"


def square_in_two_phases(x: int) -> int:
    progress.phase("first")
    progress.phase("second")
    return square_or_fail(x)


# Ray's workers import installed modules only, not this file: the runner's test of the
# executors ("executors give identical tables") checks Ray's phases with the real job.
@pytest.mark.parametrize("workers", [1, 2])
def test_each_job_tells_its_phases_before_its_outcome(workers):
    told: list[tuple[int, str]] = []
    finished = []
    jobs = [(k,) for k in range(5)]
    runner = LocalExecutor(workers)
    for outcome in runner.run(square_in_two_phases, jobs, on_phase=lambda *e: told.append(e)):
        # the failing job too: its phases came before it raised
        assert [name for k, name in told if k == outcome.position] == ["first", "second"]
        finished.append(outcome.position)
    assert sorted(finished) == [0, 1, 2, 3, 4] and len(told) == 10


def test_phases_outside_an_executor_or_lost_change_nothing():
    progress.phase("alone")  # no executor: nothing to tell, nothing raised

    def broken(position: int, name: str) -> None:
        raise OSError("queue gone")

    with progress.reporting(7, broken):
        assert square_in_two_phases(4) == 16  # a lost message does not fail the job
    told: list[tuple[int, str]] = []
    with progress.reporting(7, lambda *e: told.append(e)):
        progress.phase("inner")
    progress.phase("after")  # the block ended: told nobody
    assert told == [(7, "inner")]


@pytest.mark.parametrize(("block", "folds"), [("P1-box", 1), ("P1-box", 2), ("P3", 1)])
def test_a_pool_worker_gets_the_pushes_of_this_process(tmp_path, block, folds):
    """Shipped as files and indices, a job's pushes are the ones shipped as datasets.

    Without folds a P1 block's test pushes follow the training ones in one file: a worker
    that read the file from its start would get training pushes under the test's indices.
    """
    exp = blocks.EXPERIMENTS[block]
    preset = presets.Preset(3, 2, ("Stationary",), folds=folds)
    data = collect_block(exp, preset, tmp_path, seed=0, workers=1)
    train, test = (tuple(range(len(data.train))), tuple(range(len(data.test))))
    here = LocalExecutor(workers=1).ship(data, train, test)
    shipped = LocalExecutor(workers=2).ship(data, train, test)
    for mine, theirs in zip(here, shipped, strict=True):
        read = resolve(theirs)
        assert len(read) == len(mine)
        for a, b in zip(mine, read, strict=True):
            np.testing.assert_array_equal(a.object_poses, b.object_poses)
            assert a.seed == b.seed


def report_pid_then_sleep(folder: str, k: int) -> int:
    import os
    import time
    from pathlib import Path

    Path(folder, f"{k}.pid").write_text(str(os.getpid()))
    time.sleep(120)
    return k


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (dead, not yet reaped by its parent) counts as stopped
    with open(f"/proc/{pid}/stat") as fh:
        return fh.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_the_pool_workers_with_the_run(tmp_path):
    """A killed run's workers stop with it instead of running their jobs to the end."""
    import os
    import signal
    import threading
    import time

    from push_envs.processes import interrupt_on_sigterm

    before = signal.getsignal(signal.SIGTERM)
    interrupt_on_sigterm()
    try:
        jobs = [(str(tmp_path), k) for k in range(4)]

        def kill_once_started() -> None:
            while len(list(tmp_path.glob("*.pid"))) < 2:
                time.sleep(0.05)
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=kill_once_started, daemon=True).start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            list(LocalExecutor(2).run(report_pid_then_sleep, jobs))
        pids = [int(p.read_text()) for p in tmp_path.glob("*.pid")]
        assert len(pids) == 2  # the queued jobs never started
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in pids)
        assert time.monotonic() - t0 < 60  # not the jobs' 120 s
    finally:
        signal.signal(signal.SIGTERM, before)


def square_or_die(x: int) -> int:
    import os
    import signal
    import time

    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's out-of-memory killer would
    time.sleep(0.5)
    return x * x


@pytest.mark.skipif(sys.platform == "win32", reason="no SIGKILL")
def test_a_worker_killed_mid_job_fails_that_job_and_the_others_go_on():
    outcomes = list(LocalExecutor(2).run(square_or_die, [(k,) for k in range(5)]))
    assert sorted(o.position for o in outcomes) == [0, 1, 2, 3, 4]  # each once
    by_position = {o.position: o for o in outcomes}
    assert [by_position[k].value for k in (0, 2, 3, 4)] == [0, 4, 9, 16]
    died = by_position[1]
    assert died.value is None and "exit code -9" in str(died.error)
    assert "SIGKILL" in died.trace


@pytest.mark.skipif(sys.platform == "win32", reason="no SIGKILL")
def test_a_ray_worker_killed_mid_job_fails_that_job_and_the_others_go_on():
    ray = pytest.importorskip("ray")
    from evaluation.executors import RayExecutor

    # the workers cannot import this test module: its functions travel by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        outcomes = list(RayExecutor(num_cpus=2).run(square_or_die, [(k,) for k in range(4)]))
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        ray.shutdown()
    by_position = {o.position: o for o in outcomes}
    assert sorted(by_position) == [0, 1, 2, 3]
    assert [by_position[k].value for k in (0, 2, 3)] == [0, 4, 9]
    assert by_position[1].value is None and "WorkerDied" in str(by_position[1].error)
