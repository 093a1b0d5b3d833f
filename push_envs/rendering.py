"""Headless pictures of a push (TinyRenderer), with ghosts of predicted object poses.

The camera looks obliquely at the object's start from the side the finger comes from,
as the paper's figures do. Ghosts are visual-only copies of the object (no collision, so
they never change the physics) drawn at given poses, for predicted-vs-actual pictures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from push_envs._quiet import bullet_client, pybullet

__all__ = ["Camera"]

GHOST_RGBA = (0.1, 0.85, 0.2, 0.55)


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
        view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=np.asarray(target, dtype=np.float64).tolist(),
            distance=self.distance,
            yaw=self.yaw,
            pitch=self.pitch,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = client.computeProjectionMatrixFOV(self.fov, self.width / self.height, 0.01, 5.0)
        _, _, rgba, _, _ = client.getCameraImage(
            self.width,
            self.height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=[0.4, -0.6, 1.0],
            shadow=0,
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return np.ascontiguousarray(image[..., :3])
