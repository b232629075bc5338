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

Everything read here is untrusted: a zip is checked whole before it is unpacked, and unpacked with byte limits
(:mod:`ctem.io.archive`); files are read only inside the input, links out of it refused
(:mod:`ctem.io.names`); a mask's declared size is checked before its pixels are decoded; a task is checked as
:mod:`ctem.io.importers.annotations_task` says. Decoders: :mod:`ctem.io.importers.annotations_decode`.
"""

from __future__ import annotations

import math
import re
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.archive import unpack_zip
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap
from ctem.io.exporters.task import TASK_NAME, Task
from ctem.io.importers.annotations_decode import (
    CVAT_BACKGROUND,
    SCHEMA,
    ClassMapping,
    check_image_size,
    cvat_lut,
    decode_cvat_mask,
    decode_index_png,
    decode_labelme,
    index_lut,
    read_labelmap,
)
from ctem.io.importers.annotations_task import (
    PROVENANCE_NAME,
    PROVENANCE_SCHEMA,
    import_task,
    now,
    provenance,
    read_provenance,
)
from ctem.io.importers.manifest import read_manifest
from ctem.io.importers.stamps import stamp_from_name
from ctem.io.inputs import image_size
from ctem.io.labels import write_label
from ctem.io.layout import Collection, Trial, frame_index, frame_name
from ctem.io.names import input_files, regular_input
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.stage import ParamError

FORMATS = ("png", "cvat", "labelme", "folder")
MATCH = ("name", "stamp")
_SUFFIX = re.compile(r"[._-](color|colour|rgb)$", re.IGNORECASE)


# --- frames of a trial -------------------------------------------------------------------------------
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
        return image_size(self.trial.dir / "images" / f"{frame_name(i)}.png", "image")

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


# --- sources ---------------------------------------------------------------------------------------
def _files(root: Path, folder: Path, suffix: str, where: Callable[[Path], str]) -> list[Path]:
    if not folder.is_dir():
        raise CtemError(f"{where(folder)}: no such folder")
    files = input_files(root, folder, suffix, where)
    if not files:
        raise CtemError(f"{where(folder)}: no {suffix} files")
    return files


def _stem(p: Path) -> str:
    return p.name[: -len(p.suffix)]


def decode_source(src: Path, fmt: str, classes: ClassMap, mapping: ClassMapping | None,
                  where: Callable[[Path], str] = str, root: Path | None = None) -> Iterator[tuple[Path, str, Any]]:
    """Yield (file, stem, decoder) for every annotation of ``src`` (inside the input ``root``, by default
    ``src``); ``decoder(shape)`` gives the label map; ``where`` names a file in errors."""
    root = src if root is None else root
    if fmt == "png":
        for p in _files(root, src, ".png", where):
            yield p, _stem(p), lambda shape, p=p: decode_index_png(p, classes, mapping, shape, where(p))
    elif fmt == "cvat":
        lm_path = src / "labelmap.txt"
        if lm_path.exists() or lm_path.is_symlink():
            regular_input(lm_path, root, where(lm_path))
        lut = cvat_lut(read_labelmap(lm_path, where(lm_path)), classes, mapping, where(lm_path))
        for p in _files(root, src / "SegmentationClass", ".png", where):
            yield p, _stem(p), lambda shape, p=p: decode_cvat_mask(p, lut, where(lm_path), shape, where(p))
    elif fmt == "labelme":
        for p in _files(root, src, ".json", where):
            yield p, _stem(p), lambda shape, p=p: decode_labelme(p, classes, mapping, shape, where=where(p))
    else:
        raise CtemError(f"unknown --format {fmt!r} (one of {', '.join(FORMATS)})")


def _unpack(src: Path, unpacked: str) -> Path:
    """The root folder of ``src`` (a folder, or a .zip unpacked into ``unpacked`` after the checks of
    :mod:`ctem.io.archive`)."""
    if src.suffix.lower() == ".zip" and (src.is_file() or (src.exists() and not src.is_dir())):
        root = Path(unpacked)
        unpack_zip(src, root)
        inner = [p for p in root.iterdir() if p.is_dir()]
        if not (root / "labelmap.txt").exists() and not (root / TASK_NAME).exists() and len(inner) == 1:
            root = inner[0]
        return root
    if src.is_dir():
        return src
    raise CtemError(f"{src}: no such folder (or .zip)")


def _shown(src: Path, root: Path, path: Path) -> str:
    """How an error names ``path``: inside a zip as ``ZIP:member``."""
    if src.is_dir() or not path.is_relative_to(root):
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
        raise ParamError("max_dt", f"must be a finite number > 0 (seconds), got {max_dt}")
    src = Path(src)
    coll = Collection.open(collection)
    with tempfile.TemporaryDirectory(prefix="ctem-annotations-") as unpacked:
        root = _unpack(src, unpacked)
        if task_file is not None:
            task = Task.read(Path(task_file))
        elif (root / TASK_NAME).exists() or (root / TASK_NAME).is_symlink():
            shown = _shown(src, root, root / TASK_NAME)
            regular_input(root / TASK_NAME, root, shown)  # not a link out of the task, nor a FIFO
            task = Task.read(root / TASK_NAME, shown)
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
            return import_task(root, coll, task, overwrite, lambda p: _shown(src, root, p))
        return _import_plain(src, root, coll, trial, fmt or "png", class_map, match, max_dt, stamp_unit, overwrite)


def _import_plain(src: Path, root: Path, coll: Collection, trial: str, fmt: str, class_map: Path | str | None,
                  match: str, max_dt: float, stamp_unit: str, overwrite: bool) -> list[int]:
    t = coll.trial(trial)
    classes = coll.classes
    mapping = ClassMapping.read(class_map) if class_map is not None else None
    if mapping is not None:
        mapping.check(classes, str(coll.root))
    frames = TrialFrames.of(t)
    folder = root
    if fmt == "folder":
        folder, fmt = root / "masks", "png"

    def where(p: Path) -> str:
        return _shown(src, root, p)

    items = list(decode_source(folder, fmt, classes, mapping, where, root))
    seen: dict[int, Path] = {}
    with atomic_dir(t.folder("annotations"), overwrite, lock=t.dir) as out:
        for path, stem, decode in track(items, f"annotations {trial}"):
            k = frames.match(stem, match, max_dt, stamp_unit, where(path))
            if k in seen:
                raise CtemError(f"{where(path)}: frame {k} is already annotated by {where(seen[k])}")
            seen[k] = path
            shape = frames.shape(k)
            if fmt != "labelme":
                check_image_size(path, shape, where(path), f"frame {k}")
            label = decode(shape)
            if label.shape != shape:
                raise CtemError(f"{where(path)}: mask is {label.shape[1]}x{label.shape[0]} (WxH) but frame {k} is "
                                f"{shape[1]}x{shape[0]}")
            classes.check_labels(label, where(path))
            write_label(out / f"{frame_name(k)}.png", label)
        if t.image_only and len(seen) != frames.count:
            missing = sorted(set(range(frames.count)) - set(seen))
            raise CtemError(f"{src}: trial {trial} is an image-only trial, where every frame is labelled; the "
                            f"import lacks {len(missing)} of its {frames.count} frames (first: {missing[0]})")
        stamp = now()
        entries = {k: {"frame": k, "tool": fmt, "task_id": None, "file": p.name, "imported": stamp, "changed": None}
                   for k, p in seen.items()}
        write_json(out / PROVENANCE_NAME, provenance(trial, entries), PROVENANCE_SCHEMA)
    return sorted(seen)


__all__ = ["CVAT_BACKGROUND", "FORMATS", "MATCH", "PROVENANCE_NAME", "PROVENANCE_SCHEMA", "SCHEMA", "ClassMapping",
           "TrialFrames", "cvat_lut", "decode_cvat_mask", "decode_index_png", "decode_labelme", "decode_source",
           "import_annotations", "index_lut", "read_labelmap", "read_provenance"]
