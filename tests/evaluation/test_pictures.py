"""Predicted-vs-actual picture strips (evaluation.pictures) and coloured ghosts."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from evaluation import pictures
from evaluation.pictures import GHOST_ALPHA, PANEL_SIZE, picture_strip
from push_envs.data import collect
from push_envs.rendering import Camera
from push_envs.scene import PushScene


@pytest.fixture(scope="module")
def test_set():
    return collect("PushBox-v0", 2, seed=0, progress=False)


@pytest.fixture(scope="module")
def truth(test_set):
    return np.stack([ep.object_poses_true for ep in test_set])


def _shifted(truth, dx=0.02):
    poses = truth.copy()
    poses[..., 0] += dx
    return poses


@pytest.fixture
def spy(monkeypatch):
    """Records each push's steps and panels as picture_strip renders them."""
    calls = []
    render_push = pictures._render_push

    def recording(ep, k, predictions, names, steps, camera, size):
        panels = render_push(ep, k, predictions, names, steps, camera, size)
        calls.append({"push": k, "steps": list(steps), "panels": panels})
        return panels

    monkeypatch.setattr(pictures, "_render_push", recording)
    return calls


def test_writes_a_png_with_a_row_per_predictor_and_push(tmp_path, test_set, truth, spy):
    rollouts = {"Stationary": truth[:, :1].repeat(truth.shape[1], 1), "KDE": _shifted(truth)}
    out = picture_strip(test_set, rollouts, tmp_path / "sub" / "strip.png", steps=(0, 150))
    assert out == tmp_path / "sub" / "strip.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = Image.open(out).size
    # 2 columns of 280 px panels plus the row labels; 2 rows of 210 px plus the titles
    assert 2 * PANEL_SIZE[0] + 100 < width < 2 * PANEL_SIZE[0] + 400
    assert 2 * PANEL_SIZE[1] + 100 < height < 2 * PANEL_SIZE[1] + 400
    assert [c["push"] for c in spy] == [0, 1]
    for call in spy:
        assert list(call["panels"]) == ["KDE"]  # Stationary is left out
        for panel in call["panels"]["KDE"]:
            assert isinstance(panel, np.ndarray) and panel.shape == (210, 280, 3)


def test_the_ghost_is_translucent_over_what_it_covers(monkeypatch, test_set, truth):
    ep = test_set[0]
    predictions = {"KDE": _shifted(truth, 0.02)}

    def panel(alpha):
        monkeypatch.setattr(pictures, "GHOST_ALPHA", alpha)
        monkeypatch.setattr(pictures, "OUTLINE_ALPHA", alpha)
        return pictures._render_push(ep, 0, predictions, ["KDE"], [0], None, PANEL_SIZE)

    none, opaque = panel(0.0)["KDE"][0], panel(1.0)["KDE"][0]
    ghosted = panel(GHOST_ALPHA)["KDE"][0]
    covered = np.abs(opaque.astype(int) - none.astype(int)).sum(axis=2)
    assert (covered > 30).sum() > 500  # a 2 cm shifted box covers a good part of the panel
    shown = np.abs(ghosted.astype(int) - none.astype(int)).sum(axis=2)
    ratio = shown[covered > 30] / covered[covered > 30]
    # inside the ghost the picture without it still shows through, at 1 - alpha
    assert np.median(ratio) == pytest.approx(GHOST_ALPHA, abs=0.1)


def test_composite_blends_the_ghost_at_its_alpha():
    base = np.full((9, 9, 3), 200, np.uint8)
    ghost = np.zeros((9, 9, 3), np.uint8)
    ghost[..., 1] = 100
    mask = np.zeros((9, 9), bool)
    mask[2:7, 2:7] = True
    out = pictures._composite(base, ghost, mask)
    assert np.array_equal(out[0, 0], [200, 200, 200])  # outside
    expected = (1 - GHOST_ALPHA) * 200 + GHOST_ALPHA * np.array([0, 100, 0])
    assert np.allclose(out[4, 4], expected, atol=1)  # inside
    assert out[2, 4, 0] < out[4, 4, 0]  # the outline is darker


def test_a_nan_rollout_says_not_renderable(tmp_path, test_set, truth, spy):
    bad = _shifted(truth)
    bad[0, 30:] = np.nan
    out = picture_strip(test_set, {"Bad": bad}, tmp_path / "nan.png", pushes=(0,), steps=(0, 60))
    assert out.is_file()
    panels = spy[0]["panels"]["Bad"]
    assert isinstance(panels[0], np.ndarray)
    assert panels[1] == "NaN pose"


def test_a_scene_that_cannot_be_built_says_not_renderable(
    tmp_path, monkeypatch, test_set, truth, spy
):
    def broken(self, *args, **kwargs):
        raise ValueError("PyBullet could not build the collision shape of 'object x'")

    monkeypatch.setattr(PushScene, "load", broken)
    out = picture_strip(test_set, {"KDE": truth}, tmp_path / "broken.png", steps=(0, 30))
    assert out.is_file()
    for call in spy:
        assert all(p.startswith("PyBullet could not build") for p in call["panels"]["KDE"])


