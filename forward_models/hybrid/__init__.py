"""The tuned physics engine corrected by data (``Hybrid-G``, ``Hybrid-GA``), beyond the paper."""

from forward_models.hybrid.model import HybridPyBullet
from forward_models.hybrid.residual import KernelResidual

__all__ = ["HybridPyBullet", "KernelResidual"]
