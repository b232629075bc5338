"""Annotations from other tools into ``trials/<trial>/annotations/<frame>.png``.

Formats (``fmt``):

* ``png``: single-channel index PNGs. Without a class map their values must be the collection's class ids
  (255 = unlabelled); with one, ``source_ids`` names the values and ``map`` sends the names on.
* ``cvat``: a CVAT "Segmentation mask 1.1" export (folder or .zip): ``labelmap.txt`` lines
  ``name:r,g,b:parts:actions`` and RGB colour masks ``SegmentationClass/<image>.png``. A colour not in
  ``labelmap.txt`` is an error naming the file and the first pixel. CVAT's own ``background`` (0,0,0) is
  unlabelled unless the class map names it.
* ``labelme``: LabelMe JSON files (``shapes`` with ``label``, ``points``, ``shape_type`` polygon, rectangle
  or circle; other shape types have no area and are skipped). Shapes are drawn in file order, later over
  earlier, as LabelMe's own export does (PIL polygon fill); pixels under no shape are unlabelled.

Class-map file (schema ``class_mapping``): ``{"version": 1, "source_ids": {"0": "soil", ...},
"map": {"sand": "soil", "sky": "background", "unknown": null}}``; ``null`` = ignore (255); a foreign name
not in ``map`` is an error. Without a class map, foreign names must be the collection's class names.

Frames are matched by file name (``match="name"``): the stem of the annotated image equals the stem of a
frame's source colour image in the trial's ``import.json`` (also without a trailing ``.color``, ``_color``,
``-color``, ``_rgb`` or ``-rgb``), or else is the frame's 6-digit index; or by stamp (``match="stamp"``):
the last number in the stem, nearest frame stamp within ``max_dt`` seconds.
"""

from __future__ import annotations

import json
import re
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from ctem.console import track, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap
from ctem.io.importers.manifest import read_manifest
from ctem.io.importers.stamps import stamp_from_name
from ctem.io.labels import read_label, read_rgb, write_label
from ctem.io.layout import Collection, Trial, frame_index, frame_name
from ctem.io.schema import read_json

SCHEMA = "class_mapping"
FORMATS = ("png", "cvat", "labelme")
MATCH = ("name", "stamp")
_SUFFIX = re.compile(r"[._-](color|colour|rgb)$", re.IGNORECASE)
CVAT_BACKGROUND = ("background", (0, 0, 0))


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


def _name_to_id(name: str, classes: ClassMap, mapping: ClassMapping | None, where: str) -> int:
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


def decode_index_png(path: Path, classes: ClassMap, mapping: ClassMapping | None) -> np.ndarray:
    """An index PNG -> (H, W) uint8 collection label map."""
    raw = read_label(path)
    if mapping is None:
        classes.check_labels(raw, str(path))
        return raw
    lut, known = index_lut(classes, mapping)
    present = np.unique(raw)
    bad = present[~known[present]]
    if bad.size:
        raise CtemError(f"{path}: mask values {bad.tolist()} have no name in field source_ids of {mapping.where}")
    return lut[raw]


def read_labelmap(path: Path) -> dict[tuple[int, int, int], str]:
    """CVAT ``labelmap.txt`` -> {(r, g, b): name}."""
    if not path.is_file():
        raise CtemError(f"{path}: file not found (a CVAT Segmentation mask 1.1 export has labelmap.txt)")
    out: dict[tuple[int, int, int], str] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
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
            cid = _name_to_id(name, classes, mapping, where)
        out[(rgb[0] << 16) | (rgb[1] << 8) | rgb[2]] = cid
    return out


