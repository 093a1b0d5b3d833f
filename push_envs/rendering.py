"""Headless pictures of a push (TinyRenderer), with ghosts of predicted object poses.

The camera looks obliquely at the object's start from the side the finger comes from,
as the paper's figures do. Ghosts are visual-only copies of the object (no collision, so
they never change the physics) drawn at given poses, for predicted-vs-actual pictures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from push_envs._quiet import bullet_client, pybullet

__all__ = [
    "CLIP_FAR",
    "CLIP_NEAR",
    "GHOST_ALPHA",
    "GHOST_RGBA",
    "Camera",
    "RenderLayers",
    "blend",
]

GHOST_RGBA = (0.1, 0.85, 0.2, 0.55)
"""Default colour of the ghosts of :meth:`push_envs.scene.PushScene.set_ghosts`."""
GHOST_ALPHA = 0.4
"""Opacity of a ghost's inside in :meth:`Camera.render_translucent` and the picture strips."""
OUTLINE_ALPHA = 0.85
"""Opacity of a ghost's one-pixel, darker outline."""
CLIP_NEAR, CLIP_FAR = 0.01, 5.0
"""The camera's clipping planes (m): the depth layer's range."""
_LIGHT = [0.4, -0.6, 1.0]


@dataclass(frozen=True)
class RenderLayers:
    """What one look of the camera sees.

    Attributes:
        rgb: ``(H, W, 3)`` uint8 colour image.
        depth: ``(H, W)`` distance of each pixel's surface from the camera plane (m;
            :data:`CLIP_FAR` where nothing is).
        ids: ``(H, W)`` int64 PyBullet body id seen at each pixel (-1: nothing).
    """

    rgb: npt.NDArray[np.uint8]
    depth: npt.NDArray[np.float64]
    ids: npt.NDArray[np.int64]


@dataclass(frozen=True)
class Camera:
    """A look-at camera (metres, degrees, pixels)."""

    distance: float = 0.42
    yaw: float = 35.0
    pitch: float = -32.0
    fov: float = 45.0
    width: int = 480
    height: int = 360

    def render(self, client: bullet_client.BulletClient, target: npt.ArrayLike) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 RGB image looking at ``target`` ``(3,)``."""
        return self.render_layers(client, target).rgb

    def render_translucent(
        self,
        client: bullet_client.BulletClient,
        target: npt.ArrayLike,
        bodies: Sequence[int],
        alpha: float = GHOST_ALPHA,
    ) -> np.ndarray:
        """An RGB image ``(height, width, 3)`` with ``bodies`` (ghosts) drawn translucent.

        Two looks: with the bodies, and with them hidden; the bodies' visible pixels are
        blended over the second (:func:`blend`).
        """
        if not bodies:
            return self.render(client, target)
        with_them = self.render_layers(client, target)
        colours = {b: client.getVisualShapeData(b)[0][7] for b in bodies}
        for b in bodies:
            client.changeVisualShape(b, -1, rgbaColor=[0, 0, 0, 0])  # alpha 0 hides
        try:
            without = self.render_layers(client, target)
        finally:
            for b, rgba in colours.items():
                client.changeVisualShape(b, -1, rgbaColor=list(rgba))
        return blend(without.rgb, with_them.rgb, np.isin(with_them.ids, list(bodies)), alpha)

    def render_layers(
        self, client: bullet_client.BulletClient, target: npt.ArrayLike
    ) -> RenderLayers:
        """Colour, depth and body ids looking at ``target`` ``(3,)`` (TinyRenderer)."""
        view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=np.asarray(target, dtype=np.float64).tolist(),
            distance=self.distance,
            yaw=self.yaw,
            pitch=self.pitch,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = client.computeProjectionMatrixFOV(
            self.fov, self.width / self.height, CLIP_NEAR, CLIP_FAR
        )
        _, _, rgba, zbuffer, seg = client.getCameraImage(
            self.width,
            self.height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=_LIGHT,
            shadow=0,
        )
        shape = (self.height, self.width)
        image = np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4)
        z = np.asarray(zbuffer, dtype=np.float64).reshape(shape)
        near, far = CLIP_NEAR, CLIP_FAR
        return RenderLayers(
            rgb=np.ascontiguousarray(image[..., :3]),
            depth=far * near / (far - (far - near) * z),  # OpenGL depth buffer to metres
            ids=np.asarray(seg, dtype=np.int64).reshape(shape),
        )


def blend(
    base: npt.NDArray[np.uint8],
    overlay: npt.NDArray[np.uint8],
    mask: npt.NDArray[np.bool_],
    alpha: float = GHOST_ALPHA,
    outline_alpha: float = OUTLINE_ALPHA,
) -> npt.NDArray[np.uint8]:
    """``base`` ``(H, W, 3)`` with ``overlay``'s pixels in ``mask`` ``(H, W)`` blended at ``alpha``.

    TinyRenderer draws every shape opaque, so translucency is composited: the mask's
    one-pixel rim is drawn darker, at ``outline_alpha``, to keep the silhouette readable.
    """
    from scipy.ndimage import binary_erosion

    out = base.astype(np.float64)
    inner = binary_erosion(mask, iterations=1)
    edge = mask & ~inner
    g = overlay.astype(np.float64)
    out[inner] = (1 - alpha) * out[inner] + alpha * g[inner]
    out[edge] = (1 - outline_alpha) * out[edge] + outline_alpha * 0.6 * g[edge]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
