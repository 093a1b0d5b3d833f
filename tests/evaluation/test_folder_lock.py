"""One run at a time in a results folder (evaluation.folder_lock)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import threading
import time

import pytest

from evaluation.folder_lock import LOCK_NAME, holding

fcntl = pytest.importorskip("fcntl")


def test_a_second_holder_waits_and_is_told_whom_for(tmp_path):
    said: list[str] = []
    entered = threading.Event()

    def second() -> None:
        with holding(tmp_path, said.append):
            entered.set()

    with holding(tmp_path, what="the tiny preset's P1-box"):
        assert f"pid {os.getpid()}" in (tmp_path / LOCK_NAME).read_text()
        thread = threading.Thread(target=second)
        thread.start()
        time.sleep(0.5)
        assert not entered.is_set()  # it waits while the first holds the folder
        assert len(said) == 1 and f"pid {os.getpid()}" in said[0] and "waiting" in said[0]
        assert "running the tiny preset's P1-box" in said[0]  # what it waits for
    thread.join(timeout=10)
    assert entered.is_set()


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    code = (
        f"import os, signal, sys; sys.path.insert(0, {os.getcwd()!r}); "
        "from evaluation.folder_lock import holding\n"
        f"with holding({str(tmp_path)!r}):\n    os.kill(os.getpid(), signal.SIGKILL)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == -9
    said: list[str] = []
    with holding(tmp_path, said.append):
        pass
    assert said == []  # taken at once


def test_two_runs_into_one_folder_both_finish_with_one_runs_table(tmp_path):
    args = ["--preset", "tiny", "--experiments", "P1-box", "--models", "Stationary", "oracle"]
    cmd = [sys.executable, "-m", "evaluation", "run", *args]
    both = [
        subprocess.Popen(
            [*cmd, "--out", str(tmp_path / "shared")],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(2)
    ]
    logs = [p.communicate(timeout=600)[0] for p in both]
    assert [p.returncode for p in both] == [0, 0], logs
    assert sum("waiting for the run holding" in log for log in logs) == 1
    assert sum("running the tiny preset's P1-box for Stationary, oracle" in g for g in logs) == 1
    alone = subprocess.run([*cmd, "--out", str(tmp_path / "alone")], capture_output=True)
    assert alone.returncode == 0

    def table(out: str) -> list[list[str]]:
        with open(tmp_path / out / "tiny" / "table.csv", newline="") as fh:
            return [row[:-1] for row in csv.reader(fh)]  # every column but the seconds

    shared, single = table("shared"), table("alone")
    assert shared == single
