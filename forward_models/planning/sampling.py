"""Noise and plan bookkeeping of the sampling planners, vectorised over candidates.

``colored_noise`` draws the temporally correlated perturbations of iCEM (Pinneri et al.,
2020): Gaussian noise with power spectral density ``1 / f^beta`` along the time axis.
``beta = 0`` is white noise; ``beta = 2`` (red noise) gives smooth action sequences that
travel far within a horizon, which is what moving a finger around an object needs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["colored_noise", "shift_plans"]


def colored_noise(
    beta: float, shape: tuple[int, ...], rng: np.random.Generator
) -> NDArray[np.float64]:
    """Zero-mean, unit-variance Gaussian noise with a ``1 / f^beta`` spectrum along axis -2.

    The spectral method of Timmer and König (1995), as in the ``colorednoise`` package
    used by iCEM: random Fourier coefficients scaled by ``f^(-beta/2)`` (frequencies below
    ``1 / H`` clamped to it), inverse-transformed, and normalised by the theoretical
    standard deviation so that every ``beta`` gives unit variance on average.

    Args:
        beta: the spectral exponent (0 white, 1 pink, 2 red / Brownian-like); ``>= 0``.
        shape: ``(..., H, D)``: candidates, time steps ``H`` and action dimensions ``D``.
        rng: the generator every draw comes from.

    Returns:
        Noise of ``shape``, float64, correlated along the time axis ``H`` only.
    """
    if len(shape) < 2:
        raise ValueError(f"shape must be (..., H, D), got {shape}")
    *lead, steps, dims = shape
    if beta == 0.0 or steps == 1:
        return rng.standard_normal(shape)
    freqs = np.fft.rfftfreq(steps)
    freqs[0] = 0.0
    freqs = np.maximum(freqs, 1.0 / steps)
    scale = freqs ** (-beta / 2.0)
    # theoretical std of the transformed series, to normalise to unit variance
    w = scale[1:].copy()
    w[-1] *= (1 + (steps % 2)) / 2.0
    sigma = 2.0 * np.sqrt(np.sum(w**2)) / steps
    n_freq = len(freqs)
    real = rng.standard_normal((*lead, dims, n_freq)) * scale
    imag = rng.standard_normal((*lead, dims, n_freq)) * scale
    # the DC (and, for even H, the Nyquist) coefficient is real
    imag[..., 0] = 0.0
    real[..., 0] *= np.sqrt(2.0)
    if steps % 2 == 0:
        imag[..., -1] = 0.0
        real[..., -1] *= np.sqrt(2.0)
    series = np.fft.irfft(real + 1j * imag, n=steps, axis=-1) / sigma
    return np.ascontiguousarray(np.swapaxes(series, -1, -2))


def shift_plans(plans: NDArray[np.float64], k: int, fill: float = 0.0) -> NDArray[np.float64]:
    """Plans advanced by ``k`` executed steps: drop the first ``k``, pad the end with ``fill``.

    Args:
        plans: ``(..., H, D)`` action sequences.
        k: executed steps, ``>= 0``.
        fill: the value of the ``k`` new final steps (0: the finger rests).

    Returns:
        A new array of the same shape.
    """
    out = np.full_like(plans, fill)
    steps = plans.shape[-2]
    if k < steps:
        out[..., : steps - k, :] = plans[..., k:, :]
    return out
