"""Predicted-vs-actual picture strips of test pushes (the paper's Figs. 13, 15 and 17).

:func:`picture_strip` draws one figure: for each of a few test pushes, one row per
predictor and one column per time step. Each panel shows the true object at that step
(solid, the scene's orange), the finger (blue) and the predictor's pose at that step as
a translucent green ghost with a darker outline. Each step's camera frames the true
object and the ghosts near it at that step; a ghost farther off says how far, instead.

TinyRenderer draws every visual shape opaque (a colour's alpha only hides a shape when
it is 0), so the translucency is composited here: each panel is rendered once without
the ghost and once with an opaque ghost, and the ghost's pixels (found through the
segmentation mask, so the true object and the finger still hide the ghost where they are
in front of it) are blended over the picture without it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from push_envs.data import PushDataset, PushEpisode
from push_envs.rendering import GHOST_ALPHA, OUTLINE_ALPHA, Camera, blend
from push_envs.scene import CONTROL_HZ, FINGER_RGBA, OBJECT_RGBA, PushScene
from push_envs.terrain import get_terrain

__all__ = [
    "FINGER_RGB",
    "GHOST_ALPHA",
    "OVERLAP_RGB",
    "PREDICTION_RGB",
    "TRUTH_RGB",
    "picture_strip",
]

TRUTH_RGB = OBJECT_RGBA[:3]
"""Colour of the true object: the scene's own object colour."""
FINGER_RGB = FINGER_RGBA[:3]
"""Colour of the finger: the scene's own finger colour."""
PREDICTION_RGB = (0.1, 0.8, 0.25)
"""Colour of a predicted pose (the ghost)."""
OVERLAP_RGB: tuple[float, float, float] = (
    (1 - GHOST_ALPHA) * TRUTH_RGB[0] + GHOST_ALPHA * PREDICTION_RGB[0],
    (1 - GHOST_ALPHA) * TRUTH_RGB[1] + GHOST_ALPHA * PREDICTION_RGB[1],
    (1 - GHOST_ALPHA) * TRUTH_RGB[2] + GHOST_ALPHA * PREDICTION_RGB[2],
)
"""Colour where a ghost covers the true object (the two blended)."""

DPI = 110
PANEL_SIZE = (280, 210)  # pixels of one rendered panel (shown 1:1 at DPI)
_SKIPPED = frozenset({"Stationary"})
_DEPTH_TOLERANCE = 0.004  # m: a ghost this close behind the true object still shows
_MAX_FRAMED = 0.25  # m: a ghost farther than this from the true object is left out of the frame
_FINGER_FRAMED = 0.12  # m: the finger is framed when this close to the true object


