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

Tasks of ``ctem export-annotation`` (:mod:`ctem.io.exporters`) carry a ``task.json``: then the trial, the
format and the frame of every file come from it (``fmt`` ``folder`` reads its ``masks/`` of index PNGs), and
nothing is guessed. A task from another recording or class map, an altered ``task.json``, a file the task does
not list, an image that is not the frame it names are refused. Its annotations are *added* to the trial's key
frames (a frame that is already a key with other labels needs ``overwrite``), and
``annotations/annotations.json`` (schema ``annotations``) records for every key frame where it came from
(tool, task id, file, when, and the share of pixels changed from the pre-labels).
"""

from __future__ import annotations

import datetime
import json
import math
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
from ctem.io.exporters.task import CVAT_BACKGROUND as CVAT_NO_LABEL
from ctem.io.exporters.task import LABELME_IGNORE, TASK_NAME, Task, pixels_digest
from ctem.io.importers.manifest import read_manifest
from ctem.io.importers.stamps import stamp_from_name
from ctem.io.labels import read_label, read_rgb, write_label
from ctem.io.layout import Collection, Trial, frame_index, frame_name
from ctem.io.schema import read_json, write_json

SCHEMA = "class_mapping"
PROVENANCE_SCHEMA = "annotations"
PROVENANCE_NAME = "annotations.json"
FORMATS = ("png", "cvat", "labelme", "folder")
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
                   shape: tuple[int, int], names: dict[str, int] | None = None) -> np.ndarray:
    """A LabelMe JSON -> (H, W) uint8 label map of ``shape`` (unlabelled where no shape covers a pixel, or where
    a later shape labelled ``__ignore__`` covers it); ``names`` (a task's: name -> class id) replaces the
    class mapping. Points must be finite and lie in the image (one pixel of slack)."""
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
        for n, (x, y) in enumerate(pts):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise CtemError(f"{where}: field points[{n}] = [{x}, {y}] is not finite")
            if not (-1.0 <= x <= W and -1.0 <= y <= H):
                raise CtemError(f"{where}: field points[{n}] = [{x:g}, {y:g}] lies outside the {W}x{H} image "
                                "(by more than a pixel)")
        if str(s["label"]) == LABELME_IGNORE:
            cid = classes.ignore_index
        elif names is not None:
            if str(s["label"]) not in names:
                raise CtemError(f"{where}: class {s['label']!r} is not in the task's class map "
                                f"({', '.join(names)})")
            cid = names[str(s["label"])]
        else:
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


def _unpack(src: Path, unpacked: str) -> Path:
    """The root folder of ``src`` (a folder, or a .zip unpacked into ``unpacked``)."""
    if src.is_file() and src.suffix.lower() == ".zip":
        try:
            with zipfile.ZipFile(src) as z:
                z.extractall(unpacked)
        except zipfile.BadZipFile as e:
            raise CtemError(f"{src}: not a readable zip file ({e})") from None
        root = Path(unpacked)
        inner = [p for p in root.iterdir() if p.is_dir()]
        if not (root / "labelmap.txt").exists() and not (root / TASK_NAME).exists() and len(inner) == 1:
            root = inner[0]
        return root
    if src.is_dir():
        return src
    raise CtemError(f"{src}: no such folder (or .zip)")


def _shown(src: Path, root: Path, path: Path) -> str:
    """How an error names ``path``: inside a zip as ``ZIP:member``."""
    if src.is_dir():
        return str(path)
    return f"{src}:{path.relative_to(root).as_posix()}"


def import_annotations(
    src: Path | str,
    collection: Path | str,
    trial: str | None = None,
    fmt: str | None = None,
    *,
    class_map: Path | str | None = None,
    match: str = "name",
    max_dt: float = 0.01,
    stamp_unit: str = "s",
    overwrite: bool = False,
    task_file: Path | str | None = None,
) -> list[int]:
    """Import the annotations in ``src`` into ``trials/<trial>/annotations/``; returns the frames annotated.

    ``src``: a folder (or, for cvat, a .zip export); ``fmt``: png, cvat, labelme or folder; ``class_map``: a
    class-map file (schema class_mapping); ``match``: name or stamp (``max_dt`` seconds, ``stamp_unit`` of the
    names). A task of ctem export-annotation (``task.json`` in ``src``, or ``task_file``) gives the trial, the
    format and the frames itself, and its annotations join the trial's key frames; otherwise ``trial`` is
    needed and the annotations folder is written whole (an existing one needs ``overwrite``). Either way the
    folder is replaced atomically, with ``annotations.json`` (where each key frame came from).
    """
    if match not in MATCH:
        raise CtemError(f"unknown --match {match!r} (one of {', '.join(MATCH)})")
    if fmt is not None and fmt not in FORMATS:
        raise CtemError(f"unknown --format {fmt!r} (one of {', '.join(FORMATS)})")
    if isinstance(max_dt, bool) or not (math.isfinite(max_dt) and max_dt > 0):
        from ctem.stage import ParamError

        raise ParamError("max_dt", f"must be a finite number > 0 (seconds), got {max_dt}")
    src = Path(src)
    coll = Collection.open(collection)
    with tempfile.TemporaryDirectory(prefix="ctem-annotations-") as unpacked:
        root = _unpack(src, unpacked)
        if task_file is not None:
            task = Task.read(Path(task_file))
        elif (root / TASK_NAME).is_file():
            task = Task.read(root / TASK_NAME, _shown(src, root, root / TASK_NAME))
        elif trial is None:
            raise CtemError(f"{src}: no {TASK_NAME} (a task of ctem export-annotation carries one; put it back "
                            "beside the annotations, or name the trial and how files match frames)")
        else:
            task = None
        if task is not None:
            if class_map is not None:
                raise CtemError(f"{task.path}: a task's class map is its own; drop --class-map")
            if trial is not None and trial != task.trial:
                raise CtemError(f"{task.path}: the task is of trial {task.trial!r}, not {trial!r}")
            if fmt is not None and fmt != task.format and not (fmt == "png" and task.format == "folder"):
                raise CtemError(f"{task.path}: the task was exported as {task.format}, not {fmt}")
            return _import_task(src, root, coll, task, overwrite)
        return _import_plain(src, root, coll, trial, fmt or "png", class_map, match, max_dt, stamp_unit, overwrite)


def _import_plain(src: Path, root: Path, coll: Collection, trial: str, fmt: str, class_map: Path | str | None,
                  match: str, max_dt: float, stamp_unit: str, overwrite: bool) -> list[int]:
    t = coll.trial(trial)
    classes = coll.classes
    mapping = ClassMapping.read(class_map) if class_map is not None else None
    if mapping is not None:
        mapping.check(classes, str(coll.root))
    frames = TrialFrames.of(t)
    if fmt == "folder":
        root, fmt = root / "masks", "png"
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
        now = _now()
        entries = {k: {"frame": k, "tool": fmt, "task_id": None, "file": p.name, "imported": now, "changed": None}
                   for k, p in seen.items()}
        write_json(out / PROVENANCE_NAME, _provenance(trial, entries), PROVENANCE_SCHEMA)
    return sorted(seen)


# --- tasks of ctem export-annotation -------------------------------------------------------------------------

def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _provenance(trial: str, entries: dict[int, dict[str, Any]]) -> dict[str, Any]:
    frames = [entries[k] for k in sorted(entries)]
    by_tool: dict[str, int] = {}
    for e in frames:
        by_tool[e["tool"] or "unknown"] = by_tool.get(e["tool"] or "unknown", 0) + 1
    return {"version": 1, "trial": trial, "key_frames": len(frames),
            "by_person": sum(1 for e in frames if e["tool"] is not None), "by_tool": by_tool, "frames": frames}


def read_provenance(trial: Trial) -> dict[int, dict[str, Any]]:
    """{frame: provenance entry} of a trial's key frames; frames without an entry get tool None (made before
    provenance was kept: ctem synth's key frames, files copied in)."""
    path = trial.folder("annotations") / PROVENANCE_NAME
    known = {}
    if path.is_file():
        known = {int(e["frame"]): e for e in read_json(path, PROVENANCE_SCHEMA)["frames"]}
    return {k: known.get(k, {"frame": k, "tool": None, "task_id": None, "file": None, "imported": None,
                             "changed": None}) for k in trial.frames_in("annotations")}


def _task_items(root: Path, task: Task, classes: ClassMap, where: Any) -> list[tuple[Path, dict[str, Any], Any]]:
    """(file, task entry, decoder(shape) -> label) for every annotation the task brings back."""
    files = task.files
    fmt = task.format
    if fmt == "cvat":
        lm_path = root / "labelmap.txt"
        labelmap = read_labelmap(lm_path)
        names = task.export_names()
        lut = {}
        for rgb, name in labelmap.items():
            if name == CVAT_NO_LABEL:
                cid = classes.ignore_index
            elif name in names:
                cid = names[name]
            else:
                raise CtemError(f"{where(lm_path)}: label {name!r} is not in the task's class map "
                                f"({', '.join(names)}; {CVAT_NO_LABEL} = no label)")
            lut[(rgb[0] << 16) | (rgb[1] << 8) | rgb[2]] = cid
        folder = root / "SegmentationClass"
        paths = sorted(p for p in folder.rglob("*.png")) if folder.is_dir() else []
        decode = lambda p: (lambda shape: decode_cvat_mask(p, lut, Path(where(lm_path))))  # noqa: E731
    elif fmt == "labelme":
        names = {c["name"]: int(c["id"]) for c in task.obj["classes"]}
        paths = sorted(p for p in root.rglob("*.json") if p.name != TASK_NAME and not p.name.startswith("."))
        decode = lambda p: (lambda shape: decode_labelme(p, classes, None, shape, names))  # noqa: E731
    else:
        folder = root / "masks"
        paths = sorted(p for p in folder.rglob("*.png")) if folder.is_dir() else []
        decode = lambda p: (lambda shape: decode_index_png(p, classes, None))  # noqa: E731
    if not paths:
        raise CtemError(f"{where(root)}: no annotations of the task's {fmt} layout (e.g. "
                        f"{task.obj['files'][0]['annotation']})")
    out = []
    for p in paths:
        entry = files.get(_stem(p))
        if entry is None:
            raise CtemError(f"{where(p)}: not a file of task {task.task_id} ({task.path} lists "
                            f"{', '.join(sorted(files))}); a frame of another task or recording?")
        out.append((p, entry, decode(p)))
    return out


def _import_task(src: Path, root: Path, coll: Collection, task: Task, overwrite: bool) -> list[int]:
    from ctem.io.recording import Recording

    def where(p: Path) -> str:
        return _shown(src, root, p) if p.is_relative_to(root) else str(p)

    t = coll.trial(task.trial)
    classes = coll.classes
    if not t.recording_path.is_file():
        raise CtemError(f"{task.path}: trial {t.id} of {coll.root} has no recording.h5")
    items = _task_items(root, task, classes, where)
    labels: dict[int, tuple[np.ndarray, Path, dict[str, Any]]] = {}
    with Recording(t.recording_path) as rec:
        task.check_collection(classes, rec, t.dir)
        for path, entry, decode in track(items, f"annotations {t.id}"):
            k = int(entry["frame"])
            if k in labels:
                raise CtemError(f"{where(path)}: frame {k} is already annotated by {where(labels[k][1])}")
            if abs(float(rec.stamps[k]) - float(entry["stamp"])) > 1e-9:
                raise CtemError(f"{task.path}: frame {k}: field stamp {entry['stamp']} is not the recording's "
                                f"{float(rec.stamps[k])}")
            if pixels_digest(rec.color(k)) != entry["image_digest"]:
                raise CtemError(f"{task.path}: frame {k}: the exported image is not frame {k} of {rec.path}")
            image = root / entry["image"]
            if image.is_file() and pixels_digest(read_rgb(image)) != entry["image_digest"]:
                raise CtemError(f"{where(image)}: not the image of frame {k} that the task exported (pixels "
                                "differ: an image of another frame or recording?)")
            label = decode(rec.shape)
            if label.shape != rec.shape:
                raise CtemError(f"{where(path)}: mask is {label.shape[1]}x{label.shape[0]} (WxH) but frame {k} is "
                                f"{rec.shape[1]}x{rec.shape[0]}")
            classes.check_labels(label, where(path))
            labels[k] = (label, path, entry)
    existing = read_provenance(t)
    entries = dict(existing)
    now = _now()
    for k, (label, path, entry) in sorted(labels.items()):
        if k in existing and not overwrite:
            old = read_label(t.frame_path("annotations", k))
            if not np.array_equal(old, label):
                raise CtemError(f"{where(path)}: frame {k} is already a key frame "
                                f"({t.frame_path('annotations', k)}) with other labels; pass --overwrite to "
                                "replace it")
        changed = None
        prop = t.frame_path("labels", k)
        if entry.get("prelabel_digest") and prop.is_file():
            pre = read_label(prop)
            if pixels_digest(pre) == entry["prelabel_digest"]:
                changed = round(float(np.mean(pre != label)), 6)
        entries[k] = {"frame": k, "tool": task.format, "task_id": task.task_id,
                      "file": path.relative_to(root).as_posix(), "imported": now, "changed": changed}
    folder = t.folder("annotations")
    with atomic_dir(folder, overwrite=True) as out:
        for k in existing:
            if k not in labels:
                (out / f"{frame_name(k)}.png").write_bytes(t.frame_path("annotations", k).read_bytes())
        for k, (label, _, _) in labels.items():
            write_label(out / f"{frame_name(k)}.png", label)
        write_json(out / PROVENANCE_NAME, _provenance(t.id, entries), PROVENANCE_SCHEMA)
    return sorted(labels)
