"""One frame's partial label: shapes of random kinds and sizes placed at random definitive pixels, each clipped
to the definitive area of its seed's class, until the frame's drawn target coverage is reached."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.labels.partial.definitive import definitive_areas
from ctem.labels.partial.params import PartialParams
from ctem.labels.shapes import random_shape, shape_stats
from ctem.stage import ParamError

FILL_CAP = 0.8
"""At most this fraction of a frame's definitive area is labelled."""
MIN_SHAPE_FRACTION = 0.0005
"""Smallest requested shape area, as a fraction of the frame."""
MAX_SHAPE_FRACTION = 0.15
"""Largest requested shape area, as a fraction of the frame."""
MAX_SHAPES = 60
"""Shapes per frame at most."""
MAX_ATTEMPTS = 200
"""Placement attempts per frame at most."""


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    lo = max(1.0, lo)
    hi = max(lo, hi)
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else lo


@dataclass
class Canvas:
    """The frame being drawn: definitive areas, the partial mask and bookkeeping."""

    definitive: np.ndarray  # (H, W) uint8
    mask: np.ndarray  # (H, W) uint8
    ignore: int
    rng: np.random.Generator
    shape_types: tuple[str, ...]
    covered: int = 0
    class_pixels: dict[int, int] = field(default_factory=dict)
    shapes: list[dict[str, Any]] = field(default_factory=list)

    def free_seed(self, candidates: np.ndarray) -> int | None:
        """A random still-unlabelled flat index among ``candidates`` (None if none is left)."""
        if candidates.size == 0:
            return None
        flat = self.mask.ravel()
        for _ in range(32):
            i = int(candidates[self.rng.integers(candidates.size)])
            if flat[i] == self.ignore:
                return i
        left = candidates[flat[candidates] == self.ignore]
        return int(left[self.rng.integers(left.size)]) if left.size else None

    def draw(self, seed: int, area: float, budget: int) -> int:
        """Draw one random shape of about ``area`` pixels anchored at flat index ``seed``, clipped to the
        definitive area of the seed's class and to unlabelled pixels, at most ``budget`` pixels (the ones
        nearest the seed). Returns the number of pixels labelled."""
        if budget <= 0:
            return 0
        H, W = self.mask.shape
        y, x = divmod(seed, W)
        c = int(self.definitive[y, x])
        shape_type = self.shape_types[int(self.rng.integers(len(self.shape_types)))]
        shape = random_shape(self.rng, shape_type, area)
        h, w = shape.mask.shape
        y0, x0 = y - shape.anchor[0], x - shape.anchor[1]
        ty0, tx0, ty1, tx1 = max(0, y0), max(0, x0), min(H, y0 + h), min(W, x0 + w)
        mask_view = self.mask[ty0:ty1, tx0:tx1]
        sub = shape.mask[ty0 - y0 : ty1 - y0, tx0 - x0 : tx1 - x0] & (self.definitive[ty0:ty1, tx0:tx1] == c)
        sub &= mask_view == self.ignore
        sub8 = sub.view(np.uint8)
        n = int(cv2.countNonZero(sub8))
        if n > budget:
            rr, cc = np.nonzero(sub)
            d2 = (rr + ty0 - y) ** 2 + (cc + tx0 - x) ** 2
            keep = np.argsort(d2, kind="stable")[:budget]
            sub[:] = False
            sub[rr[keep], cc[keep]] = True
            n = budget
        if n == 0:
            return 0
        mask_view[sub] = c
        self.covered += n
        self.class_pixels[c] = self.class_pixels.get(c, 0) + n
        bx, by, bw, bh = cv2.boundingRect(sub8)
        px, solidity, ecc = shape_stats(sub[by : by + bh, bx : bx + bw])
        self.shapes.append(
            {
                "type": shape.type,
                "kind": shape.kind,
                "class": c,
                "area": px,
                "requested_area": int(round(area)),
                "solidity": round(solidity, 4),
                "eccentricity": round(ecc, 4),
                "bbox": [tx0 + bx, ty0 + by, bw, bh],
            }
        )
        return n


