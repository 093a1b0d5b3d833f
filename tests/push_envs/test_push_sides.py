"""The paper's sides of an L: forward pushes tip it or slide it, backward ones never tip it.

Also what the side names resolve to, what is refused, and that the other objects' pushes
are the ones collected before the sides had names.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from push_envs import objects
from push_envs.__main__ import main
from push_envs.cone import default_side, object_side
from push_envs.data import PushContext, PushDataset, PushEpisode, collect
from push_envs.data.outcomes import TIP_ANGLE, push_outcomes, summarise
from push_envs.env import push_env_of
from push_envs.scene import FINGER_TIP_RADIUS

POLYFLAP = "PushPolyflap-v0"
TIP_BAND = (0.25, 0.60)


# ---------------------------------------------------------------------- the names
@pytest.mark.parametrize("name", ["polyflap", "lflap"])
def test_an_l_is_pushed_forward_from_its_base_side(name: str) -> None:
    obj = objects.get(name)
    assert obj.forward_side == "back"  # from +x, over the base onto the upright
    assert object_side(obj, "forward") == "back"
    assert object_side(obj, "backward") == "front"
    assert object_side(obj, "front") == "front" and object_side(obj, "any") == "any"
    assert default_side(obj) == "forward"


def test_a_forward_push_comes_over_the_base_onto_the_upright() -> None:
    env = gym.make(f"push_envs/{POLYFLAP}")
    env.reset(seed=3)
    base = push_env_of(env)
    push = base.push
    env.close()
    assert base.push_side == "forward" and push.side == "back"
    upright_inner_face = base.start_pose[0] + base.obj.vertices[:, 0].min() + 0.004
    assert push.start[0] - FINGER_TIP_RADIUS > upright_inner_face  # on the base side
    assert push.direction[0] < -0.9  # towards the upright
    assert push.start[2] - FINGER_TIP_RADIUS > 0.004  # above the 4 mm base plate


@pytest.mark.parametrize("name", ["box", "cylinder", "double_cylinder"])
def test_forward_is_refused_for_an_object_without_a_forward_side(name: str) -> None:
    obj = objects.get(name)
    assert obj.forward_side is None and default_side(obj) == "front"
    for side in ("forward", "backward"):
        with pytest.raises(ValueError, match=r"has no forward side.*\['polyflap', 'lflap'\]"):
            object_side(obj, side)
    env_id = {"box": "PushBox-v0", "cylinder": "PushCylinder-v0"}.get(name)
    if env_id is not None:  # refused when the env is made, before any push
        with pytest.raises(ValueError, match="has no forward side"):
            gym.make(f"push_envs/{env_id}", push_side="forward")


def test_an_unknown_side_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown push_side 'top'.*'forward', 'backward'"):
        object_side(objects.get("polyflap"), "top")
    with pytest.raises(ValueError, match="forward_side='up'"):
        objects.ObjectSpec("plate", objects.get("box").parts, mass=0.1, forward_side="up")


def test_the_forward_side_is_stored_with_the_object() -> None:
    polyflap = objects.get("polyflap")
    again = objects.ObjectSpec.from_arrays(polyflap.to_arrays())
    assert again.forward_side == "back"
    # the other objects' stored descriptions are as they were before the sides had names
    assert "forward_side" not in str(objects.get("box").to_arrays()["meta"])


# ---------------------------------------------------------------------- what they do
def test_push_outcomes_measure_tilt_slide_and_depth() -> None:
    obj = objects.get("box")
    start = obj.rest_pose()
    tilted = start.copy()
    tilted[:2] += [0.03, 0.04]
    tilted[3:] = Rotation.from_euler("y", 45, degrees=True).as_quat()
    poses = np.stack([start, start, tilted])
    # the tip centre 10 mm from the box's -x face, then 2 mm into it
    finger = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (3, 1))
    finger[:, :3] = [[-0.055, 0, 0.06], [-0.043, 0, 0.06], [-0.1, 0, 0.06]]
    episode = PushEpisode(finger, poses, poses, [False, True, False], PushContext(obj))
    outcomes = push_outcomes(PushDataset((episode,)))
    assert outcomes.tilt[0] == pytest.approx(45.0)
    assert outcomes.slide[0] == pytest.approx(0.05)
    assert outcomes.depth[0] == pytest.approx(0.002, abs=1e-9)
    assert outcomes.touched[0] and outcomes.tipped()[0] and not outcomes.tipped(50.0)[0]
    figures = summarise(outcomes)
    assert figures["tipped"] == 1.0 and figures["worst_depth_mm"] == pytest.approx(2.0)


def _outcomes(reality: str, side: str, n: int, seed: int = 0):
    dataset = collect(POLYFLAP, n, seed, progress=False, reality=reality, push_side=side)
    return push_outcomes(dataset), dataset


@pytest.mark.parametrize("reality", ["ideal", "realistic"])
def test_forward_pushes_tip_the_polyflap_or_slide_it(reality: str) -> None:
    """On 60 seeded pushes: within the band (two standard errors of 60 pushes wide)."""
    outcomes, dataset = _outcomes(reality, "forward", 60)
    tipped = outcomes.tipped()
    share = tipped.mean()
    se = np.sqrt(share * (1 - share) / len(tipped))
    assert TIP_BAND[0] - 2 * se <= share <= TIP_BAND[1] + 2 * se, share
    # a push tips the L about its corner when it meets the upright high, else slides it
    heights = np.array([ep.push.target[2] for ep in dataset])
    assert np.median(heights[tipped]) > np.median(heights[~tipped]) + 0.01
    assert np.median(outcomes.slide[~tipped]) > 0.01  # the others move it
    assert outcomes.touched.all() and outcomes.depth.max() <= 0.5e-3


@pytest.mark.parametrize("reality", ["ideal", "realistic"])
def test_backward_pushes_never_tip_the_polyflap(reality: str) -> None:
    outcomes, _ = _outcomes(reality, "backward", 30)
    assert outcomes.tilt.max() < 10.0
    assert outcomes.touched.all() and outcomes.depth.max() <= 0.5e-3


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tip_band_over_200_pushes_per_side(seed: int) -> None:
    """The design notes' figures: ``python -m push_envs outcomes PushPolyflap-v0 --seed k``.

    Both worlds are inside the band on every seed.
    """
    realistic, _ = _outcomes("realistic", "forward", 200, seed)
    assert TIP_BAND[0] <= realistic.tipped(TIP_ANGLE).mean() <= TIP_BAND[1]
    ideal, _ = _outcomes("ideal", "forward", 200, seed)
    assert TIP_BAND[0] <= ideal.tipped(TIP_ANGLE).mean() <= TIP_BAND[1]
    for reality in ("ideal", "realistic"):
        backward, _ = _outcomes(reality, "backward", 200, seed)
        assert not backward.tipped().any()
        assert backward.touched.all() and backward.depth.max() <= 0.5e-3
    for outcomes in (realistic, ideal):
        assert outcomes.touched.all() and outcomes.depth.max() <= 0.5e-3


# Final observed poses of pushes 0 and 1 (collection seed 0), recorded before the
# polyflap's sides had names: the other objects' data must not change.
_BEFORE = {
    ("PushBox-v0", "ideal"): [
        [0.11241629, 0.014942788, 0.060188767, -6.0397e-05, 4.14e-07, 0.610395014, 0.792097151],
        [0.169683635, 0.035781965, 0.060191676, -6.866e-06, 0.00011467, 0.549388051, 0.835567355],
    ],
    ("PushBox-v0", "realistic"): [
        [
            0.215484746,
            0.003710209,
            0.058355025,
            0.004385065,
            -0.003330008,
            0.570654435,
            0.821171844,
        ],
        [
            0.246547857,
            -0.022796016,
            0.063219648,
            -0.003700129,
            0.001604889,
            0.006556598,
            0.999970372,
        ],
    ],
    ("PushCylinder-v0", "realistic"): [
        [0.11503686, 0.030094335, 0.048359825, 0.003550069, -0.004046054, 0.719404272, 0.694570745],
        [
            0.201003262,
            0.043428861,
            0.053222954,
            -0.000552654,
            0.004035609,
            0.850186024,
            0.526466649,
        ],
    ],
    ("PushDoubleCylinder-v0", "realistic"): [
        [0.149742104, 0.00509872, 0.048360309, 0.003530186, -0.004101563, 0.727792045, 0.685776533],
        [
            0.233741531,
            -0.01907617,
            0.053224422,
            -0.003974518,
            0.000874878,
            -0.18900592,
            0.981967515,
        ],
    ],
    ("PushLFlap-v0", "realistic"): [  # collected with push_side="front"
        [
            0.250966393,
            -0.026011272,
            0.014273991,
            0.005237034,
            -0.001450838,
            0.226146056,
            0.974078246,
        ],
        [
            0.234187001,
            -0.045133862,
            0.019140253,
            -0.004083855,
            0.00021739,
            -0.34613107,
            0.938177252,
        ],
    ],
}


@pytest.mark.parametrize(("env_id", "reality"), list(_BEFORE))
def test_the_other_objects_pushes_are_unchanged(env_id: str, reality: str) -> None:
    kwargs = {"push_side": "front"} if env_id == "PushLFlap-v0" else {}
    dataset = collect(env_id, 2, 0, progress=False, reality=reality, **kwargs)
    final = np.array([ep.object_poses[-1] for ep in dataset])
    np.testing.assert_allclose(final, _BEFORE[env_id, reality], rtol=0, atol=2e-9)


# ---------------------------------------------------------------------- stale files
def test_a_file_of_an_earlier_polyflap_is_refused(tmp_path: Path) -> None:
    """Pushes of the L before its friction changed are not resumed or read as today's."""
    path = tmp_path / "pool.h5"
    collect(POLYFLAP, 2, 0, path=path, progress=False)
    with h5py.File(path, "a") as f:
        meta = f["contexts/0/object/meta"]
        text = meta[()].decode().replace('"friction": 0.5', '"friction": 0.3125')
        del f["contexts/0/object/meta"]
        f["contexts/0/object"].create_dataset("meta", data=text)
    for n in (2, 3):  # neither read back nor extended
        with pytest.raises(ValueError, match="changed since the file was written: delete it"):
            collect(POLYFLAP, n, 0, path=path, progress=False)


