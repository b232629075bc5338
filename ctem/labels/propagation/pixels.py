"""Per-image helpers of propagation: grey images, mixed ("flying") depth pixels and push-pull hole filling.

Apart from the residual alignment (:mod:`ctem.labels.propagation.residual`) that uses them, so that a key frame
(:mod:`ctem.labels.propagation.keys`) is prepared without importing the alignment (no import cycle).
"""

from __future__ import annotations

import cv2
import numpy as np

MIXED_RANGE = 2.0
"""A pixel is mixed where its depth differs by more than ``MIXED_RANGE * depth_tol`` times itself from both the
nearest and the farthest valid depth of its 5x5 neighbourhood: twice the depth test's tolerance, so that a
surface the test accepts as one (noise, slopes) stays unflagged while a depth between two surfaces is flagged."""
PUSH_PULL_LEVELS = 12
"""Levels of the push-pull pyramid of :func:`fill_depth` (a 4096-pixel-wide frame reaches one pixel)."""


def to_gray(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey."""
    return cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)


def mixed_pixels(depth: np.ndarray, depth_tol: float) -> np.ndarray:
    """(H, W) bool: valid pixels lying between two surfaces: their depth is more than ``MIXED_RANGE * depth_tol``
    times itself beyond the nearest *and* short of the farthest valid depth of their 5x5 neighbourhood (a clean
    occluding edge, each pixel on its own surface, is not flagged; a flying pixel between them is)."""
    d = np.ascontiguousarray(depth, np.float32)
    valid = d > 0
    kernel = np.ones((5, 5), np.uint8)
    hi = cv2.dilate(d, kernel)
    lo = cv2.erode(np.where(valid, d, np.float32(np.inf)), kernel)
    t = np.float32(MIXED_RANGE * depth_tol) * d
    return valid & (d - lo > t) & (hi - d > t)


def fill_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth with every hole (0) filled by push-pull on inverse depth (a pyramid of normalised
    averages, holes take the coarsest level that reaches them); valid pixels keep theirs. All zero in, all zero
    out."""
    d = np.ascontiguousarray(depth, np.float32)
    valid = d > 0
    if valid.all() or not valid.any():
        return d.copy()
    num = np.where(valid, np.float32(1.0) / np.where(valid, d, np.float32(1.0)), np.float32(0.0))
    den = valid.astype(np.float32)
    pyr = [(num, den)]
    for _ in range(PUSH_PULL_LEVELS):
        n, w = pyr[-1]
        if min(n.shape) < 2:
            break
        size = ((n.shape[1] + 1) // 2, (n.shape[0] + 1) // 2)
        pyr.append((cv2.resize(n, size, interpolation=cv2.INTER_AREA),
                    cv2.resize(w, size, interpolation=cv2.INTER_AREA)))
    n, w = pyr[-1]
    est = np.where(w > 0, n / np.maximum(w, 1e-12), 0.0).astype(np.float32)
    for n, w in reversed(pyr[1:-1]):
        up = cv2.resize(est, (n.shape[1], n.shape[0]), interpolation=cv2.INTER_LINEAR)
        with np.errstate(divide="ignore", invalid="ignore"):
            own = n / w
        a = np.clip(w * 4.0, 0.0, 1.0)  # trust the level's own average where it has support
        est = np.where(w > 0, a * own + (1 - a) * up, up).astype(np.float32)
    # the finest level: a valid pixel keeps its own depth, a hole (no support of its own) takes the level above
    up = cv2.resize(est, (d.shape[1], d.shape[0]), interpolation=cv2.INTER_LINEAR)
    out = d.copy()
    hole = ~valid & (up > 0)
    out[hole] = np.float32(1.0) / up[hole]
    return out


__all__ = ["MIXED_RANGE", "PUSH_PULL_LEVELS", "fill_depth", "mixed_pixels", "to_gray"]