def test_steps_past_the_end_are_clipped_once(tmp_path, test_set, truth, spy):
    n = test_set[0].n_steps
    picture_strip(
        test_set, {"KDE": truth}, tmp_path / "clip.png", pushes=(0, 7), steps=(0, n + 5, n + 50)
    )
    assert [c["push"] for c in spy] == [0]  # a push index past the test set is left out
    assert spy[0]["steps"] == [0, n]


def test_a_given_camera_sets_the_panel_size(test_set, truth):
    camera = Camera(width=240, height=180)
    panels = pictures._render_push(test_set[0], 0, {"KDE": truth}, ["KDE"], [0], camera, (0, 0))
    assert panels["KDE"][0].shape == (180, 240, 3)


def test_nothing_to_draw_raises(tmp_path, test_set, truth):
    with pytest.raises(ValueError, match="rollouts has no predictor to draw"):
        picture_strip(test_set, {}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="Stationary"):
        picture_strip(test_set, {"Stationary": truth}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="steps"):
        picture_strip(test_set, {"KDE": truth}, tmp_path / "x.png", steps=())
    with pytest.raises(ValueError, match="no push"):
        picture_strip(test_set, {"KDE": truth}, tmp_path / "x.png", pushes=(5,))
    assert not (tmp_path / "x.png").exists()


def test_set_ghosts_uses_the_given_colour(test_set):
    ep = test_set[0]
    scene = PushScene()
    try:
        scene.load(ep.obj, ep.object_poses_true[0], ep.finger_poses[0, :3])
        c = scene.client
        known = {scene.object_id, scene.finger_id, *scene.ground_ids}

        def ghost_colours():
            ids = [c.getBodyUniqueId(i) for i in range(c.getNumBodies())]
            return [
                tuple(shape[7]) for b in ids if b not in known for shape in c.getVisualShapeData(b)
            ]

        scene.set_ghosts(ep.object_poses_true[:2], rgba=(0.1, 0.2, 0.9, 0.4))
        colours = ghost_colours()
        assert len(colours) == 2
        assert np.allclose(colours, [(0.1, 0.2, 0.9, 0.4)] * 2)
        scene.set_ghosts(ep.object_poses_true[:1])  # the default colour
        from push_envs.rendering import GHOST_RGBA

        assert np.allclose(ghost_colours(), [GHOST_RGBA])
        scene.set_ghosts(None)
        assert ghost_colours() == []
    finally:
        scene.close()


def test_each_step_is_framed_on_the_true_object(test_set, truth):
    ep = test_set[0]
    travel = np.linalg.norm(ep.object_poses_true[-1, :2] - ep.object_poses_true[0, :2])
    assert travel > 0.05  # the push moves the box: a frame of the whole motion would be wider
    for step in (0, 75, ep.n_steps):
        camera, target = pictures._framing(ep, step, [truth[0, step]], None, PANEL_SIZE)
        # centred between the box and the finger beside it (framed when within 12 cm)
        np.testing.assert_allclose(target[:2], ep.object_poses_true[step, :2], atol=0.06)
        assert camera.distance < 0.45  # the 120 mm box fills much of the 280 x 210 panel


def test_a_ghost_far_off_is_noted_instead_of_framed(tmp_path, test_set, truth, spy):
    far = _shifted(truth, 0.5)
    near = _shifted(truth, 0.02)
    picture_strip(
        test_set, {"Far": far, "Near": near}, tmp_path / "f.png", pushes=(0,), steps=(0, 90)
    )
    panels = spy[0]["panels"]
    for panel in panels["Far"]:
        assert isinstance(panel, pictures.OffFrame) and "50 cm from the truth" in panel.note
    assert all(isinstance(p, np.ndarray) for p in panels["Near"])
    # the far ghost does not widen the frame: the near one's panel is the same as alone
    alone = pictures._render_push(
        test_set[0], 0, {"Near": near}, ["Near"], [0, 90], None, PANEL_SIZE
    )
    for a, b in zip(alone["Near"], panels["Near"], strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_legend_colour_of_an_overlap_is_the_blend_drawn():
    base = np.zeros((9, 9, 3), np.uint8)
    base[:] = np.rint(255 * np.array(pictures.TRUTH_RGB))
    ghost = np.zeros((9, 9, 3), np.uint8)
    ghost[:] = np.rint(255 * np.array(pictures.PREDICTION_RGB))
    mask = np.ones((9, 9), bool)
    drawn = pictures._composite(base, ghost, mask)[4, 4] / 255
    np.testing.assert_allclose(drawn, pictures.OVERLAP_RGB, atol=2 / 255)
