"""Random shapes for partial labels: polygons (convex and concave), rotated ellipses and rectangles, blobs of
thresholded smooth noise and brush strokes (random walks of varying width).

Every generator takes a random generator and a requested area in pixels and returns a :class:`Shape`: a
small boolean raster of about that area with an *anchor* pixel that lies inside the shape (the pixel that
is placed on a seed pixel of the frame). Areas are exact for polygons, ellipses and rectangles up to
rasterisation; blobs and strokes come close (blobs keep one connected piece, strokes overlap themselves).

:func:`shape_stats` measures a raster the way ``skimage.measure.regionprops`` does (area = pixel count,
solidity = area / area of the filled convex hull, eccentricity from the second central moments), fast
enough to run on every shape drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

SHAPE_TYPES = ("polygon", "ellipse", "blob", "stroke", "rectangle")
"""The shape types partial labels draw (``PartialParams.shapes``)."""

KINDS = {
    "polygon": ("polygon-convex", "polygon-concave"),
    "ellipse": ("ellipse",),
    "blob": ("blob",),
    "stroke": ("stroke-curve", "stroke-scribble"),
    "rectangle": ("rectangle",),
}
"""The finer kinds each shape type draws (equally often); statistics are reported per kind."""


@dataclass(frozen=True)
class Shape:
    """A rasterised shape.

    ``mask``: (h, w) bool; ``anchor``: (row, col) of a pixel with ``mask[anchor]`` true; ``type`` one of
    :data:`SHAPE_TYPES`, ``kind`` one of its :data:`KINDS`.
    """

    mask: np.ndarray
    anchor: tuple[int, int]
    type: str
    kind: str


# --- helpers ---------------------------------------------------------------------------------------
def _rotation(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _shoelace(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _angles(rng: np.random.Generator, n: int, max_gap: float) -> np.ndarray:
    """``n`` sorted angles in [0, 2 pi) whose circular gaps are all below ``max_gap`` (a star around 0)."""
    for _ in range(50):
        gaps = rng.dirichlet(np.full(n, 2.5)) * (2 * math.pi)
        if gaps.max() < max_gap:
            break
    else:  # evenly spaced with jitter: always valid
        gaps = np.full(n, 2 * math.pi / n)
    return (rng.uniform(0, 2 * math.pi) + np.concatenate([[0.0], np.cumsum(gaps[:-1])])) % (2 * math.pi)


def _fill_polygon(pts: np.ndarray, area: float, convex: bool) -> tuple[np.ndarray, tuple[int, int]]:
    """Scale the polygon ``pts`` (k, 2) x/y around the origin to ``area`` and rasterise it."""
    scale = math.sqrt(area / max(_shoelace(pts), 1e-9))
    pts = pts * scale
    lo = np.floor(pts.min(axis=0)) - 1
    hi = np.ceil(pts.max(axis=0)) + 1
    w, h = int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1
    canvas = np.zeros((h, w), np.uint8)
    shift = 4  # sub-pixel vertex positions
    ipts = np.round((pts - lo) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    if convex:
        cv2.fillConvexPoly(canvas, ipts, 1, lineType=cv2.LINE_8, shift=shift)
    else:
        cv2.fillPoly(canvas, [ipts], 1, lineType=cv2.LINE_8, shift=shift)
    anchor = (int(round(-lo[1])), int(round(-lo[0])))  # the origin: inside a star-shaped polygon
    canvas[anchor] = 1
    return canvas.astype(bool), anchor


def _aniso(rng: np.random.Generator, pts: np.ndarray, max_ratio: float) -> np.ndarray:
    """Stretch along x by a random ratio and rotate by a random angle. ``pts``: (k, 2)."""
    ratio = rng.uniform(1.0, max_ratio)
    pts = pts * np.array([math.sqrt(ratio), 1.0 / math.sqrt(ratio)])
    return pts @ _rotation(rng.uniform(0, math.pi)).T


# --- generators --------------------------------------------------------------------------------------
def convex_polygon(rng: np.random.Generator, area: float) -> Shape:
    """A convex polygon of 3-9 vertices, stretched up to 1:3 and rotated."""
    n = int(rng.integers(3, 10))
    ang = _angles(rng, n, max_gap=0.9 * math.pi)
    rad = rng.uniform(0.75, 1.0, n)
    pts = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    pts = _aniso(rng, pts, 3.0)
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    mask, anchor = _fill_polygon(hull, area, convex=True)
    return Shape(mask, anchor, "polygon", "polygon-convex")


def concave_polygon(rng: np.random.Generator, area: float) -> Shape:
    """A star-shaped concave polygon of 5-14 vertices: radii alternate between outer and deep inner ones."""
    n = int(rng.integers(5, 15))
    ang = _angles(rng, n, max_gap=0.8 * math.pi)
    outer = rng.uniform(0.7, 1.0, n)
    inner = rng.uniform(0.15, 0.6, n)
    rad = np.where(np.arange(n) % 2 == 0, outer, inner)
    pts = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    pts = _aniso(rng, pts, 2.5)
    mask, anchor = _fill_polygon(pts, area, convex=False)
    return Shape(mask, anchor, "polygon", "polygon-concave")


def ellipse(rng: np.random.Generator, area: float) -> Shape:
    """A rotated ellipse with axis ratio 1-4."""
    ratio = rng.uniform(1.0, 4.0)
    b = math.sqrt(area / (math.pi * ratio))
    a = ratio * b
    theta = rng.uniform(0, 180)
    r = int(math.ceil(a)) + 2
    canvas = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    shift = 4
    cv2.ellipse(
        canvas,
        (r << shift, r << shift),
        (max(1, int(round(a * (1 << shift)))), max(1, int(round(b * (1 << shift))))),
        theta,
        0,
        360,
        1,
        thickness=-1,
        lineType=cv2.LINE_8,
        shift=shift,
    )
    canvas[r, r] = 1
    return _crop(Shape(canvas.astype(bool), (r, r), "ellipse", "ellipse"))


def rectangle(rng: np.random.Generator, area: float) -> Shape:
    """A rotated rectangle with aspect ratio 1-4."""
    ratio = rng.uniform(1.0, 4.0)
    h = math.sqrt(area / ratio)
    w = ratio * h
    pts = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    pts = pts @ _rotation(rng.uniform(0, math.pi)).T
    mask, anchor = _fill_polygon(pts, area, convex=True)
    return Shape(mask, anchor, "rectangle", "rectangle")


def blob(rng: np.random.Generator, area: float) -> Shape:
    """A blob: smooth noise (a coarse random grid, bicubically upsampled) minus a radial fall-off,
    thresholded so that about ``area`` pixels remain; the connected piece around the maximum is kept.
    Large blobs are thresholded on a field computed on at most 96 x 96 and interpolated up."""
    radius = math.sqrt(area / math.pi)
    size = int(2.8 * radius) + 5
    small = min(size, 96)
    g = int(rng.integers(3, 8))
    noise = cv2.resize(rng.standard_normal((g, g)).astype(np.float32), (small, small), interpolation=cv2.INTER_CUBIC)
    coord = (np.arange(small, dtype=np.float32) - (small - 1) / 2.0) * np.float32(size / small / (1.4 * radius))
    field = rng.uniform(0.6, 1.6) * noise - (coord[:, None] ** 2 + coord[None, :] ** 2)
    k = int(min(max(1, round(area * (small / size) ** 2)), field.size))
    thr = np.partition(field.ravel(), field.size - k)[field.size - k]
    if small < size:
        field = cv2.resize(field, (size, size), interpolation=cv2.INTER_LINEAR)
    above = (field >= thr).astype(np.uint8)
    _, comp = cv2.connectedComponents(above, connectivity=8)
    peak = np.unravel_index(int(np.argmax(field)), field.shape)
    mask = comp == comp[peak]
    return _crop(Shape(mask, (int(peak[0]), int(peak[1])), "blob", "blob"))


def stroke(rng: np.random.Generator, area: float) -> Shape:
    """A brush stroke: a random walk of varying width, either a smooth wandering curve or a scribble that
    goes back and forth like a person hatching an area. The anchor is the start of the stroke."""
    side = math.sqrt(area)
    scribble = bool(rng.random() < 0.5)
    width = rng.uniform(max(3.0, side / 12.0), max(4.0, side / 3.5))
    length = max(4.0 * width, area / width)
    step = max(1.5, width / 2.0)
    n = int(min(max(8, length / step), 4000))
    if scribble:
        # zig-zag like a person hatching an area: legs of similar length, alternately forward at +beta and
        # back at pi - beta, so that the stroke drifts sideways with open wedges between the legs
        beta = rng.uniform(0.25, 0.6)
        leg = max(2, int(round(rng.uniform(4.0, 10.0) * width / step)))
        k = np.arange(n) // leg
        heading = np.where(k % 2 == 0, beta, math.pi - beta) + rng.normal(0, 0.05, n) + rng.uniform(0, 2 * math.pi)
    else:
        # wandering curve: curvature is itself a smooth random walk
        curv_scale = rng.uniform(0.5, 2.5) * 2 * math.pi / n
        curv = np.cumsum(rng.normal(0, curv_scale / 3.0, n)) + rng.uniform(-1, 1) * curv_scale
        heading = rng.uniform(0, 2 * math.pi) + np.cumsum(curv)
    path = np.cumsum(step * np.stack([np.cos(heading), np.sin(heading)], axis=1), axis=0)
    path = np.vstack([[0.0, 0.0], path])
    # width varies smoothly along the stroke, drawn in chunks of constant thickness
    n_chunks = int(min(12, max(2, n // 6)))
    widths = width * np.clip(1.0 + np.cumsum(rng.normal(0, 0.25, n_chunks)), 0.4, 1.8)
    pad = int(math.ceil(widths.max())) + 2
    lo = np.floor(path.min(axis=0)) - pad
    hi = np.ceil(path.max(axis=0)) + pad
    canvas = np.zeros((int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1), np.uint8)
    shift = 2
    ipath = np.round((path - lo) * (1 << shift)).astype(np.int32)
    bounds = np.linspace(0, len(ipath) - 1, n_chunks + 1).astype(int)
    for i in range(n_chunks):
        seg = ipath[bounds[i] : bounds[i + 1] + 1].reshape(-1, 1, 2)
        cv2.polylines(canvas, [seg], False, 1, thickness=max(1, int(round(widths[i]))), lineType=cv2.LINE_8,
                      shift=shift)
    anchor = (int(round(-lo[1])), int(round(-lo[0])))
    canvas[anchor] = 1
    kind = "stroke-scribble" if scribble else "stroke-curve"
    return _crop(Shape(canvas.astype(bool), anchor, "stroke", kind))


def _crop(shape: Shape) -> Shape:
    """Trim empty rows and columns around a shape, keeping the anchor."""
    rows = np.flatnonzero(shape.mask.any(axis=1))
    cols = np.flatnonzero(shape.mask.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    return Shape(shape.mask[r0:r1, c0:c1], (shape.anchor[0] - r0, shape.anchor[1] - c0), shape.type, shape.kind)


def random_shape(rng: np.random.Generator, shape_type: str, area: float) -> Shape:
    """A random shape of ``shape_type`` (one of :data:`SHAPE_TYPES`) of about ``area`` pixels (>= 1)."""
    area = max(1.0, float(area))
    if shape_type == "polygon":
        return convex_polygon(rng, area) if rng.random() < 0.5 else concave_polygon(rng, area)
    if shape_type == "ellipse":
        return ellipse(rng, area)
    if shape_type == "rectangle":
        return rectangle(rng, area)
    if shape_type == "blob":
        return blob(rng, area)
    if shape_type == "stroke":
        return stroke(rng, area)
    raise ValueError(f"unknown shape type {shape_type!r} (one of {', '.join(SHAPE_TYPES)})")


# --- measurements --------------------------------------------------------------------------------------
def shape_stats(mask: np.ndarray) -> tuple[int, float, float]:
    """(area, solidity, eccentricity) of the pixels of an (h, w) bool mask (all pieces together).

    area: pixel count; solidity: area / pixel count of the filled convex hull of the pixel centres (1 for
    a single pixel); eccentricity: sqrt(1 - l2 / l1) of the eigenvalues l1 >= l2 of the pixel coordinates'
    covariance (0 for a disc, towards 1 for a line), as in ``skimage.measure.regionprops``.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    area = int(cv2.countNonZero(m))
    if area == 0:
        return 0, 0.0, 0.0
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.convexHull(np.concatenate(contours, axis=0))
    hull_img = np.zeros_like(m)
    cv2.fillConvexPoly(hull_img, hull, 1)
    hull_area = max(area, int(cv2.countNonZero(hull_img | m)))
    mo = cv2.moments(m, binaryImage=True)
    a, b, c = mo["mu20"] / area, mo["mu11"] / area, mo["mu02"] / area
    root = math.sqrt(max(0.0, ((a - c) / 2.0) ** 2 + b * b))
    l1, l2 = (a + c) / 2.0 + root, (a + c) / 2.0 - root
    ecc = math.sqrt(max(0.0, 1.0 - l2 / l1)) if l1 > 0 else 0.0
    return area, area / hull_area, ecc
