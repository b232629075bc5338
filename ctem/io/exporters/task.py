"""``task.json``: what an annotation task holds, so that its files come back to the right frames.

Written by :func:`ctem.io.exporters.export_annotation` beside the exported files (schema ``task``) and read by
:func:`ctem.io.importers.annotations.import_annotations`. It names, for every exported file, the trial, the
frame, its stamp and (for images) the SHA-256 of the image's pixels; the recording by a digest; the class map
(with the names and colours the tool's label map uses); and it carries a digest of its own content, so that an
accidentally edited ``task.json`` is refused instead of sending masks to the wrong frames.

The digest is a plain SHA-256, not a signature: whoever edits a task can compute it again, so it proves nothing
against malice. What holds against a hostile task is checked on every import instead: the trial is a plain name
(:func:`ctem.io.names.plain_name`) of a trial that exists in the collection imported into; every image and
annotation path is the one the export layout gives its frame (``JPEGImages/<trial>_<frame>.png`` and so on,
inside the task folder); every frame lies in the recording; the recording digest, the class map, every frame's
stamp and the pixels of every image that came back are those of the collection's trial. A task file is read
only up to :data:`MAX_JSON_BYTES`.

Recording digest: SHA-256 over the frame count, the image size, the intrinsics ``K``, ``T_body_camera``, every
camera stamp and the colour pixels of the first, middle and last frame. It is cheap (three frames are read,
whatever the length of the recording) and tells two recordings apart even when their stamps coincide.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.names import plain_name, regular_input, relative_name
from ctem.io.schema import dumps, validate

SCHEMA = "task"
TASK_NAME = "task.json"
CVAT_BACKGROUND = "background"
"""CVAT's reserved label: its colour (0, 0, 0) marks pixels without a label in Segmentation mask exports."""
CVAT_RENAMED = "{name} (class)"
"""A collection class named like CVAT's reserved ``background`` is exported under this name instead."""
LABELME_IGNORE = "__ignore__"
"""LabelMe's label for pixels without a class (labelme's semantic-segmentation convention)."""
MAX_JSON_BYTES = 64 << 20
"""Largest task.json or LabelMe JSON read (64 MiB; a task of 10,000 frames has about 5 MiB)."""
LAYOUTS = {"cvat": ("JPEGImages/{}.png", "SegmentationClass/{}.png"), "labelme": ("{}.png", "{}.json"),
           "folder": ("images/{}.png", "masks/{}.png")}
"""Per format: where a task keeps the image and the annotation of the file named ``<trial>_<frame>``."""


def file_stem(trial: str, frame: int) -> str:
    """The name of frame ``frame``'s files in a task of ``trial``: ``<trial>_<6 digits>``."""
    return f"{trial}_{int(frame):06d}"


def _no_constant(text: str) -> Any:
    raise ValueError(f"{text} is not a JSON number")


