"""Reality profiles: how far the simulated world departs from the nominal object model.

``"ideal"``: the simulator is the truth and observations are exact.

``"realistic"``: flaws of real objects that no physics model with uniform parameters can
capture, fixed here (not tunable) so that no predictor can be favoured by them:

a. the true centre of mass is offset from the nominal one by 20% of the object's
   half-extent along its +x axis and 10% along +y (inertia taken about the offset point);
b. anisotropic friction ``(1.0, 0.7, 1.0)`` in the object's frame;
c. each push draws the object-table friction uniformly within +/-10% of its nominal value;
d. tracking noise on the observed object pose, independent per frame: Gaussian with 2 mm
   standard deviation per axis and 1 degree per rotation axis (a rotation vector).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["REALITY_NAMES", "RealityProfile", "get_reality"]

REALITY_NAMES = ("ideal", "realistic")


@dataclass(frozen=True)
class RealityProfile:
    """Deviations of the simulated truth from the nominal object, and observation noise.

    Attributes:
        name: profile name.
        com_offset_fraction: ``(3,)`` centre-of-mass offset as fractions of the half-extents.
        anisotropic_friction: ``(3,)`` friction scale along the object's axes.
        friction_jitter: half-width of the uniform relative draw of object-table friction.
        position_noise: standard deviation of observed position noise per axis (metres).
        rotation_noise: standard deviation of observed rotation noise per axis (radians).
    """

    name: str
    com_offset_fraction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    anisotropic_friction: tuple[float, float, float] = (1.0, 1.0, 1.0)
    friction_jitter: float = 0.0
    position_noise: float = 0.0
    rotation_noise: float = 0.0

    @property
    def is_noisy(self) -> bool:
        """Whether observed poses carry tracking noise."""
        return self.position_noise > 0 or self.rotation_noise > 0

    def com_offset(self, half_extents: np.ndarray) -> np.ndarray:
        """Offset ``(3,)`` of the true centre of mass from the nominal one, object frame (metres)."""
        return np.asarray(self.com_offset_fraction) * np.asarray(half_extents)

    def draw_friction(self, nominal: float, rng: np.random.Generator) -> float:
        """The object-table friction of one push."""
        if self.friction_jitter == 0:
            return float(nominal)
        return float(nominal * (1.0 + rng.uniform(-self.friction_jitter, self.friction_jitter)))

    def observe(self, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A tracked observation ``(7,)`` of the true pose ``(7,)``."""
        if not self.is_noisy:
            return pose.copy()
        noise = rng.normal(size=6)
        position = pose[:3] + self.position_noise * noise[:3]
        rotation = Rotation.from_rotvec(self.rotation_noise * noise[3:]) * Rotation.from_quat(
            pose[3:]
        )
        return np.concatenate([position, rotation.as_quat()])


PROFILES = {
    "ideal": RealityProfile("ideal"),
    "realistic": RealityProfile(
        "realistic",
        com_offset_fraction=(0.2, 0.1, 0.0),
        anisotropic_friction=(1.0, 0.7, 1.0),
        friction_jitter=0.1,
        position_noise=0.002,
        rotation_noise=float(np.radians(1.0)),
    ),
}


def get_reality(reality: str | RealityProfile) -> RealityProfile:
    """Resolve a profile name (or pass a :class:`RealityProfile` through)."""
    if isinstance(reality, RealityProfile):
        return reality
    if reality not in PROFILES:
        raise ValueError(f"unknown reality {reality!r}; valid: {list(REALITY_NAMES)}")
    return PROFILES[reality]
