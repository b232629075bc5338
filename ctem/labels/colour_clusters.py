"""Colour-cluster pseudo-labels: a stand-in annotation for real RGB-D sequences that have no labels.

The key frame's pixels are clustered by k-means in CIE Lab (:func:`colour_codebook`); every frame is then
labelled by its nearest centre (:func:`quantise_colours`). Propagating the key's clusters and comparing with a
target's own quantisation measures how well correspondences hold on real data (the 7-Scenes check and
``tools/bench_propagation_real.py``). Deterministic: OpenCV's RNG is seeded.
"""

from __future__ import annotations

import cv2
import numpy as np


def _lab(color: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(color, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(np.float32)


def colour_codebook(color: np.ndarray, k: int = 6) -> np.ndarray:
    """(k, 3) float32 k-means centres (Lab) of an (H, W, 3) uint8 RGB image."""
    cv2.setRNGSeed(0)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.5)
    return cv2.kmeans(_lab(color), k, None, crit, 3, cv2.KMEANS_PP_CENTERS)[2]


def quantise_colours(color: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(H, W) uint8: the index of each pixel's nearest centre of ``centres`` (k, 3)."""
    x = _lab(color)
    return np.argmin(((x[:, None, :] - centres[None]) ** 2).sum(-1), 1).reshape(color.shape[:2]).astype(np.uint8)


__all__ = ["colour_codebook", "quantise_colours"]