def load_json(path: Path, where: str, max_bytes: int = MAX_JSON_BYTES, constants: bool = False) -> Any:
    """The JSON value of the file ``path`` from elsewhere (``where`` names it): a regular file of at most
    ``max_bytes``, UTF-8, JSON (with NaN and Infinity only where ``constants``: Python's json writes them, and the
    caller then refuses them by field), not nested absurdly deep; else one CtemError line."""
    path = Path(path)
    regular_input(path, None, where)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise CtemError(f"{where}: cannot read ({e.strerror or e})") from None
    if len(data) > max_bytes:
        raise CtemError(f"{where}: larger than {max_bytes >> 20} MiB, the limit for a JSON file")
    try:
        return json.loads(data.decode("utf-8"), parse_constant=None if constants else _no_constant)
    except json.JSONDecodeError as e:
        raise CtemError(f"{where}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    except UnicodeDecodeError as e:
        raise CtemError(f"{where}: not UTF-8 text (byte {e.start})") from None
    except ValueError as e:  # NaN, Infinity, an integer of thousands of digits
        raise CtemError(f"{where}: not valid JSON ({e})") from None
    except RecursionError:
        raise CtemError(f"{where}: not valid JSON (nested too deep)") from None


def recording_digest(rec: Any) -> str:
    """``sha256:<hex>`` of a :class:`ctem.io.recording.Recording` (see the module doc)."""
    h = hashlib.sha256()
    n = rec.num_frames
    h.update(f"frames {n} size {rec.shape[0]}x{rec.shape[1]}\n".encode())
    h.update(np.ascontiguousarray(rec.info.K, "<f8").tobytes())
    h.update(np.ascontiguousarray(rec.info.T_body_camera, "<f8").tobytes())
    h.update(np.ascontiguousarray(rec.stamps, "<f8").tobytes())
    for i in sorted({0, n // 2, n - 1}):
        h.update(np.ascontiguousarray(rec.color(i)).tobytes())
    return "sha256:" + h.hexdigest()


def pixels_digest(image: np.ndarray) -> str:
    """``sha256:<hex>`` of an image's shape and pixels (not of its file: any lossless encoding matches)."""
    image = np.ascontiguousarray(image)
    h = hashlib.sha256(f"{image.shape} {image.dtype}\n".encode())
    h.update(image.tobytes())
    return "sha256:" + h.hexdigest()


def classes_entries(classes: ClassMap) -> list[dict[str, Any]]:
    """The class map as task.json lists it, with the name and colour each tool's label map uses.

    ``export_name`` differs from ``name`` only for a class called like CVAT's reserved ``background``;
    ``export_color`` from ``color`` only where the colour is (0, 0, 0) (CVAT's "no label") or repeats an
    earlier class's: then the first free colour counting up from it.
    """
    used = {(0, 0, 0)}
    out = []
    for c in classes.classes:
        rgb = tuple(int(v) for v in c.color)
        code = (rgb[0] << 16) | (rgb[1] << 8) | rgb[2]
        while rgb in used:
            code = (code + 1) % (1 << 24)
            rgb = ((code >> 16) & 255, (code >> 8) & 255, code & 255)
        used.add(rgb)
        name = CVAT_RENAMED.format(name=c.name) if c.name == CVAT_BACKGROUND else c.name
        out.append({"id": int(c.id), "name": c.name, "color": [int(v) for v in c.color], "export_name": name,
                    "export_color": list(rgb)})
    return out


def content_digest(obj: dict[str, Any]) -> str:
    """``sha256:<hex>`` of a task's content (every field but ``digest``), as canonical JSON."""
    body = {k: v for k, v in obj.items() if k != "digest"}
    return "sha256:" + hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def task_id_of(obj: dict[str, Any]) -> str:
    """A task's id: 12 hex digits of the digest of its recording, trial, frames, format and pre-labels (the
    same export gives the same id)."""
    key = json.dumps([obj["recording"]["digest"], obj["trial"], [f["frame"] for f in obj["files"]], obj["format"],
                      obj["prelabel"]], separators=(",", ":"))
    return hashlib.sha256(key.encode()).hexdigest()[:12]


def task_bytes(obj: dict[str, Any]) -> bytes:
    """``obj`` with its ``task_id`` and ``digest`` filled in, validated, as the bytes of task.json."""
    obj = json.loads(dumps(obj))
    obj["task_id"] = task_id_of(obj)
    obj.pop("digest", None)
    obj["digest"] = content_digest(obj)
    validate(obj, SCHEMA, TASK_NAME)
    return dumps(obj).encode()


def check_files(obj: dict[str, Any], where: str) -> None:
    """Refuse a task (schema-valid ``obj``, read from ``where``) whose trial is not a plain name, or whose files
    are not where the export layout of their frames puts them (so none lies outside the task folder), or name a
    frame twice or outside the recording."""
    trial = plain_name(obj["trial"], "field trial", where)
    image_at, annotation_at = LAYOUTS[obj["format"]]
    n = obj["recording"]["frames"]
    seen: set[int] = set()
    for i, f in enumerate(obj["files"]):
        k = f["frame"]
        if k >= n:
            raise CtemError(f"{where}: field files/{i}/frame: frame {k} is not in the recording (frames 0..{n - 1})")
        if k in seen:
            raise CtemError(f"{where}: field files/{i}/frame: frame {k} is listed twice")
        seen.add(k)
        stem = file_stem(trial, k)
        for key, layout in (("image", image_at), ("annotation", annotation_at)):
            relative_name(f[key], f"field files/{i}/{key}", where)
            if f[key] != layout.format(stem):
                raise CtemError(f"{where}: field files/{i}/{key}: {f[key]!r} is not where a {obj['format']} task "
                                f"keeps frame {k} ({layout.format(stem)!r})")


@dataclass(frozen=True)
class Task:
    """A task.json, read and checked: ``files`` by the stem of their file name."""

    path: str
    obj: dict[str, Any]

    @property
    def trial(self) -> str:
        return self.obj["trial"]

    @property
    def task_id(self) -> str:
        return self.obj["task_id"]

    @property
    def format(self) -> str:
        return self.obj["format"]

    @property
    def files(self) -> dict[str, dict[str, Any]]:
        return {Path(f["image"]).stem: f for f in self.obj["files"]}

    @classmethod
    def read(cls, path: Path, where: str | None = None) -> Task:
        """Read ``path``; ``where`` names it in errors (a file inside a zip, say). Refuses a file that is not
        valid JSON, does not follow the schema, or whose content no longer matches its digest."""
        where = where or str(path)
        obj = load_json(Path(path), where)
        validate(obj, SCHEMA, where)
        if content_digest(obj) != obj["digest"]:
            raise CtemError(f"{where}: altered since ctem export-annotation wrote it (its content no longer "
                            "matches field digest); export the task again")
        if task_id_of(obj) != obj["task_id"]:
            raise CtemError(f"{where}: field task_id does not belong to this task's frames (altered?)")
        check_files(obj, where)
        return cls(where, obj)

    def check_collection(self, classes: ClassMap, rec: Any, trial_dir: Path) -> None:
        """Refuse a task made from another recording or with another class map than the collection's."""
        digest = recording_digest(rec)
        if digest != self.obj["recording"]["digest"]:
            raise CtemError(f"{self.path}: the task was exported from another recording than trial {self.trial} "
                            f"of the collection ({trial_dir / 'recording.h5'}): field recording/digest differs")
        mine = [(c["id"], c["name"]) for c in classes_entries(classes)]
        theirs = [(c["id"], c["name"]) for c in self.obj["classes"]]
        if mine != theirs:
            raise CtemError(f"{self.path}: field classes: the task's class map ({', '.join(n for _, n in theirs)}) "
                            f"differs from the collection's ({', '.join(n for _, n in mine)})")

    def export_names(self) -> dict[str, int]:
        """{name in the tool's label map: class id}."""
        return {c["export_name"]: int(c["id"]) for c in self.obj["classes"]}


__all__ = ["CVAT_BACKGROUND", "LABELME_IGNORE", "LAYOUTS", "MAX_JSON_BYTES", "SCHEMA", "TASK_NAME", "Task",
           "check_files", "classes_entries", "content_digest", "file_stem", "load_json", "pixels_digest",
           "recording_digest", "task_bytes"]