def picture_strip(
    test: PushDataset,
    rollouts: Mapping[str, NDArray[np.float64]],
    path: str | Path,
    *,
    pushes: Sequence[int] = (0, 1),
    steps: Sequence[int] = (0, 30, 60, 90, 120, 150),
    title: str | None = None,
    camera: Camera | None = None,
) -> Path:
    """Render predicted-vs-true object poses of test pushes into one PNG.

    One block of rows per push in ``pushes`` (indices past the end of ``test`` are
    left out), one row per predictor of ``rollouts`` (``"Stationary"`` left out), one
    column per step of ``steps`` (steps past a push's end are clipped to its last step;
    a step already shown is not repeated). A panel whose predicted pose is missing, not
    finite, or whose scene cannot be built says "not renderable" instead.

    Args:
        test: the test pushes.
        rollouts: predictor label -> ``(K, T+1, 7)`` predicted object poses of the ``K``
            test pushes (the order of ``test``).
        path: the PNG file to write (its folder is created).
        pushes: indices of the pushes to draw.
        steps: time steps to draw (15 per second).
        title: the figure's title (default: names the object).
        camera: size and viewing angles of the panels; by default a 280 x 210 pixel
            camera whose distance frames, at each step, the true object, the ghosts
            within 25 cm of it and the finger when near. A given camera keeps its
            distance; its target is always the centre of what it frames.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: if ``rollouts`` has no predictor to draw, ``steps`` is empty or
            negative, or no index of ``pushes`` is inside ``test``.
    """
    from matplotlib.figure import Figure  # the Agg canvas: no pyplot, no global backend
    from matplotlib.patches import Patch

    names = [n for n in rollouts if n not in _SKIPPED]
    if not names:
        raise ValueError(
            "rollouts has no predictor to draw"
            + (f" (only {sorted(rollouts)}, which are left out)" if rollouts else " (empty)")
        )
    if not len(steps) or min(steps) < 0:
        raise ValueError(f"steps must be a non-empty sequence of non-negative ints, got {steps}")
    chosen = [int(k) for k in pushes if 0 <= int(k) < len(test)]
    if not chosen:
        raise ValueError(f"no push of {list(pushes)} is in the test set of {len(test)} pushes")
    predictions = {name: np.asarray(rollouts[name], dtype=np.float64) for name in names}

    width, height = (camera.width, camera.height) if camera else PANEL_SIZE
    n_cols = len(steps)
    label_in, title_in, block_title_in = 1.5, 0.9, 0.35
    panel_in = (width / DPI, height / DPI)
    block_heights = [len(names) * (panel_in[1] + 0.3) + block_title_in for _ in chosen]
    fig = Figure(
        figsize=(label_in + n_cols * (panel_in[0] + 0.08), title_in + sum(block_heights)),
        dpi=DPI,
    )
    subfigures = fig.subfigures(
        len(chosen) + 1, 1, height_ratios=[title_in, *block_heights], squeeze=False
    )[:, 0]
    header, blocks = subfigures[0], subfigures[1:]
    header.suptitle(
        title or f"Predicted vs true poses: {test[chosen[0]].obj.name}",
        fontsize=12,
        y=1.0 - 0.1 / title_in,
        va="top",
    )
    header.legend(
        handles=[
            Patch(facecolor=TRUTH_RGB, edgecolor="black", label="truth (solid)"),
            Patch(
                facecolor=(*PREDICTION_RGB, GHOST_ALPHA),
                edgecolor=(*PREDICTION_RGB, OUTLINE_ALPHA),
                label="prediction (translucent ghost)",
            ),
            Patch(facecolor=OVERLAP_RGB, edgecolor="black", label="prediction over truth"),
            Patch(facecolor=FINGER_RGB, edgecolor="black", label="finger"),
        ],
        loc="lower center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=4,
        fontsize=10,
        frameon=False,
    )
    for block, k in enumerate(chosen):
        ep = test[k]
        shown = _clipped_steps(steps, ep.n_steps)
        panels = _render_push(ep, k, predictions, names, shown, camera, (width, height))
        sub = blocks[block]
        sub.suptitle(
            f"Test push {k} ({ep.n_steps} steps, {ep.n_steps / CONTROL_HZ:.1f} s)",
            fontsize=11,
            fontweight="bold",
            y=1.0 - 0.04 / block_heights[block],
            va="top",
        )
        sub_h = block_heights[block]
        axes = sub.subplots(
            len(names),
            n_cols,
            squeeze=False,
            gridspec_kw={
                "left": label_in / fig.get_figwidth(),
                "right": 0.995,
                "top": 1.0 - (block_title_in + 0.22) / sub_h,
                "bottom": 0.02 / sub_h,
                "wspace": 0.03,
                "hspace": 0.3 / panel_in[1],
            },
        )
        for row, name in enumerate(names):
            for col in range(n_cols):
                ax = axes[row, col]
                ax.set_xticks([])
                ax.set_yticks([])
                if col >= len(shown):
                    ax.set_axis_off()
                    continue
                if row == 0:
                    step = shown[col]
                    end = " (end)" if step == ep.n_steps and step not in steps else ""
                    ax.set_title(f"step {step}{end}, t = {step / CONTROL_HZ:.1f} s", fontsize=9)
                if col == 0:
                    ax.set_ylabel(
                        f"{name}\n(push {k})",
                        rotation=0,
                        ha="right",
                        va="center",
                        fontsize=9,
                        labelpad=6,
                    )
                panel = panels[name][col]
                if isinstance(panel, str):
                    ax.set_facecolor("0.93")
                    ax.set_xlim(0, width)
                    ax.set_ylim(height, 0)
                    ax.text(
                        0.5,
                        0.5,
                        f"not renderable\n({panel})",
                        ha="center",
                        va="center",
                        fontsize=8,
                        color="0.3",
                        transform=ax.transAxes,
                        wrap=True,
                    )
                elif isinstance(panel, OffFrame):
                    ax.imshow(panel.image, interpolation="nearest")
                    ax.text(
                        0.5,
                        0.08,
                        panel.note,
                        ha="center",
                        va="bottom",
                        fontsize=8,
                        color="0.15",
                        transform=ax.transAxes,
                        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
                    )
                else:
                    ax.imshow(panel, interpolation="nearest")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out


def _clipped_steps(steps: Sequence[int], n_steps: int) -> list[int]:
    """``steps`` clipped to ``[0, n_steps]``, in order, each once."""
    shown: list[int] = []
    for s in steps:
        s = min(int(s), n_steps)
        if s not in shown:
            shown.append(s)
    return shown


def _predicted_pose(poses: NDArray[np.float64], k: int, step: int) -> NDArray[np.float64] | str:
    """Pose ``(7,)`` of push ``k`` at ``step`` from ``(K, T+1, 7)`` poses, or why not."""
    if poses.ndim != 3 or poses.shape[-1] != 7:
        return f"poses of shape {poses.shape}"
    if k >= poses.shape[0] or step >= poses.shape[1]:
        return "no prediction"
    pose = poses[k, step]
    if not np.all(np.isfinite(pose)):
        return "NaN pose"
    if not np.linalg.norm(pose[3:]) > 1e-9:
        return "zero quaternion"
    return pose


