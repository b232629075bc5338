"""Random partial labels (``ctem make-partial``): shapes of diverse kinds drawn inside the *definitive areas*
of full label maps, everything else left unlabelled (the class map's ignore index, 255).

Definitive areas: call a pixel an *edge pixel* when one of its 4-neighbours has another value (another
class, or unknown) or when it lies on the frame's outermost rows or columns. A labelled pixel is definitive
when no edge pixel is closer than ``margin`` (Euclidean, pixel centres): the ``margin`` pixels of every
region nearest to its edge are stripped, at class boundaries, unknown pixels and the frame border alike
(with ``margin`` 8 the outermost 8 rows and columns stay unlabelled). A definitive pixel is therefore more
than ``margin`` px from any pixel of another class or unknown, and a pixel ``margin + 1`` px or more from
all of them (and from outside the frame) is always definitive: the per-class erosion by a distance
transform, to within one pixel, computed once for all classes (a disc erosion up to margin 12, the exact
distance transform beyond). For propagated labels, pixels of confidence below the threshold count as
unknown, so the margin keeps shapes away from them too.

Per frame, a target coverage (fraction of the frame's pixels) is drawn uniformly from ``coverage``; shapes
are placed at random definitive pixels (the shape's anchor on the seed), clipped to the definitive area of
the seed's class and to still-unlabelled pixels, until the target is reached. Requested shape areas are
log-uniform between 0.05 % of the frame and the frame's target coverage (at most 15 % of the frame),
so shapes range from small to large. Coverage never exceeds the upper bound (the last shape is trimmed to the
pixels nearest its seed); it reaches the lower bound unless the definitive area is too small: the target
is capped at 80 % of the definitive area so that partial labels stay shapes, not an eroded full label.
With ``per_class`` each class present in the definitive areas first gets one shape of its own.

Random numbers: each frame has its own generator, derived from (seed, trial id, frame index), so the
output of a frame does not depend on which other frames or trials are processed, nor in which order.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ctem.console import info, track, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, atomic_file, check_overwrite
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, write_label
from ctem.io.layout import Collection, Trial, frame_name
from ctem.io.schema import dumps, validate
from ctem.labels.shapes import KINDS, SHAPE_TYPES, random_shape, shape_stats

SCHEMA = "partial"
SOURCES = ("labels", "ground_truth", "annotations")
"""Label folders make-partial reads; only ``labels`` (propagated) has a confidence folder."""

FILL_CAP = 0.8
"""At most this fraction of a frame's definitive area is labelled."""
MIN_SHAPE_FRACTION = 0.0005
MAX_SHAPE_FRACTION = 0.15
MAX_SHAPES = 60
MAX_ATTEMPTS = 200
_WARN_FRAMES = 5  # console warnings about empty frames per trial before they are summarised


@dataclass(frozen=True)
class PartialParams:
    """Parameters of the partial-label generator.

    coverage: (low, high) fraction of the frame's pixels to label; margin: pixels kept clear of other
    classes, unknown / low-confidence pixels and the frame border; shapes: shape types to draw (from
    :data:`ctem.labels.shapes.SHAPE_TYPES`); per_class: every class in the definitive areas gets a shape;
    confidence_threshold: minimum confidence of a definitive pixel (used where a confidence map is given).
    """

    coverage: tuple[float, float] = (0.05, 0.30)
    margin: int = 8
    shapes: tuple[str, ...] = SHAPE_TYPES
    per_class: bool = False
    confidence_threshold: float = 0.9

    def check(self) -> None:
        """Raise CtemError on values that cannot work."""
        lo, hi = self.coverage
        if not (0.0 <= lo <= hi <= 1.0) or hi <= 0.0:
            raise CtemError(f"--coverage {lo}:{hi}: need 0 <= low <= high <= 1 and high > 0")
        if int(self.margin) != self.margin or self.margin < 0:
            raise CtemError(f"--margin {self.margin}: must be a whole number of pixels >= 0")
        if not self.shapes:
            raise CtemError(f"--shapes: give at least one of {','.join(SHAPE_TYPES)}")
        bad = [s for s in self.shapes if s not in SHAPE_TYPES]
        if bad:
            raise CtemError(f"--shapes: unknown shape type(s) {','.join(bad)} (known: {','.join(SHAPE_TYPES)})")
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise CtemError(f"--confidence-threshold {self.confidence_threshold}: must lie in [0, 1]")