# ---------------------------------------------------------------------- the command line
def test_the_outcomes_command_prints_each_side(capsys) -> None:
    args = ["outcomes", POLYFLAP, "--pushes", "3", "--workers", "1", "--realities", "ideal"]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "polyflap: 3 pushes per side and world, collection seed 0"
    assert [line.split()[:2] for line in lines[2:]] == [
        ["ideal", "forward"],
        ["ideal", "backward"],
    ]


def test_the_commands_refuse_forward_for_a_box(tmp_path: Path, capsys) -> None:
    out = tmp_path / "b.h5"
    collect_args = ["collect", "PushBox-v0", "--pushes", "1", "--out", str(out)]
    for args in (
        [*collect_args, "--push-side", "forward"],
        ["outcomes", "PushBox-v0", "--pushes", "1", "--sides", "backward"],
    ):
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "has no forward side" in err[0] and "'polyflap'" in err[0]
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["PushBogus-v0"],
            "unknown env id 'PushBogus-v0'; push envs: ['push_envs/PushPolyflap-v0'",
        ),
        ([POLYFLAP, "--pushes", "0"], "n_pushes"),
    ],
)
def test_the_outcomes_command_refuses_bad_arguments_in_one_line(args, message, capsys) -> None:
    assert main(["outcomes", *args]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and captured.out == ""