def decode_cvat_mask(path: Path, lut: dict[int, int], labelmap_path: Path) -> np.ndarray:
    rgb = read_rgb(path).astype(np.int32)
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
                   shape: tuple[int, int]) -> np.ndarray:
    """A LabelMe JSON -> (H, W) uint8 label map of ``shape`` (unlabelled where no shape covers a pixel)."""
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CtemError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("shapes"), list):
        raise CtemError(f"{path}: not a LabelMe file (no 'shapes' list)")
    H, W = shape
    h, w = obj.get("imageHeight"), obj.get("imageWidth")
    if (h is not None and h != H) or (w is not None and w != W):
        raise CtemError(f"{path}: imageWidth x imageHeight {w}x{h} does not match the frame size {W}x{H}")
    canvas = Image.new("L", (W, H), classes.ignore_index)
    draw = ImageDraw.Draw(canvas)
    skipped = 0
    for k, s in enumerate(obj["shapes"]):
        where = f"{path}: shapes[{k}]"
        if not isinstance(s, dict) or "label" not in s or "points" not in s:
            raise CtemError(f"{where}: a shape needs 'label' and 'points'")
        kind = s.get("shape_type") or "polygon"
        try:
            pts = [(float(x), float(y)) for x, y in s["points"]]
        except (TypeError, ValueError):
            raise CtemError(f"{where}: field points must be a list of [x, y] numbers") from None
        cid = _name_to_id(str(s["label"]), classes, mapping, where)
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
        warn(f"{path}: {skipped} shape(s) without area (line, point, ...) skipped")
    return np.asarray(canvas).copy()


# --- frames of a trial -------------------------------------------------------------------------------

@dataclass
class TrialFrames:
    """What annotation files are matched against: frame count, sizes, stamps, source names."""

    trial: Trial
    count: int
    stamps: np.ndarray | None
    keys: dict[str, int]
    _shape: tuple[int, int] | None

    @classmethod
    def of(cls, trial: Trial) -> TrialFrames:
        manifest = read_manifest(trial.dir)
        keys: dict[str, int] = {}
        counts: dict[str, int] = {}
        if manifest is not None:
            for f in manifest["frames"]:
                stem = Path(f["color"]).name
                stem = stem[: -len(Path(stem).suffix)] if Path(stem).suffix else stem
                for key in {stem, _SUFFIX.sub("", stem)}:
                    counts[key] = counts.get(key, 0) + 1
                    keys[key] = f["frame"]
            for key, c in counts.items():
                if c > 1:
                    keys[key] = -1  # ambiguous (e.g. tiles of one image)
        if trial.recording_path.is_file():
            from ctem.io.recording import Recording

            with Recording(trial.recording_path) as rec:
                return cls(trial, rec.num_frames, rec.stamps.copy(), keys, rec.shape)
        images = trial.dir / "images"
        if not images.is_dir():
            raise CtemError(f"{trial.dir}: trial has neither recording.h5 nor images/")
        n = len(list(images.glob("*.png")))
        return cls(trial, n, None, keys, None)

    def shape(self, i: int) -> tuple[int, int]:
        if self._shape is not None:
            return self._shape
        with Image.open(self.trial.dir / "images" / f"{frame_name(i)}.png") as im:
            return im.height, im.width

    def match(self, stem: str, how: str, max_dt: float, unit: str, where: str) -> int:
        if how == "stamp":
            if self.stamps is None:
                raise CtemError(f"{self.trial.dir}: an image-only trial has no stamps; use --match name")
            t = stamp_from_name(stem, unit, where)
            k = int(np.argmin(np.abs(self.stamps - t)))
            if abs(self.stamps[k] - t) > max_dt:
                raise CtemError(f"{where}: stamp {t:.6f} is {abs(self.stamps[k] - t):.4f} s from the nearest frame "
                                f"({k}, {self.stamps[k]:.6f}); more than --max-dt {max_dt}")
            return k
        for key in (stem, _SUFFIX.sub("", stem)):
            if key in self.keys:
                if self.keys[key] < 0:
                    raise CtemError(f"{where}: name {key!r} belongs to several frames of trial {self.trial.id} "
                                    "(tiles?); import tiled image sets with their masks through import-images")
                return self.keys[key]
        try:
            k = frame_index(stem)
        except CtemError:
            raise CtemError(f"{where}: matches no frame of trial {self.trial.id} by name (neither a source image "
                            "name in its import.json nor a 6-digit frame index); try --match stamp") from None
        if not 0 <= k < self.count:
            raise CtemError(f"{where}: frame {k} is not in trial {self.trial.id} (frames 0..{self.count - 1})")
        return k


# --- sources ---------------------------------------------------------------------------------------

def _files(folder: Path, suffix: str) -> list[Path]:
    if not folder.is_dir():
        raise CtemError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == suffix and not p.name.startswith("."))
    if not files:
        raise CtemError(f"{folder}: no {suffix} files")
    return files


