"""Edge pixels of a label map, shared by label propagation (key pixels next to a class boundary vote less) and
partial labels (definitive areas keep clear of them)."""

from __future__ import annotations

import cv2
import numpy as np

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def label_edges(label: np.ndarray, frame_border: bool = False) -> np.ndarray:
    """(H, W) bool: the pixels of ``label`` ((H, W) uint8) with a 4-neighbour of another value; with
    ``frame_border`` also the frame's outermost rows and columns."""
    grad = cv2.morphologyEx(np.asarray(label, np.uint8), cv2.MORPH_GRADIENT, _CROSS)  # max - min, 4-neighbourhood
    edges = grad != 0
    if frame_border:
        edges[0, :] = edges[-1, :] = True
        edges[:, 0] = edges[:, -1] = True
    return edges


__all__ = ["label_edges"]
