"""The files of an annotation task, per tool: CVAT "Segmentation mask 1.1", LabelMe JSON, a plain folder.

* CVAT (a zip, the layout of CVAT's own "Segmentation mask 1.1" export with images, which is Pascal VOC's):
  ``labelmap.txt`` (``name:r,g,b::`` per line, CVAT's ``background:0,0,0::`` first: it marks pixels without
  a label), ``JPEGImages/<name>.png`` (lossless, despite the folder's name), ``SegmentationClass/<name>.png``
  (RGB, a class's colour per pixel, (0, 0, 0) where unlabelled), ``SegmentationObject/<name>.png`` (RGB, one
  instance per class present, in class-id order, painted with the Pascal VOC colour map: instance k has
  colour k of it, 0 = none), ``ImageSets/Segmentation/default.txt`` (one name per line). Masks stay masks.
* LabelMe: ``<name>.png`` and ``<name>.json`` beside it (``shapes``: polygons of the outer contour of every
  connected region, simplified to at most 1 px deviation (Douglas-Peucker, finer where that would change more
  than 0.1 % of the region's pixels), listed largest first). LabelMe
  draws later shapes over earlier ones, so a hole of a region is kept by the region inside it, listed after
  it, and an unlabelled hole by a shape labelled ``__ignore__`` (labelme's own convention for "no class").
  Regions of one or two boundary pixels become rectangles (a polygon needs three points).
* folder: ``images/<name>.png`` and ``masks/<name>.png`` (index PNGs: class ids, 255 = unlabelled).
"""

from __future__ import annotations

import io
import zipfile
from typing import Any

import cv2
import numpy as np
from PIL import Image, ImageDraw

from ctem.io.exporters.task import CVAT_BACKGROUND, LABELME_IGNORE

LABELME_VERSION = "5.4.1"
"""The LabelMe file version written (the JSON layout of labelme 5)."""
SIMPLIFY_PX = 1.0
"""Largest distance (px) of a contour pixel from its simplified polygon."""
SIMPLIFY_TOLERANCE = 0.001
"""Largest share of a region's pixels that its simplified polygon may add or drop; where Douglas-Peucker at
``SIMPLIFY_PX`` changes more (thin or jagged regions), a finer simplification is used."""
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed member times: the same export gives the same zip bytes


def png_bytes(image: np.ndarray, mode: str) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image), mode=mode).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def voc_colormap(n: int = 256) -> np.ndarray:
    """(n, 3) uint8: the Pascal VOC colour map (index k -> colour; 0 is black)."""
    cmap = np.zeros((n, 3), np.uint8)
    for k in range(n):
        c, r, g, b = k, 0, 0, 0
        for j in range(7, -1, -1):
            r |= ((c >> 0) & 1) << j
            g |= ((c >> 1) & 1) << j
            b |= ((c >> 2) & 1) << j
            c >>= 3
        cmap[k] = (r, g, b)
    return cmap


def cvat_palette(classes: list[dict[str, Any]]) -> np.ndarray:
    """(256, 3) uint8: class id -> its export colour; every other value (255, unused ids) -> (0, 0, 0)."""
    lut = np.zeros((256, 3), np.uint8)
    for c in classes:
        lut[c["id"]] = c["export_color"]
    return lut


def labelmap_text(classes: list[dict[str, Any]]) -> str:
    lines = ["# label:color_rgb:parts:actions", f"{CVAT_BACKGROUND}:0,0,0::"]
    lines += [f"{c['export_name']}:{','.join(str(v) for v in c['export_color'])}::" for c in classes]
    return "\n".join(lines) + "\n"


def class_mask(label: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) CVAT class colours."""
    return palette[label]


def object_mask(label: np.ndarray, ignore: int) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) VOC instance colours: one instance per class present (ids ascending)."""
    present = [int(v) for v in np.unique(label) if v != ignore]
    index = np.zeros(256, np.uint8)
    for k, v in enumerate(present, 1):
        index[v] = k
    return voc_colormap()[index[label]]


def write_zip(entries: dict[str, bytes]) -> bytes:
    """A deflated zip of ``entries`` (member name -> bytes) in name order, with fixed times."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, _ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, entries[name])
    return buf.getvalue()


# --- LabelMe polygons ------------------------------------------------------------------------------------
def _points(c: np.ndarray) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in c.reshape(-1, 2)]


def _fill(points: np.ndarray, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """(h, w) bool: the polygon ``points`` (n, 2) drawn as LabelMe's readers draw it (PIL, outline and fill)."""
    canvas = Image.new("1", (w, h), 0)
    pts = [(float(x - x0), float(y - y0)) for x, y in points.reshape(-1, 2)]
    if len(pts) >= 3:
        ImageDraw.Draw(canvas).polygon(pts, outline=1, fill=1)
    return np.asarray(canvas, bool)


