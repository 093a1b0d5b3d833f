"""The world's push simulation: scene pool, content-keyed caches, mesh folders, quiet PyBullet."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from push_envs import meshes, objects
from push_envs import scene as scene_module
from push_envs import simulation as sim
from push_envs.meshes import shape_digest
from push_envs.objects import ObjectSpec
from push_envs.scene import FINGER_TIP_RADIUS, FingerGeometry, PushScene
from push_envs.simulation import (
    check_buildable,
    shared_scene,
    simulate_push,
    simulate_rollout,
)
from push_envs.terrain import Terrain

BOX = objects.get("box")
ROOT = Path(__file__).resolve().parents[2]


def _push(n: int = 40) -> np.ndarray:
    """A straight push ``(n, 7)`` of the box's -x face from 5 cm away, 3 cm high."""
    finger = np.tile([0.0, 0.0, 0.03, 0, 0, 0, 1.0], (n, 1))
    x_face = -BOX.half_extents[0] - FINGER_TIP_RADIUS
    finger[:, 0] = np.linspace(x_face - 0.05, x_face + 0.04, n)
    return finger


def _run(args: list[str], tmp: Path, **kwargs) -> subprocess.CompletedProcess:
    """``python args`` from the repo root with its own empty temp folder ``tmp``."""
    env = {**os.environ, "TMPDIR": str(tmp)}
    env.pop(meshes.MESH_FOLDER_ENV, None)  # a process tree of its own
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        **kwargs,
    )


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("push_envs_*"))


# --------------------------------------------------------------------- the tip radius
def test_one_finger_tip_radius():
    import inspect

    from push_envs.cone import sample_cone_push

    assert FINGER_TIP_RADIUS == FingerGeometry().tip_radius == 0.015
    default = inspect.signature(sample_cone_push).parameters["tip_radius"].default
    assert default == FINGER_TIP_RADIUS
    assert inspect.signature(sim.approach_step).parameters["tip_radius"].default == default


# --------------------------------------------------------------------- the scene pool
def test_shared_scene_is_one_per_terrain_and_solver_setting():
    flat = shared_scene("flat", 20)
    assert shared_scene(Terrain("flat"), 20) is flat  # Terrain hashes by its content (name)
    assert hash(Terrain("flat")) == hash(Terrain("flat")) and Terrain("flat") == Terrain("flat")
    assert shared_scene("flat", 10) is not flat
    uneven = shared_scene("uneven")
    assert uneven is not flat and uneven.terrain == Terrain("uneven")
    assert uneven.solver_iterations == 20
    closed = shared_scene("flat", 7)
    closed.close()
    reopened = shared_scene("flat", 7)
    assert closed.closed and not reopened.closed and shared_scene("flat", 7) is reopened


def test_a_shared_scene_simulates_bitwise_as_a_fresh_one():
    finger = _push()
    physical = scene_module.PhysicalObject(com_offset=(0.003, -0.002, 0.0), friction=0.4)
    shared = shared_scene("flat")
    simulate_rollout(shared, objects.get("cylinder"), objects.get("cylinder").rest_pose(), finger)
    fresh = PushScene(Terrain("flat"))
    try:
        expected = simulate_rollout(fresh, BOX, BOX.rest_pose(), finger, physical)
    finally:
        fresh.close()
    got = simulate_rollout(shared, BOX, BOX.rest_pose(), finger, physical)
    np.testing.assert_array_equal(got, expected)
    assert np.linalg.norm(got[-1, :2] - got[0, :2]) > 0.01  # it was pushed


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_a_forked_child_starts_with_an_empty_pool():
    parent = shared_scene("flat")
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report, then leave without running the parent's atexit
        try:
            child = shared_scene("flat")
            out = simulate_push(child, BOX, BOX.rest_pose(), _push(10))
            ok = child is not parent and np.all(np.isfinite(out))
            os.write(write, b"ok" if ok else b"no")
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as fh:
        answer = fh.read()
    os.waitpid(pid, 0)
    assert answer == b"ok"
    assert shared_scene("flat") is parent and parent.client is not None  # untouched


