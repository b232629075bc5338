"""Decoders of foreign annotations (see :mod:`ctem.io.importers.annotations` for the formats): the class mapping,
index PNGs, CVAT colour masks and ``labelmap.txt``, LabelMe JSON.

Files from elsewhere are hostile: a mask's declared size is checked against the frame it must match before its
pixels are decoded (:func:`check_image_size`), a LabelMe file is read as strict JSON of bounded size
(:func:`ctem.io.exporters.task.load_json`), and every fault is one CtemError line naming the file and the field.
A LabelMe file's ``imagePath`` and ``imageData`` are never opened or decoded: ctem draws the shapes on a canvas of
the frame's size; in a task, ``imagePath`` must be the plain name of the task's image of that frame.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ctem.errors import CtemError
from ctem.io import inputs
from ctem.io.classes import ClassMap
from ctem.io.exporters.task import LABELME_IGNORE, load_json
from ctem.io.labels import read_label, read_rgb
from ctem.io.names import plain_name, renamed
from ctem.io.schema import read_json

log = logging.getLogger(__name__)

SCHEMA = "class_mapping"
CVAT_BACKGROUND = ("background", (0, 0, 0))
MAX_SHAPES = 100_000
"""Most shapes of one LabelMe file."""
MAX_POINTS = 1_000_000
"""Most points of all shapes of one LabelMe file together."""
MAX_LABELMAP_BYTES = 1 << 20
"""Largest CVAT ``labelmap.txt`` read (1 MiB)."""


def image_size(path: Path, where: str | None = None) -> tuple[int, int]:
    """(H, W) that the image ``path`` declares in its header, read without decoding its pixels (refused over
    :data:`ctem.io.inputs.MAX_PIXELS`, or when it is not a regular file); ``where`` names it in errors."""
    try:
        return inputs.image_size(path, "mask")
    except CtemError as e:
        raise CtemError(renamed(e, path, where) if where else str(e)) from None


def check_image_size(path: Path, shape: tuple[int, int] | None, where: str | None = None,
                     frame: str = "the frame") -> None:
    """Refuse an image whose header declares another size than the frame's ``shape`` (H, W), before decoding it
    (``frame`` names the frame in the message); ``shape`` None: only refuse absurd sizes and unreadable headers."""
    h, w = image_size(path, where)
    if shape is not None and (h, w) != tuple(shape):
        raise CtemError(f"{where or path}: mask is {w}x{h} (WxH) but {frame} is {shape[1]}x{shape[0]}")


# --- class mapping ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClassMapping:
    """Foreign class names -> collection class ids (see the module doc)."""

    map: dict[str, str | None]
    source_ids: dict[int, str] | None
    where: str

    @classmethod
    def read(cls, path: Path | str) -> ClassMapping:
        obj = read_json(path, SCHEMA)
        ids = {int(k): v for k, v in obj["source_ids"].items()} if "source_ids" in obj else None
        if ids is not None:
            unnamed = sorted(set(ids.values()) - set(obj["map"]))
            if unnamed:
                raise CtemError(f"{path}: field map: source_ids name(s) {unnamed} that map does not send anywhere "
                                "(map them to a class or to null for ignore)")
        return cls(dict(obj["map"]), ids, str(path))

    def check(self, classes: ClassMap, collection: str) -> None:
        targets = sorted({v for v in self.map.values() if v is not None} - set(classes.names))
        if targets:
            raise CtemError(f"{self.where}: field map: target class(es) {targets} are not in the class map of "
                            f"{collection} (has {', '.join(classes.names)})")

    def id_of(self, name: str, classes: ClassMap, where: str) -> int:
        if name not in self.map:
            raise CtemError(f"{where}: class {name!r} is not in the class map {self.where} "
                            "(map it to a class, or to null to ignore it)")
        target = self.map[name]
        return classes.ignore_index if target is None else classes.id_of(target)


def name_to_id(name: str, classes: ClassMap, mapping: ClassMapping | None, where: str) -> int:
    if mapping is not None:
        return mapping.id_of(name, classes, where)
    if name not in classes.names:
        raise CtemError(f"{where}: class {name!r} is not a class of the collection ({', '.join(classes.names)}); "
                        "pass --class-map FILE to map foreign names")
    return classes.id_of(name)


# --- decoders -------------------------------------------------------------------------------------
def index_lut(classes: ClassMap, mapping: ClassMapping) -> tuple[np.ndarray, np.ndarray]:
    """(256,) uint8 foreign index -> class id, and (256,) bool: index is known."""
    if mapping.source_ids is None:
        raise CtemError(f"{mapping.where}: index PNG masks need field source_ids (index -> foreign class name)")
    lut = np.full(256, classes.ignore_index, np.uint8)
    known = np.zeros(256, bool)
    known[255] = True
    for k, name in mapping.source_ids.items():
        lut[k] = mapping.id_of(name, classes, mapping.where)
        known[k] = True
    return lut, known


def decode_index_png(path: Path, classes: ClassMap, mapping: ClassMapping | None,
                     shape: tuple[int, int] | None = None, where: str | None = None) -> np.ndarray:
    """An index PNG -> (H, W) uint8 collection label map; ``shape``: the frame's (H, W), checked before decoding;
    ``where`` names the file in errors."""
    where = where or str(path)
    check_image_size(path, shape, where)
    try:
        raw = read_label(path, shape)
    except CtemError as e:
        raise CtemError(renamed(e, path, where)) from None
    if mapping is None:
        classes.check_labels(raw, where)
        return raw
    lut, known = index_lut(classes, mapping)
    present = np.unique(raw)
    bad = present[~known[present]]
    if bad.size:
        raise CtemError(f"{where}: mask values {bad.tolist()} have no name in field source_ids of {mapping.where}")
    return lut[raw]


def read_labelmap(path: Path, where: str | None = None) -> dict[tuple[int, int, int], str]:
    """CVAT ``labelmap.txt`` -> {(r, g, b): name}; ``where`` names it in errors."""
    shown = where or str(path)
    if not path.is_file():
        raise CtemError(f"{shown}: file not found (a CVAT Segmentation mask 1.1 export has labelmap.txt)")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_LABELMAP_BYTES + 1)
        text = data.decode("utf-8")
    except OSError as e:
        raise CtemError(f"{shown}: cannot read ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise CtemError(f"{shown}: not UTF-8 text (byte {e.start})") from None
    if len(data) > MAX_LABELMAP_BYTES:
        raise CtemError(f"{shown}: larger than {MAX_LABELMAP_BYTES >> 20} MiB, the limit for a label map")
    path = shown  # type: ignore[assignment]  # errors below name the file as shown
    out: dict[tuple[int, int, int], str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(":")
        if len(parts) < 2:
            raise CtemError(f"{path}, line {n}: expected 'name:r,g,b:parts:actions'")
        try:
            rgb = tuple(int(v) for v in parts[1].split(","))
        except ValueError:
            raise CtemError(f"{path}, line {n}: colour {parts[1]!r} is not r,g,b") from None
        if len(rgb) != 3 or not all(0 <= v <= 255 for v in rgb):
            raise CtemError(f"{path}, line {n}: colour {parts[1]!r} is not r,g,b in 0-255")
        if rgb in out:
            raise CtemError(f"{path}, line {n}: colour {parts[1]} is used by {out[rgb]!r} and {parts[0]!r}")
        out[rgb] = parts[0]
    if not out:
        raise CtemError(f"{path}: no labels")
    return out


def cvat_lut(labelmap: dict[tuple[int, int, int], str], classes: ClassMap, mapping: ClassMapping | None,
             where: str) -> dict[int, int]:
    """{packed colour r<<16|g<<8|b: class id} of a CVAT label map."""
    out = {}
    for rgb, name in labelmap.items():
        if (name, rgb) == CVAT_BACKGROUND and (mapping is None or name not in mapping.map):
            cid = classes.ignore_index
        else:
            cid = name_to_id(name, classes, mapping, where)
        out[(rgb[0] << 16) | (rgb[1] << 8) | rgb[2]] = cid
    return out


def decode_cvat_mask(path: Path, lut: dict[int, int], labelmap_path: Path | str,
                     shape: tuple[int, int] | None = None, where: str | None = None) -> np.ndarray:
    """A CVAT colour mask -> (H, W) uint8 class ids (``lut`` of :func:`cvat_lut`); ``shape``: the frame's (H, W),
    checked before decoding."""
    check_image_size(path, shape, where)
    try:
        rgb = read_rgb(path).astype(np.int32)
    except CtemError as e:
        raise CtemError(renamed(e, path, where) if where else str(e)) from None
    path = where or path  # type: ignore[assignment]
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    colours, inverse = np.unique(packed, return_inverse=True)
    unknown = [c for c in colours.tolist() if c not in lut]
    if unknown:
        c = unknown[0]
        ys, xs = np.nonzero(packed == c)
        raise CtemError(f"{path}: colour {(c >> 16) & 255},{(c >> 8) & 255},{c & 255} at pixel (x {xs[0]}, y {ys[0]}) "
                        f"is not in {labelmap_path} ({len(unknown)} unknown colour(s))")
    ids = np.array([lut[c] for c in colours.tolist()], np.uint8)
    return ids[inverse.reshape(packed.shape)]


def decode_labelme(path: Path, classes: ClassMap, mapping: ClassMapping | None,
                   shape: tuple[int, int], names: dict[str, int] | None = None, where: str | None = None,
                   image: str | None = None) -> np.ndarray:
    """A LabelMe JSON -> (H, W) uint8 label map of ``shape`` (unlabelled where no shape covers a pixel, or where
    a later shape labelled ``__ignore__`` covers it); ``names`` (a task's: name -> class id) replaces the
    class mapping. Points must be finite and lie in the image (one pixel of slack). ``where`` names the file in
    errors; ``image`` (a task's image name of the frame): the name field imagePath must give, if it is there."""
    obj = load_json(path, where or str(path), constants=True)
    path = where or path  # type: ignore[assignment]  # errors name the file as shown
    if not isinstance(obj, dict) or not isinstance(obj.get("shapes"), list):
        raise CtemError(f"{path}: not a LabelMe file (no 'shapes' list)")
    if image is not None and obj.get("imagePath") is not None:
        named = plain_name(obj["imagePath"], "field imagePath", str(path))
        if named != image:
            raise CtemError(f"{path}: field imagePath {named!r} is not the task's image of this frame ({image!r})")
    if len(obj["shapes"]) > MAX_SHAPES:
        raise CtemError(f"{path}: field shapes: {len(obj['shapes'])} shapes, more than the limit of {MAX_SHAPES}")
    H, W = shape
    h, w = obj.get("imageHeight"), obj.get("imageWidth")
    if (h is not None and h != H) or (w is not None and w != W):
        raise CtemError(f"{path}: imageWidth x imageHeight {w}x{h} does not match the frame size {W}x{H}")
    canvas = Image.new("L", (W, H), classes.ignore_index)
    draw = ImageDraw.Draw(canvas)
    skipped = total = 0
    for k, s in enumerate(obj["shapes"]):
        where = f"{path}: shapes[{k}]"
        if not isinstance(s, dict) or "label" not in s or "points" not in s:
            raise CtemError(f"{where}: a shape needs 'label' and 'points'")
        kind = s.get("shape_type") or "polygon"
        if not isinstance(s["points"], list) or not all(isinstance(p, list) and len(p) == 2 and
                                                        all(_is_number(v) for v in p) for p in s["points"]):
            raise CtemError(f"{where}: field points must be a list of [x, y] numbers")
        total += len(s["points"])
        if total > MAX_POINTS:
            raise CtemError(f"{where}: field points: more than {MAX_POINTS} points in the file, the limit")
        try:
            pts = [(float(x), float(y)) for x, y in s["points"]]
        except (TypeError, ValueError, OverflowError):
            raise CtemError(f"{where}: field points must be a list of [x, y] finite numbers") from None
        for n, (x, y) in enumerate(pts):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise CtemError(f"{where}: field points[{n}] = [{x}, {y}] is not finite")
            if not (-1.0 <= x <= W and -1.0 <= y <= H):
                raise CtemError(f"{where}: field points[{n}] = [{x:g}, {y:g}] lies outside the {W}x{H} image "
                                "(by more than a pixel)")
        if not isinstance(s["label"], str | int | float) or isinstance(s["label"], bool):
            raise CtemError(f"{where}: field label must be a class name, got {type(s['label']).__name__}")
        if str(s["label"]) == LABELME_IGNORE:
            cid = classes.ignore_index
        elif names is not None:
            if str(s["label"]) not in names:
                raise CtemError(f"{where}: class {s['label']!r} is not in the task's class map "
                                f"({', '.join(names)})")
            cid = names[str(s["label"])]
        else:
            cid = name_to_id(str(s["label"]), classes, mapping, where)
        if kind == "polygon":
            if len(pts) < 3:
                raise CtemError(f"{where}: a polygon needs at least 3 points, got {len(pts)}")
            draw.polygon(pts, outline=cid, fill=cid)
        elif kind == "rectangle":
            if len(pts) != 2:
                raise CtemError(f"{where}: a rectangle needs 2 points, got {len(pts)}")
            (x0, y0), (x1, y1) = pts
            draw.rectangle([min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)], outline=cid, fill=cid)
        elif kind == "circle":
            if len(pts) != 2:
                raise CtemError(f"{where}: a circle needs 2 points (centre, rim), got {len(pts)}")
            (cx, cy), (px, py) = pts
            r = float(np.hypot(px - cx, py - cy))
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=cid, fill=cid)
        else:
            skipped += 1
    if skipped:
        log.warning(f"{path}: {skipped} shape(s) without area (line, point, ...) skipped")
    return np.asarray(canvas).copy()


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


__all__ = ["CVAT_BACKGROUND", "MAX_LABELMAP_BYTES", "MAX_POINTS", "MAX_SHAPES", "SCHEMA", "ClassMapping",
           "check_image_size", "cvat_lut", "decode_cvat_mask", "decode_index_png", "decode_labelme", "image_size",
           "index_lut", "name_to_id", "read_labelmap"]