# --- definitive areas -------------------------------------------------------------------------------------
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
ERODE_MAX_MARGIN = 12
"""Up to this margin the definitive test is an erosion by a disc (fast for small discs); beyond, a
threshold on the exact Euclidean distance transform. Both give identical results."""


def _confident(label: np.ndarray, confidence: np.ndarray | None, threshold: float, ignore: int) -> np.ndarray:
    """The label with pixels of confidence below ``threshold`` set to ``ignore``."""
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
    """(H, W) uint8: 0 on *edge pixels* (a 4-neighbour of another value, or on the frame's outermost rows and
    columns), 1 elsewhere."""
    grad = cv2.morphologyEx(lab, cv2.MORPH_GRADIENT, _CROSS)  # max - min over the 4-neighbourhood
    non_edge = (grad == 0).view(np.uint8)
    non_edge[0, :] = non_edge[-1, :] = 0
    non_edge[:, 0] = non_edge[:, -1] = 0
    return non_edge


def _disc(margin: int) -> np.ndarray:
    """(2 margin - 1)^2 uint8 kernel of the integer offsets closer than ``margin`` to the centre."""
    r = np.arange(-(margin - 1), margin)
    return ((r[:, None] ** 2 + r[None, :] ** 2) < margin * margin).astype(np.uint8)


def _far_from_edges(lab: np.ndarray, margin: int) -> np.ndarray:
    """(H, W) bool: no edge pixel closer than ``margin`` (Euclidean, pixel centres)."""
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
    lab = _confident(np.asarray(label, np.uint8), confidence, threshold, ignore)
    if margin <= 0:
        return lab.copy()
    return np.where(_far_from_edges(lab, int(margin)), lab, np.uint8(ignore)).astype(np.uint8)


