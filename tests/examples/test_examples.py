"""Every example in ``examples/`` runs to the end with tiny arguments."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]  # the repository
EXAMPLES = ROOT / "examples"

# per example: its tiny arguments ("{out}": a tmp folder), a line its output must contain
# and the files it must write into {out}
CASES: dict[str, tuple[str, str, list[str]]] = {
    "collect_box.py": ("--pushes 1", "push 0: height", []),
    "polyflap_sides.py": (
        "--pushes 2 --out {out}",
        "backward pushes (realistic world): 0 of 2 tip the L",
        ["polyflap_sides.png"],
    ),
    "sb3_goal_push.py": (
        "--timesteps 64 --episode-steps 16 --eval-episodes 2 --out {out}",
        "evaluation: success rate",
        ["sb3_goal_push.png"],
    ),
    "learn_by_planning.py": (
        "--pushes 3 --rounds 1 --episodes-per-round 1 --heldout 1 --steps 3 --horizon 4 "
        "--candidates 8 --model KDEF-GAq --out {out}/loop",
        "round 1: 4 training pushes, 0 of 1 held-out goals reached",
        [],
    ),
    "outside_planner.py": (
        "--pushes 3 --steps 2",
        "dynamics against predict_rollout over a 150-step push: 0.0e+00 m",
        [],
    ),
    "plan_to_goal.py": (
        "--pushes 3 --steps 3 --horizon 4 --candidates 8",
        "result: no success after 3 steps with MPPI on KDEF-GAq",
        [],
    ),
    "plan_to_goal.py --planner cem": (
        "--pushes 3 --steps 2 --horizon 4 --candidates 8 --planner cem",
        "result: no success after 2 steps with CEM on KDEF-GAq",
        [],
    ),
}


def test_every_example_has_a_case():
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    covered = {name.split()[0] for name in CASES}
    assert scripts == covered, f"give every example a case in CASES: {sorted(scripts ^ covered)}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_example_runs(case, tmp_path):
    args, expected, outputs = CASES[case]
    script = EXAMPLES / case.split()[0]
    argv = [a.replace("{out}", str(tmp_path)) for a in args.split()]
    result = subprocess.run(
        [sys.executable, str(script), *argv],
        cwd=tmp_path,  # a default output folder would land here, not in the repo
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert expected in result.stdout, result.stdout[-3000:]
    for name in outputs:
        path = tmp_path / name
        assert path.is_file(), f"{case} did not write {name}"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_sb3_example_says_what_to_install_without_torch():
    hide = (
        "import runpy, sys; sys.modules['torch'] = None; sys.argv = ['x', '--help']; "
        f"runpy.run_path({str(EXAMPLES / 'sb3_goal_push.py')!r}, run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", hide], capture_output=True, text=True)
    assert done.returncode == 1
    assert "needs stable-baselines3 and torch" in done.stderr
    assert 'pip install -e ".[rl]"' in done.stderr and "Traceback" not in done.stderr