def _simplify(c: np.ndarray) -> np.ndarray:
    """The contour ``c`` (n, 1, 2) simplified as much as ``SIMPLIFY_PX`` allows while its drawn polygon stays
    the region it outlines (at most ``SIMPLIFY_TOLERANCE`` of its pixels change): Douglas-Peucker at
    ``SIMPLIFY_PX``, else half of it, else only the runs of collinear pixels merged (lossless)."""
    x, y, w, h = cv2.boundingRect(c)
    x0, y0, w, h = x - 2, y - 2, w + 4, h + 4
    exact = np.zeros((h, w), np.uint8)
    cv2.drawContours(exact, [c - np.array([x0, y0], np.int32)], -1, 1, thickness=cv2.FILLED)
    exact = exact.astype(bool)
    allowed = SIMPLIFY_TOLERANCE * np.count_nonzero(exact)
    for eps in (SIMPLIFY_PX, SIMPLIFY_PX / 2, 0.0):
        simple = cv2.approxPolyDP(c, eps, True) if eps > 0 else _collinear_merged(c)
        if len(simple) < 3:
            continue
        if eps == 0.0 or np.count_nonzero(_fill(simple, x0, y0, w, h) != exact) <= allowed:
            return simple
    return c


def _collinear_merged(c: np.ndarray) -> np.ndarray:
    """``c`` without the points that lie on a straight run between their neighbours (no pixel changes)."""
    p = c.reshape(-1, 2)
    if len(p) < 3:
        return c
    prev, nxt = np.roll(p, 1, 0), np.roll(p, -1, 0)
    d1, d2 = p - prev, nxt - p
    keep = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] != 0) | (np.einsum("ij,ij->i", d1, d2) <= 0)
    return p[keep].reshape(-1, 1, 2) if np.count_nonzero(keep) >= 3 else c


def label_shapes(label: np.ndarray, names: dict[int, str], ignore: int) -> list[dict[str, Any]]:
    """LabelMe shapes that redraw ``label`` (H, W) when painted in order, later over earlier.

    Every connected region (8-connected) of every value, unlabelled ones included (label ``__ignore__``), gives
    the polygon of its outer contour, simplified to ``SIMPLIFY_PX``; shapes come largest (by polygon area)
    first, so a region comes before the regions in its holes. ``names``: class id -> label name.
    """
    found: list[tuple[float, int, int, dict[str, Any]]] = []
    for value in np.unique(label).tolist():
        mask = (label == value).astype(np.uint8)
        contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hierarchy is None:
            continue
        name = LABELME_IGNORE if value == ignore else names[int(value)]
        for k, c in enumerate(contours):
            if hierarchy[0][k][3] != -1:  # a hole: drawn by what lies in it
                continue
            simple = _simplify(c)
            if len(simple) >= 3:
                shape = {"label": name, "points": _points(simple), "group_id": None, "description": "",
                         "shape_type": "polygon", "flags": {}, "mask": None}
            else:
                x, y, w, h = cv2.boundingRect(c)
                shape = {"label": name, "points": [[float(x), float(y)], [float(x + w - 1), float(y + h - 1)]],
                         "group_id": None, "description": "", "shape_type": "rectangle", "flags": {},
                         "mask": None}
            area = abs(float(cv2.contourArea(simple))) if len(simple) >= 3 else 0.0
            found.append((-area, -len(c), len(found), shape))
    found.sort(key=lambda t: t[:3])
    return [s for *_, s in found]


def labelme_json(image_name: str, shape: tuple[int, int], shapes: list[dict[str, Any]]) -> dict[str, Any]:
    return {"version": LABELME_VERSION, "flags": {}, "shapes": shapes, "imagePath": image_name, "imageData": None,
            "imageHeight": int(shape[0]), "imageWidth": int(shape[1])}


__all__ = ["LABELME_VERSION", "SIMPLIFY_PX", "class_mask", "cvat_palette", "label_shapes", "labelmap_text",
           "labelme_json", "object_mask", "png_bytes", "voc_colormap", "write_zip"]
