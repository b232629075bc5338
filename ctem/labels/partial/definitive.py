"""Definitive areas of a label map: the labelled pixels at least ``margin`` from every edge pixel (another class,
an unknown or low-confidence pixel, the frame border), where partial labels may be drawn."""

from __future__ import annotations

import math

import cv2
import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.labels.edges import label_edges

ERODE_MAX_MARGIN = 12
"""Up to this margin the definitive test is an erosion by a disc (fast for small discs); beyond, a
threshold on the exact Euclidean distance transform. Both give identical results."""


def confident(label: np.ndarray, confidence: np.ndarray | None, threshold: float, ignore: int) -> np.ndarray:
    """The label with pixels of confidence below ``threshold`` set to ``ignore`` (``label`` itself when
    ``confidence`` is None). confidence: (H, W) float in [0, 1] or uint8 0-255 as stored in confidence PNGs."""
    if confidence is None:
        return label
    confidence = np.asarray(confidence)
    if confidence.shape != label.shape:
        raise CtemError(f"confidence map {confidence.shape} does not match the label map {label.shape}")
    if confidence.dtype == np.uint8:  # as stored: round(255 * confidence)
        ok = confidence >= math.ceil(threshold * 255.0 - 1e-3)
    else:
        ok = confidence >= threshold - 1e-6
    return np.where(ok, label, np.uint8(ignore)).astype(np.uint8)


def _non_edge(lab: np.ndarray) -> np.ndarray:
    """(H, W) uint8: 0 on edge pixels (frame border included), 1 elsewhere."""
    return (~label_edges(lab, frame_border=True)).view(np.uint8)


def _disc(margin: int) -> np.ndarray:
    """(2 margin - 1)^2 uint8 kernel of the integer offsets closer than ``margin`` to the centre."""
    r = np.arange(-(margin - 1), margin)
    return ((r[:, None] ** 2 + r[None, :] ** 2) < margin * margin).astype(np.uint8)


def far_from_edges(lab: np.ndarray, margin: int) -> np.ndarray:
    """(H, W) bool: no edge pixel (frame border included) closer than ``margin`` (Euclidean, pixel centres)."""
    non_edge = _non_edge(lab)
    if margin <= ERODE_MAX_MARGIN:
        return cv2.erode(non_edge, _disc(margin)).view(bool)
    return cv2.distanceTransform(non_edge, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) >= margin


def definitive_areas(
    label: np.ndarray,
    classes: ClassMap,
    margin: int,
    confidence: np.ndarray | None = None,
    threshold: float = 0.9,
) -> np.ndarray:
    """(H, W) uint8: the class id where a pixel is definitive, ``classes.ignore_index`` elsewhere.

    label: (H, W) uint8 class ids (ignore = unknown); confidence: None, or (H, W) float in [0, 1] or uint8
    0-255 (as stored in confidence PNGs); pixels below ``threshold`` count as unknown.

    A labelled pixel is definitive when no *edge pixel* (one with a 4-neighbour of another class or
    unknown, or on the frame's outermost rows/columns) lies closer than ``margin``: the ``margin`` pixels of
    each region nearest to its edge are stripped, on every side alike. Every definitive pixel is then more
    than ``margin`` px (Euclidean, pixel centres) from any pixel of another class or unknown and at least
    ``margin`` px from the frame's outermost pixels; and every pixel at least ``margin + 1`` px from any
    other class, unknown pixel and from outside the frame is definitive. One test serves all classes: the
    per-class erosion up to that one pixel.
    """
    ignore = classes.ignore_index
    lab = confident(np.asarray(label, np.uint8), confidence, threshold, ignore)
    if margin <= 0:
        return lab.copy()
    return np.where(far_from_edges(lab, int(margin)), lab, np.uint8(ignore)).astype(np.uint8)


def largest_margin(
    label: np.ndarray, classes: ClassMap, confidence: np.ndarray | None = None, threshold: float = 0.9
) -> int:
    """The largest ``margin`` at which ``label`` still has a definitive pixel (0 if nothing is labelled)."""
    lab = confident(np.asarray(label, np.uint8), confidence, threshold, classes.ignore_index)
    labelled = lab != classes.ignore_index
    if not labelled.any():
        return 0
    dist = cv2.distanceTransform(_non_edge(lab), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return int(math.floor(float(dist[labelled].max())))


__all__ = ["ERODE_MAX_MARGIN", "confident", "definitive_areas", "far_from_edges", "largest_margin"]