# --------------------------------------------------------------------- content keys
def test_shapes_and_buildable_memo_are_keyed_by_content(monkeypatch):
    twin = ObjectSpec.from_arrays(BOX.to_arrays())  # another object, the same content
    assert twin is not BOX and shape_digest(twin.parts) == shape_digest(BOX.parts)
    assert shape_digest(objects.get("cylinder").parts) != shape_digest(BOX.parts)
    bigger = ObjectSpec.from_parts("box", [p.vertices * 1.01 for p in BOX.parts], mass=BOX.mass)
    assert shape_digest(bigger.parts) != shape_digest(BOX.parts)

    scene = shared_scene("flat")
    check_buildable(BOX, scene)
    loads = []
    load = scene.load
    monkeypatch.setattr(scene, "load", lambda *a, **k: loads.append(a[0]) or load(*a, **k))
    assert check_buildable(twin, scene) is twin
    assert loads == []  # the same content was built already: no trial load
    sticky = ObjectSpec(BOX.name, BOX.parts, mass=BOX.mass, friction=0.0)  # same shapes
    with pytest.raises(ValueError, match=r"cannot build object 'box'.*friction must be positive"):
        check_buildable(sticky, scene)
    assert loads == [sticky]


def test_mesh_files_are_named_by_content_and_written_whole():
    scene = shared_scene("uneven")
    scene.load(BOX, BOX.rest_pose(), [0.3, 0.0, 0.03])
    folder = meshes.mesh_folder()
    names = {p.name for p in folder.iterdir()}
    for part in (*BOX.parts, *Terrain("uneven").parts):
        assert f"{meshes._part_digest(part)}.obj" in names
    assert not [n for n in names if n.endswith(".tmp")]
    assert folder.name.startswith("push_envs_") and folder.parent == Path(tempfile.gettempdir())


# --------------------------------------------------------------------- mesh folder lifetime
_WORKERS_SCRIPT = """
import glob, json, multiprocessing as mp, os, signal, sys, tempfile

def folders():
    return sorted(glob.glob(os.path.join(tempfile.gettempdir(), "push_envs_*")))

def build(terrain):
    from push_envs import objects
    from push_envs.simulation import shared_scene
    scene = shared_scene(terrain)
    scene.load(objects.get("lflap"), objects.get("lflap").rest_pose(), [0.3, 0.0, 0.03])
    return os.getpid()

def build_and_die():
    build("uneven")
    os.kill(os.getpid(), signal.SIGKILL)

if __name__ == "__main__":
    method = sys.argv[1]
    import push_envs.meshes
    if method == "spawn":  # spawned children find the folder through the environment
        push_envs.meshes.mesh_folder()
    ctx = mp.get_context(method)
    pool = ctx.Pool(2)
    pids = pool.map(build, ["uneven"] * 4)
    pool.terminate()  # SIGTERM: the workers end without their exit handlers
    pool.join()
    killed = ctx.Process(target=build_and_die)
    killed.start()
    killed.join()
    files = os.listdir(folders()[0]) if folders() else []
    print(json.dumps({"folders": len(folders()), "files": len(files), "pids": len(set(pids)),
                      "killed": killed.exitcode}))
"""


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_workers_ending_abruptly_leave_no_mesh_folder(method, tmp_path):
    if method not in __import__("multiprocessing").get_all_start_methods():
        pytest.skip(f"no {method} start method here")
    script = tmp_path / "workers.py"
    script.write_text(textwrap.dedent(_WORKERS_SCRIPT))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    done = _run([str(script), method], tmp)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    # while the parent ran, its one folder held what the workers wrote (the parent built
    # nothing: the L-flap's 2 parts and the uneven terrain's 4 pieces are theirs)
    assert report["folders"] == 1 and report["files"] == 6, report
    assert report["killed"] == -9
    assert _leftovers(tmp) == []  # and it went with the parent


# --------------------------------------------------------------------- quiet PyBullet
def test_creating_a_scene_prints_nothing(capfd):
    capfd.readouterr()
    scene = PushScene(Terrain("uneven"))
    scene.load(BOX, BOX.rest_pose(), [0.3, 0.0, 0.03])
    scene.close()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize(
    "args",
    [
        ["-m", "push_envs", "--help"],
        ["-m", "evaluation", "run", "--help"],
        ["-c", "from push_envs.scene import PushScene; PushScene(); PushScene(); print('done')"],
    ],
    ids=["push_envs", "evaluation", "scenes"],
)
def test_no_pybullet_banner_on_the_command_line(args, tmp_path):
    done = _run(args, tmp_path)
    assert done.returncode == 0, done.stderr
    for stream in (done.stdout, done.stderr):
        assert "argv[0]=" not in stream and "pybullet build time" not in stream, stream
    assert _leftovers(tmp_path) == []
