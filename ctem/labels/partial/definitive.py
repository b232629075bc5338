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


def region_margins(lab: np.ndarray, margin: int, min_margin: int) -> np.ndarray:
    """(H, W) bool: the pixels of ``lab`` (H, W) uint8 that stay definitive when each region's margin follows
    its size: a region (4-connected pixels of one value that are not edge pixels) whose *inradius* r (the largest
    distance from any of its pixels to the nearest edge pixel, exact Euclidean) is under ``2 * margin`` keeps
    the pixels at least ``max(min_margin, floor(r / 2))`` from its edge, a larger region ``margin``; the test
    is ``distance >= that region's margin`` on the exact distance transform. ``min_margin >= margin`` gives
    the fixed-margin test of :func:`far_from_edges`."""
    non_edge = _non_edge(lab)
    dist = cv2.distanceTransform(non_edge, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    n, comp = cv2.connectedComponents(non_edge, connectivity=4)
    inradius = np.zeros(n, np.float32)
    np.maximum.at(inradius, comp.ravel(), dist.ravel())
    per_region = np.minimum(margin, np.maximum(min_margin, np.floor(inradius / 2.0))).astype(np.float32)
    per_region[0] = np.inf  # component 0: the edge pixels themselves
    return dist >= per_region[comp]


def definitive_areas(
    label: np.ndarray,
    classes: ClassMap,
    margin: int,
    confidence: np.ndarray | None = None,
    threshold: float = 0.9,
    min_margin: int | None = None,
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

    With ``min_margin`` below ``margin`` the margin follows each region's size (:func:`region_margins`): a
    region too small to keep anything ``margin`` px from its edge (a rock a few metres off) keeps its core, the
    pixels at least half its inradius (and ``min_margin``) from its edge, instead of vanishing from the partial
    labels. None (or ``min_margin >= margin``) is the fixed margin.
    """
    ignore = classes.ignore_index
    lab = confident(np.asarray(label, np.uint8), confidence, threshold, ignore)
    if margin <= 0:
        return lab.copy()
    if min_margin is None or min_margin >= margin:
        keep = far_from_edges(lab, int(margin))
    else:
        keep = region_margins(lab, int(margin), max(1, int(min_margin)))
    return np.where(keep, lab, np.uint8(ignore)).astype(np.uint8)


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


__all__ = ["ERODE_MAX_MARGIN", "confident", "definitive_areas", "far_from_edges", "largest_margin", "region_margins"]