def _stem(p: Path) -> str:
    return p.name[: -len(p.suffix)]


def decode_source(src: Path, fmt: str, classes: ClassMap,
                  mapping: ClassMapping | None) -> Iterator[tuple[Path, str, Any]]:
    """Yield (file, stem, decoder) for every annotation of ``src``; ``decoder(shape)`` gives the label map."""
    if fmt == "png":
        for p in _files(src, ".png"):
            yield p, _stem(p), lambda shape, p=p: decode_index_png(p, classes, mapping)
    elif fmt == "cvat":
        lm_path = src / "labelmap.txt"
        lut = cvat_lut(read_labelmap(lm_path), classes, mapping, str(lm_path))
        for p in _files(src / "SegmentationClass", ".png"):
            yield p, _stem(p), lambda shape, p=p: decode_cvat_mask(p, lut, lm_path)
    elif fmt == "labelme":
        for p in _files(src, ".json"):
            yield p, _stem(p), lambda shape, p=p: decode_labelme(p, classes, mapping, shape)
    else:
        raise CtemError(f"unknown --format {fmt!r} (one of {', '.join(FORMATS)})")


def import_annotations(
    src: Path | str,
    collection: Path | str,
    trial: str,
    fmt: str = "png",
    *,
    class_map: Path | str | None = None,
    match: str = "name",
    max_dt: float = 0.01,
    stamp_unit: str = "s",
    overwrite: bool = False,
) -> list[int]:
    """Import the annotations in ``src`` into ``trials/<trial>/annotations/``; returns the frames annotated.

    ``src``: a folder (or, for cvat, a .zip export); ``fmt``: png, cvat or labelme; ``class_map``: a class-map
    file (schema class_mapping); ``match``: name or stamp (``max_dt`` seconds, ``stamp_unit`` of the names).
    The annotations folder is written whole and atomically; an existing one needs ``overwrite``.
    """
    if match not in MATCH:
        raise CtemError(f"unknown --match {match!r} (one of {', '.join(MATCH)})")
    src = Path(src)
    coll = Collection.open(collection)
    t = coll.trial(trial)
    classes = coll.classes
    mapping = ClassMapping.read(class_map) if class_map is not None else None
    if mapping is not None:
        mapping.check(classes, str(coll.root))
    frames = TrialFrames.of(t)
    with tempfile.TemporaryDirectory(prefix="ctem-annotations-") as unpacked:
        if src.is_file() and src.suffix.lower() == ".zip":
            try:
                with zipfile.ZipFile(src) as z:
                    z.extractall(unpacked)
            except zipfile.BadZipFile as e:
                raise CtemError(f"{src}: not a readable zip file ({e})") from None
            root = Path(unpacked)
            inner = [p for p in root.iterdir() if p.is_dir()]
            if not (root / "labelmap.txt").exists() and len(inner) == 1:
                root = inner[0]
        elif src.is_dir():
            root = src
        else:
            raise CtemError(f"{src}: no such folder (or .zip)")
        items = list(decode_source(root, fmt, classes, mapping))
        seen: dict[int, Path] = {}
        with atomic_dir(t.folder("annotations"), overwrite) as out:
            for path, stem, decode in track(items, f"annotations {trial}"):
                k = frames.match(stem, match, max_dt, stamp_unit, str(path))
                if k in seen:
                    raise CtemError(f"{path}: frame {k} is already annotated by {seen[k]}")
                seen[k] = path
                shape = frames.shape(k)
                label = decode(shape)
                if label.shape != shape:
                    raise CtemError(f"{path}: mask is {label.shape[1]}x{label.shape[0]} (WxH) but frame {k} is "
                                    f"{shape[1]}x{shape[0]}")
                classes.check_labels(label, str(path))
                write_label(out / f"{frame_name(k)}.png", label)
            if t.image_only and len(seen) != frames.count:
                missing = sorted(set(range(frames.count)) - set(seen))
                raise CtemError(f"{src}: trial {trial} is an image-only trial, where every frame is labelled; the "
                                f"import lacks {len(missing)} of its {frames.count} frames (first: {missing[0]})")
    return sorted(seen)
