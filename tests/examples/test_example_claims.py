"""The figures the examples' docstrings state, run with the seeds and sizes they state.

Slow (one to three minutes each): ``pytest -m slow tests/examples``.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _run(script: str, *args: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


@pytest.mark.slow
def test_plan_to_goal_seed_0_brings_the_box_within_3_cm(tmp_path):
    out = _run("plan_to_goal.py", cwd=tmp_path)
    start = re.search(r"start distance ([\d.]+) cm", out)
    end = re.search(r"result: .*final distance ([\d.]+) cm, yaw error (\d+) deg", out)
    assert start and end, out[-2000:]
    assert float(start.group(1)) == pytest.approx(17.7, abs=0.05)
    assert float(end.group(1)) <= 3.0 and int(end.group(2)) <= 15


@pytest.mark.slow
def test_sb3_goal_push_learns_to_reach_about_half_the_goals(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = _run("sb3_goal_push.py", "--out", str(tmp_path), cwd=tmp_path)
    before = re.search(r"evaluation before training: success rate (\d+)%", out)
    after = re.search(r"^evaluation: success rate (\d+)% .* ([\d.]+) cm at the end", out, re.M)
    assert before and after, out[-2000:]
    assert int(before.group(1)) == 0
    assert 40 <= int(after.group(1)) <= 70 and float(after.group(2)) <= 2.5