def _framing(
    ep: PushEpisode,
    step: int,
    predicted: list[NDArray[np.float64]],
    camera: Camera | None,
    size: tuple[int, int],
) -> tuple[Camera, NDArray[np.float64]]:
    """Step ``step``'s camera and target: the true object, near ghosts and a near finger."""
    true = ep.object_poses_true[step, :3]
    finger = ep.finger_poses[step, :3]
    points = [true[None]]
    if np.linalg.norm(finger[:2] - true[:2]) < _FINGER_FRAMED:
        points.append(finger[None])
    points += [p[None, :3] for p in predicted if _off_frame(p, true) is None]
    xyz = np.concatenate(points)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    target = (lo + hi) / 2
    target[2] = float(true[2])
    if camera is not None:
        return camera, target
    vertices = np.asarray(ep.obj.mesh.vertices)
    radius = float(np.max(np.linalg.norm(vertices, axis=1))) if len(vertices) else 0.05
    reach = float(np.linalg.norm(hi[:2] - lo[:2])) / 2 + radius
    # what is framed runs mostly across the picture: fit it to 80 % of the width
    half_width = np.tan(np.radians(Camera.fov) / 2) * size[0] / size[1]
    distance = float(np.clip(reach / (0.8 * half_width), 0.15, 1.6))
    return replace(Camera(), width=size[0], height=size[1], distance=distance), target


class OffFrame(NamedTuple):
    """A panel whose ghost is left out of the frame: the picture without it, and why."""

    image: NDArray[np.uint8]
    note: str


Panel = NDArray[np.uint8] | OffFrame | str
"""A rendered panel, one whose ghost is off the frame, or why it is not renderable."""


def _off_frame(pose: NDArray[np.float64], true_position: NDArray[np.float64]) -> str | None:
    """Why the ghost at ``pose`` is left out of the frame, or ``None`` if it is framed."""
    gap = float(np.linalg.norm(pose[:2] - true_position[:2]))
    if gap <= _MAX_FRAMED:
        return None
    return f"prediction off the frame,\n{100 * gap:.0f} cm from the truth"


def _render_push(
    ep: PushEpisode,
    k: int,
    predictions: Mapping[str, NDArray[np.float64]],
    names: Sequence[str],
    steps: Sequence[int],
    camera: Camera | None,
    size: tuple[int, int],
) -> dict[str, list[Panel]]:
    """Per predictor, one panel per step: an RGB image, or why it is not renderable."""
    poses = {n: [_predicted_pose(predictions[n], k, s) for s in steps] for n in names}
    panels: dict[str, list[Panel]] = {n: [] for n in names}
    try:
        scene = PushScene(get_terrain(ep.context.terrain))
    except Exception as exc:  # no scene at all: every panel of the push says why
        reason = _reason(exc)
        return {n: [reason] * len(steps) for n in names}
    try:
        for i, step in enumerate(steps):
            found = [p[i] for p in poses.values() if not isinstance(p[i], str)]
            cam, target = _framing(ep, step, found, camera, size)  # type: ignore[arg-type]
            try:
                scene.load(ep.obj, ep.object_poses_true[step], ep.finger_poses[step, :3])
                base, _, base_depth = _render(scene, cam, target)
            except Exception as exc:  # an object the renderer cannot build
                for n in names:
                    panels[n].append(_reason(exc))
                continue
            # the ghost is drawn with the true object hidden, then kept where it is no
            # farther than the true object: a ghost on the truth shows over it whole
            scene.client.changeVisualShape(scene.object_id, -1, rgbaColor=[0, 0, 0, 0])
            others = [-1, scene.object_id, scene.finger_id, *scene.ground_ids]
            for n in names:
                pose = poses[n][i]
                if isinstance(pose, str):
                    panels[n].append(pose)
                    continue
                away = _off_frame(pose, ep.object_poses_true[step, :3])
                if away is not None:
                    panels[n].append(OffFrame(base, away))
                    continue
                try:
                    scene.set_ghosts(pose[None], rgba=(*PREDICTION_RGB, 1.0))
                    image, seg, depth = _render(scene, cam, target)
                    scene.set_ghosts(None)
                except Exception as exc:
                    panels[n].append(_reason(exc))
                    continue
                mask = ~np.isin(seg, others) & (depth <= base_depth + _DEPTH_TOLERANCE)
                panels[n].append(_composite(base, image, mask))
    finally:
        scene.close()
    return panels


def _reason(exc: Exception) -> str:
    """A short panel text for ``exc``."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text if len(text) <= 60 else text[:57] + "..."


def _render(
    scene: PushScene, camera: Camera, target: NDArray[np.float64]
) -> tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.float64]]:
    """RGB ``(H, W, 3)``, body ids and depth (m) ``(H, W)`` of ``scene``."""
    layers = camera.render_layers(scene.client, target)
    return layers.rgb, layers.ids, layers.depth


def _composite(
    base: NDArray[np.uint8], ghosted: NDArray[np.uint8], mask: NDArray[np.bool_]
) -> NDArray[np.uint8]:
    """``base`` with the ghost's pixels of ``ghosted`` (``mask``) blended translucently."""
    return blend(base, ghosted, mask, GHOST_ALPHA, OUTLINE_ALPHA)