def largest_margin(
    label: np.ndarray, classes: ClassMap, confidence: np.ndarray | None = None, threshold: float = 0.9
) -> int:
    """The largest ``margin`` at which ``label`` still has a definitive pixel (0 if nothing is labelled)."""
    lab = _confident(np.asarray(label, np.uint8), confidence, threshold, classes.ignore_index)
    labelled = lab != classes.ignore_index
    if not labelled.any():
        return 0
    dist = cv2.distanceTransform(_non_edge(lab), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return int(math.floor(float(dist[labelled].max())))


# --- one frame --------------------------------------------------------------------------------------------
def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    lo = max(1.0, lo)
    hi = max(lo, hi)
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else lo


@dataclass
class _Canvas:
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
    definitive = definitive_areas(label, classes, params.margin, confidence, params.confidence_threshold)
    canvas = _Canvas(definitive, np.full((H, W), ignore, np.uint8), ignore, rng, tuple(params.shapes))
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
            f"no definitive area: no {what}pixel lies {params.margin} px or more from other classes, "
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


# --- determinism --------------------------------------------------------------------------------------------
def frame_rng(seed: int, trial_id: str, frame: int) -> np.random.Generator:
    """The random generator of one frame, a function of (seed, trial id, frame index) only."""
    if int(seed) < 0:
        raise CtemError(f"--seed {seed}: must be >= 0")
    words = np.frombuffer(hashlib.sha256(trial_id.encode()).digest()[:16], dtype="<u4")
    return np.random.default_rng(np.random.SeedSequence([int(seed), *(int(w) for w in words), int(frame)]))


# --- statistics -----------------------------------------------------------------------------------------------
def _dist(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, np.float64)
    p10, med, p90 = np.percentile(v, [10, 50, 90])
    return {
        "mean": round(float(v.mean()), 4),
        "min": round(float(v.min()), 4),
        "p10": round(float(p10), 4),
        "median": round(float(med), 4),
        "p90": round(float(p90), 4),
        "max": round(float(v.max()), 4),
    }


def shape_statistics(frames: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per shape kind (e.g. ``polygon-concave``): type, count and the distributions (mean, min, p10, median,
    p90, max) of area (pixels), solidity and eccentricity of the shapes as drawn (after clipping)."""
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for fr in frames:
        for s in fr["shapes"]:
            by_kind.setdefault(s["kind"], []).append(s)
    out: dict[str, Any] = {}
    for shape_type, kinds in KINDS.items():
        for kind in kinds:
            items = by_kind.get(kind)
            if not items:
                continue
            out[kind] = {
                "type": shape_type,
                "count": len(items),
                "area": _dist([s["area"] for s in items]),
                "solidity": _dist([s["solidity"] for s in items]),
                "eccentricity": _dist([s["eccentricity"] for s in items]),
            }
    return out


def _summary(frames: Sequence[dict[str, Any]], classes: ClassMap) -> dict[str, Any]:
    cov = [f["coverage"] for f in frames]
    pixels: dict[str, int] = {}
    frames_with: dict[str, int] = {}
    for f in frames:
        for c, n in f["classes"].items():
            pixels[c] = pixels.get(c, 0) + n
            frames_with[c] = frames_with.get(c, 0) + 1
    order = [str(c) for c in classes.ids]
    return {
        "frames": len(frames),
        "frames_without_definitive_area": sum(1 for f in frames if f["definitive_fraction"] == 0),
        "frames_below_coverage": sum(1 for f in frames if f["below_coverage"]),
        "coverage": {
            "mean": round(float(np.mean(cov)), 6),
            "min": round(float(np.min(cov)), 6),
            "max": round(float(np.max(cov)), 6),
        },
        "shapes": sum(len(f["shapes"]) for f in frames),
        "class_pixels": {c: pixels[c] for c in order if c in pixels},
        "class_frames": {c: frames_with[c] for c in order if c in frames_with},
    }


# --- a collection -------------------------------------------------------------------------------------------------
def _read_frame(trial: Trial, source: str, frame: int, classes: ClassMap) -> tuple[np.ndarray, np.ndarray | None]:
    label = read_label(trial.frame_path(source, frame), classes=classes)
    confidence = None
    if source == "labels":
        confidence = read_label(trial.frame_path("confidence", frame), shape=label.shape)
    return label, confidence


def _trial_problem(trial: Trial, source: str) -> str | None:
    """Why ``trial`` cannot be processed from ``source`` (None if it can)."""
    folder = trial.folder(source)
    if not folder.is_dir():
        return f"trial {trial.id}: no {source}/ folder ({folder})"
    frames = trial.frames_in(source)
    if not frames:
        return f"trial {trial.id}: no label PNGs in {folder}"
    if source == "labels":
        conf = trial.folder("confidence")
        if not conf.is_dir():
            return f"trial {trial.id}: propagated labels without a confidence/ folder ({conf})"
        missing = [frame_name(i) for i in frames if not trial.frame_path("confidence", i).is_file()]
        if missing:
            return (f"trial {trial.id}: {len(missing)} frame(s) of labels/ have no confidence PNG, "
                    f"e.g. {conf / missing[0]}.png")
    return None


def _partial_trial(
    trial: Trial, source: str, classes: ClassMap, params: PartialParams, seed: int, overwrite: bool
) -> dict[str, Any]:
    frames = trial.frames_in(source)
    json_path = trial.dir / "partial.json"
    records: list[dict[str, Any]] = []
    warned = 0
    with atomic_file(json_path, overwrite=overwrite) as json_tmp, atomic_dir(trial.folder("partial"), overwrite) as tmp:
        for i in track(frames, f"partial labels {trial.id}"):
            label, confidence = _read_frame(trial, source, i, classes)
            mask, rep = make_partial_mask(label, confidence, classes, frame_rng(seed, trial.id, i), params)
            if "warning" in rep:
                warned += 1
                if warned <= _WARN_FRAMES:
                    warn(f"trial {trial.id} frame {frame_name(i)}: {rep['warning']}")
            write_label(tmp / f"{frame_name(i)}.png", mask)
            records.append({"frame": i, **rep})
        if warned == len(frames):
            sizes = []
            for i in frames:
                label, confidence = _read_frame(trial, source, i, classes)
                sizes.append(largest_margin(label, classes, confidence, params.confidence_threshold))
            raise CtemError(
                f"trial {trial.id}: no definitive area in any of its {len(frames)} frames of {source}/ at "
                f"--margin {params.margin}"
                + (f" and --confidence-threshold {params.confidence_threshold}" if source == "labels" else "")
                + f" (the largest margin any frame allows is {max(sizes)} px); nothing written for this trial"
            )
        if warned > _WARN_FRAMES:
            warn(f"trial {trial.id}: {warned} of {len(frames)} frames have no definitive area (empty partial labels)")
        report = {
            "version": 1,
            "trial": trial.id,
            "source": source,
            "ignore_index": classes.ignore_index,
            "params": {
                "coverage": list(params.coverage),
                "margin": int(params.margin),
                "shapes": list(params.shapes),
                "per_class": bool(params.per_class),
                "seed": int(seed),
                "confidence_threshold": params.confidence_threshold if source == "labels" else None,
            },
            "summary": _summary(records, classes),
            "shape_stats": shape_statistics(records),
            "frames": records,
        }
        obj = json.loads(dumps(report))
        validate(obj, SCHEMA, str(json_path))
        json_tmp.write_text(dumps(obj))
    return report


def make_partial_collection(
    root: Path | str,
    trials: Sequence[str] | None = None,
    source: str = "labels",
    coverage: tuple[float, float] = (0.05, 0.30),
    margin: int = 8,
    shapes: Sequence[str] = SHAPE_TYPES,
    per_class: bool = False,
    seed: int = 0,
    overwrite: bool = False,
    confidence_threshold: float = 0.9,
) -> dict[str, Any]:
    """Write ``trials/<t>/partial/<frame>.png`` and ``trials/<t>/partial.json`` for every frame of the
    ``source`` folder (``labels`` with ``confidence``, ``ground_truth`` or ``annotations``) of the named
    trials (all when None). Each trial's outputs appear at once (built aside, then renamed).

    With ``trials`` None, trials without the source folder are skipped with a warning; a named trial
    without it is an error. Trials that cannot be produced (missing folders, label values outside the class
    map, no definitive area in any frame) are reported together in one CtemError after the others are
    written. Returns {"source", "trials": [per-trial summary with "trial" and "path"], "skipped": [ids]}.
    """
    if source not in SOURCES:
        raise CtemError(f"--source {source!r}: must be one of {', '.join(SOURCES)}")
    params = PartialParams(
        coverage=(float(coverage[0]), float(coverage[1])),
        margin=int(margin),
        shapes=tuple(shapes),
        per_class=bool(per_class),
        confidence_threshold=float(confidence_threshold),
    )
    params.check()
    if int(seed) < 0:
        raise CtemError(f"--seed {seed}: must be >= 0")
    coll = Collection.open(root)
    classes = coll.classes
    selected = coll.trials(list(dict.fromkeys(trials)) if trials else None)  # each named trial once
    failures: list[str] = []
    todo: list[Trial] = []
    skipped: list[str] = []
    for t in selected:
        problem = _trial_problem(t, source)
        if problem is None:
            todo.append(t)
        elif trials:
            failures.append(problem)
        elif not t.folder(source).is_dir():
            skipped.append(t.id)
        else:
            failures.append(problem)
    if skipped:
        warn(f"skipped {len(skipped)} trial(s) without a {source}/ folder: {', '.join(skipped)}")
    if not todo and not failures:
        ids = ", ".join(coll.trial_ids()) or "none"
        raise CtemError(f"{coll.root}: no trial has a {source}/ folder (trials: {ids})")
    for t in todo:  # refuse before doing any work
        check_overwrite(t.folder("partial"), overwrite)
        check_overwrite(t.dir / "partial.json", overwrite)

    done: list[dict[str, Any]] = []
    for t in todo:
        try:
            rep = _partial_trial(t, source, classes, params, seed, overwrite)
        except CtemError as e:
            msg = str(e)
            failures.append(msg if msg.startswith(f"trial {t.id}") else f"trial {t.id}: {msg}")
            continue
        s = rep["summary"]
        info(f"trial {t.id}: {s['frames']} partial labels, mean coverage {100 * s['coverage']['mean']:.1f} %, "
             f"{s['shapes']} shapes -> {t.folder('partial')}")
        done.append({"trial": t.id, "path": str(t.folder("partial")), **s})
    if failures:
        head = f"{len(failures)} of {len(selected)} trial(s) produced nothing" + (
            f" ({len(done)} written)" if done else ""
        )
        raise CtemError(f"{head}: " + "; ".join(failures))
    return {"source": source, "trials": done, "skipped": skipped}
