"""Completing a propagated frame in the image: pixels that no key labels (ground that no key saw at the frame's
edges, mixed pixels, depth tests failed) take the label of their labelled neighbours where those are of one class
and of like colour (``propagate-labels --complete PX``).

A pass grows the labels by ``COMPLETE_STEP`` pixels: an unlabelled pixel whose (2 step + 1)-pixel square holds
labelled pixels of exactly one class, whose mean colour there is within ``COMPLETE_COLOUR_TOL`` of the pixel's,
takes that class. A pixel near a class boundary (two classes in its square) stays unlabelled, and so does one
whose colour differs from the class it would join: a boundary continued into unseen ground is where a wrong
label would come from. ``reach`` // ``COMPLETE_STEP`` passes (at least one) reach that many pixels from the
labels. Completed labels get ``COMPLETED_CONFIDENCE``, the lowest a label has (the bottom of the fills'
range), so that the review queue's doubt and a confidence threshold see them.

Measured on the annotation-effort yard (6 realistic trials x 200 frames at 480x270, every 4th propagated frame,
55 planned keys, window 25, 3 keys a frame; ``tools/bench_effort.py``): with 12 px (two passes), 99.1 % of the
completed pixels were right; the frames below 95 % coverage of the whole frame went from 17 of 284 to 2, and
the frames below 99 % accuracy from 0 to 2 (98.6 % at worst). One class present without the colour test: 97.5 %
right (4 frames below 99 %); the colour test alone, without the one-class rule (any neighbour of like colour):
worse still (7 frames below 99 % at 8 px).

Cost: per pass, four whole-frame box filters per class present, the rest at the unlabelled pixels only.
"""

from __future__ import annotations

import cv2
import numpy as np

COMPLETE_STEP = 6
"""Pixels a pass grows the labels by (the half-size of the square that is looked at)."""
COMPLETE_COLOUR_TOL = 40.0
"""Largest sum of absolute RGB differences (0-765) between a pixel and the mean colour of the class's labelled
pixels in its square. Measured as in the module's docstring with 4-pixel passes (16 px): no colour test, 60 and 30
leave 4, 4 and 3 frames below 99 % accuracy (97.5, 97.9 and 98.8 % of the completed pixels right); 6-pixel passes
at 40, 2 (99.1 %)."""
COMPLETED_CONFIDENCE = 0.05
"""Confidence of a completed label: the bottom of the fills' range (a guess from the image, not from depth)."""


def complete_labels(label: np.ndarray, color: np.ndarray, reach: int, step: int = COMPLETE_STEP,
                    colour_tol: float = COMPLETE_COLOUR_TOL) -> np.ndarray:
    """Complete ``label`` (H, W) uint8 (255 = unknown) in place from its labelled neighbours (see the module's
    docstring); ``color`` (H, W, 3) RGB uint8 of the same frame. Returns the (H, W) bool mask of the pixels it
    labelled."""
    if label.shape != color.shape[:2]:
        raise ValueError(f"label {label.shape} and colour {color.shape} differ in size")
    done = np.zeros(label.shape, bool)
    if reach <= 0 or step <= 0:
        return done
    img = color.astype(np.float32)
    size = (2 * step + 1, 2 * step + 1)
    flat = label.reshape(-1)
    for _ in range(max(1, reach // step)):
        at = np.flatnonzero(flat == 255)  # the box sums are whole-frame (OpenCV); the rest only where unknown
        classes = [int(c) for c in np.unique(flat) if c != 255]
        if not at.size or not classes:
            break
        present = np.zeros(at.size, np.int32)
        joins = np.full(at.size, 255, np.uint8)
        pixel = img.reshape(-1, 3)[at]
        for c in classes:
            mask = (label == c).astype(np.float32)
            count = cv2.boxFilter(mask, cv2.CV_32F, size, normalize=False).reshape(-1)[at]
            near = count > 0.5
            present += near
            diff = np.zeros(at.size, np.float32)
            for j in range(3):
                total = cv2.boxFilter(img[..., j] * mask, cv2.CV_32F, size, normalize=False).reshape(-1)[at]
                diff += np.abs(total / np.maximum(count, np.float32(1.0)) - pixel[:, j])
            joins[near & (diff <= colour_tol)] = c
        grow = (present == 1) & (joins != 255)
        if not grow.any():
            break
        flat[at[grow]] = joins[grow]
        done.reshape(-1)[at[grow]] = True
    return done


__all__ = ["COMPLETED_CONFIDENCE", "COMPLETE_COLOUR_TOL", "COMPLETE_STEP", "complete_labels"]