def make_partial_mask(
    label: np.ndarray,
    confidence: np.ndarray | None,
    classes: ClassMap,
    rng: np.random.Generator,
    params: PartialParams | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """A random partial label of one frame.

    label: (H, W) uint8 full label (class ids, ``classes.ignore_index`` = unknown); confidence: None or
    (H, W) float in [0, 1] / uint8 0-255. Returns the (H, W) uint8 partial mask (class id or ignore) and a
    frame report: coverage, target_coverage, definitive_fraction, below_coverage, classes (id -> pixels),
    shapes (type, kind, class, area, requested_area, solidity, eccentricity, bbox x/y/w/h) and, for a frame
    without any definitive pixel (all-ignore mask), a ``warning``.
    """
    params = params or PartialParams()
    label = np.asarray(label)
    if label.ndim != 2 or label.dtype != np.uint8:
        raise CtemError(f"a label map must be (H, W) uint8, got {label.shape} {label.dtype}")
    ignore = classes.ignore_index
    H, W = label.shape
    npx = H * W
    definitive = definitive_areas(label, classes, params.margin, confidence, params.confidence_threshold,
                                  params.min_margin)
    canvas = Canvas(definitive, np.full((H, W), ignore, np.uint8), ignore, rng, tuple(params.shapes))
    flat_def = definitive.ravel()
    candidates = np.flatnonzero(flat_def != ignore)
    lo, hi = params.coverage
    report: dict[str, Any] = {
        "coverage": 0.0,
        "target_coverage": 0.0,
        "definitive_fraction": round(candidates.size / npx, 6),
        "below_coverage": lo > 0,
        "classes": {},
        "shapes": canvas.shapes,
    }
    if candidates.size == 0:
        what = "confidently labelled " if confidence is not None else "labelled "
        report["warning"] = (
            f"no definitive area: no {what}pixel lies {params.smallest_margin} px or more from "
            f"other classes, "
            f"unknown pixels and the border; the partial label is empty"
        )
        return canvas.mask, report

    target = min(rng.uniform(lo, hi) * npx, FILL_CAP * candidates.size)
    hi_px = int(math.floor(hi * npx))
    a_min = max(4.0, MIN_SHAPE_FRACTION * npx)
    a_cap = MAX_SHAPE_FRACTION * npx
    a_max = min(a_cap, max(a_min, target))

    if params.per_class:
        seed_classes = flat_def[candidates]
        present = np.flatnonzero(np.bincount(seed_classes, minlength=256))
        order = [int(c) for c in rng.permutation(present)]
        for k, c in enumerate(order):
            left = len(order) - k
            share = max(1.0, (target - canvas.covered) / left)
            area = _loguniform(rng, min(a_min, share), min(share, a_cap))
            seed = canvas.free_seed(candidates[seed_classes == c])
            if seed is not None:  # a class's definitive pixels are only ever taken by its own shape
                canvas.draw(seed, area, max(1, (hi_px - canvas.covered) // left))

    attempts = 0
    while canvas.covered < target and len(canvas.shapes) < MAX_SHAPES and attempts < MAX_ATTEMPTS:
        attempts += 1
        budget = hi_px - canvas.covered
        if budget <= 0:
            break
        area = _loguniform(rng, a_min, a_max)
        seed = canvas.free_seed(candidates)
        if seed is None:
            break
        canvas.draw(seed, area, budget)

    report["coverage"] = round(canvas.covered / npx, 6)
    report["target_coverage"] = round(target / npx, 6)
    report["below_coverage"] = canvas.covered < lo * npx
    report["classes"] = {str(c): canvas.class_pixels[c] for c in classes.ids if c in canvas.class_pixels}
    return canvas.mask, report


def frame_rng(seed: int, trial_id: str, frame: int) -> np.random.Generator:
    """The random generator of one frame, a function of (seed, trial id, frame index) only."""
    if int(seed) < 0:
        raise ParamError("seed", f"must be >= 0, got {seed}")
    words = np.frombuffer(hashlib.sha256(trial_id.encode()).digest()[:16], dtype="<u4")
    return np.random.default_rng(np.random.SeedSequence([int(seed), *(int(w) for w in words), int(frame)]))


__all__ = ["FILL_CAP", "MAX_ATTEMPTS", "MAX_SHAPES", "MAX_SHAPE_FRACTION", "MIN_SHAPE_FRACTION", "Canvas",
           "frame_rng", "make_partial_mask"]
