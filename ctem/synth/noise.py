"""Smooth random fields for terrain shape, patch boundaries and textures (value noise, fBm)."""

from __future__ import annotations

import cv2
import numpy as np


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: float) -> np.ndarray:
    """(H, W) float32 smooth noise, zero mean, unit std, with about ``cells`` features across the width.

    Random values on a coarse lattice, upsampled bicubically.
    """
    H, W = shape
    cw = max(2, int(round(cells)) + 3)
    ch = max(2, int(round(cells * H / max(W, 1))) + 3)
    lattice = rng.standard_normal((ch, cw)).astype(np.float32)
    # crop a margin so that the cubic's edge artefacts stay outside the field
    big = cv2.resize(lattice, (W * cw // (cw - 2) + 1, H * ch // (ch - 2) + 1), interpolation=cv2.INTER_CUBIC)
    oy = (big.shape[0] - H) // 2
    ox = (big.shape[1] - W) // 2
    out = big[oy : oy + H, ox : ox + W]
    std = float(out.std()) or 1.0
    return ((out - out.mean()) / std).astype(np.float32)


def fbm(
    rng: np.random.Generator, shape: tuple[int, int], cells: float, octaves: int = 4, gain: float = 0.5
) -> np.ndarray:
    """(H, W) fractal sum of :func:`smooth_noise` octaves (doubling frequency), normalised to unit std."""
    total = np.zeros(shape, np.float32)
    amp = 1.0
    for k in range(octaves):
        total += amp * smooth_noise(rng, shape, cells * (2**k))
        amp *= gain
    return (total / (total.std() or 1.0)).astype(np.float32)


def white(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Float32 standard-normal white noise."""
    return rng.standard_normal(shape, dtype=np.float32)
