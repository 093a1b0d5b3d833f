"""The executors (evaluation.executors): outcomes, errors, one numba thread per job."""

from __future__ import annotations

import subprocess
import sys

import pytest

from evaluation.executors import LocalExecutor, make_executor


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
