"""Annotation tasks (``ctem export-annotation``): frames of a trial for a person to annotate or correct in
CVAT, LabelMe or any tool that reads images and index PNGs, optionally with the propagated labels as editable
pre-annotations, and a ``task.json`` (:mod:`ctem.io.exporters.task`) that brings the work back to the right
frames (:func:`ctem.io.importers.annotations.import_annotations`). File layouts: :mod:`ctem.io.exporters.formats`.

Frames (``frames``): ``plan`` (the key frames of ``keyframe_plan.json``, ctem plan-keyframes), ``review`` (the
first ``top`` frames of the review queue, ``review.json``, ctem review-queue), ``keys`` (the annotated frames),
``all``, or a list such as ``3,17,40-60``. Every file is named ``<trial>_<frame>``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ctem import __version__
from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, atomic_file, check_overwrite
from ctem.io.exporters import formats
from ctem.io.exporters.task import (
    LAYOUTS,
    TASK_NAME,
    classes_entries,
    file_stem,
    pixels_digest,
    recording_digest,
    task_bytes,
)
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.io.trial_lock import reading
from ctem.stage import ParamError, Params, Report, not_in_json, param

EXPORT_FORMATS = ("cvat", "labelme", "folder")
PRELABELS = ("none", "labels")
SELECTIONS = ("plan", "review", "flagged", "keys", "all")


@dataclass(frozen=True)
class ExportParams(Params):
    frames: str = param("review", "Frames: plan, review (the review queue's first --top), flagged (the first "
                        "--top that the queue says need a person), keys, all, or a list such as 3,17,40-60.")
    top: int = param(10, "With frames review or flagged: how many frames of the review queue.", ge=1)
    format: str = param("cvat", "cvat (Segmentation mask 1.1 zip), labelme (JSON beside each image) or folder "
                        "(images and index PNGs).", choices=EXPORT_FORMATS)
    prelabel: str = param("labels", "labels: the propagated labels as editable pre-annotations; none: images only.",
                          choices=PRELABELS)

    def cross_check(self) -> None:
        if self.frames not in SELECTIONS:
            frame_spans(self.frames, None, "frames")  # the syntax; the frames are checked against the trial's


@dataclass
class ExportReport(Report):
    trial: str
    format: str
    prelabel: str
    selection: str
    task_id: str
    frames: list[int]
    out: Path = not_in_json()
    files: int = 0


def parse_frame_list(text: str, count: int | None, name: str = "frames") -> list[int]:
    """``"3,17,40-60"`` -> sorted unique frames; each within ``0..count-1`` when ``count`` is given."""
    out: set[int] = set()
    for a, b in frame_spans(text, count, name):  # checked before a range is expanded
        out.update(range(a, b + 1))
    return sorted(out)


def frame_spans(text: str, count: int | None, name: str = "frames") -> list[tuple[int, int]]:
    """``"3,17,40-60"`` -> [(3, 3), (17, 17), (40, 60)], each within ``0..count-1`` when ``count`` is given, checked
    before anything is expanded (``0-3000000000`` would take minutes and gigabytes)."""
    spans: list[tuple[int, int]] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if len(part) > 20:  # int() of thousands of digits is slow, and no trial has such frames
                raise ValueError
            if "-" in part:
                a, b = (int(v) for v in part.split("-"))
                if b < a:
                    raise ValueError
                spans.append((a, b))
            else:
                spans.append((int(part), int(part)))
        except ValueError:
            shown = text if len(text) <= 60 else text[:57] + "..."
            raise ParamError(name, "must be plan, review, flagged, keys, all or a list such as 3,17,40-60, got "
                             f"{shown!r}") from None
    if count is not None:
        for a, b in spans:
            if a < 0 or b >= count:
                raise ParamError(name, f"frame {a if a < 0 else b} is not in the trial (frames 0..{count - 1})")
    return spans


def select_frames(trial: Any, params: ExportParams, count: int) -> list[int]:
    """The frames of ``trial`` that ``params.frames`` names."""
    sel = params.frames
    if sel == "all":
        return list(range(count))
    if sel == "keys":
        frames = trial.frames_in("annotations")
        if not frames:
            raise CtemError(f"trial {trial.id}: no key frames in {trial.folder('annotations')}")
        return frames
    if sel == "plan":
        path = trial.dir / "keyframe_plan.json"
        if not path.is_file():
            raise CtemError(f"{path}: file not found: run ctem plan-keyframes first (or name the frames)")
        return sorted(int(k) for k in read_json(path, "keyframe_plan")["key_frames"])
    if sel in ("review", "flagged"):
        path = trial.dir / "review.json"
        if not path.is_file():
            raise CtemError(f"{path}: file not found: run ctem review-queue first (after ctem propagate-labels)")
        queue = read_json(path, "review")["frames"]
        if not queue:
            raise CtemError(f"{path}: the review queue is empty (every frame is a key frame)")
        if sel == "flagged":
            if any("flag" not in f for f in queue):
                raise CtemError(f"{path}: written before frames were flagged: run ctem review-queue --overwrite")
            queue = [f for f in queue if f["flag"]]
            if not queue:
                raise CtemError(f"{path}: no frame needs a person: trial {trial.id} is done")
        return sorted(int(f["frame"]) for f in queue[: params.top])
    return parse_frame_list(sel, count)


def export_annotation(
    collection: Path | str, out: Path | str, *, trial: str, params: ExportParams, overwrite: bool = False
) -> ExportReport:
    """Write an annotation task of ``trial``'s frames to ``out`` (cvat: a zip file; labelme, folder: a folder).

    Refuses an existing ``out`` without ``overwrite``; writes atomically. The task's ``task.json`` lists every
    file with its frame, stamp and image digest (see :mod:`ctem.io.exporters.task`).
    """
    coll = Collection.open(collection)
    t = coll.trial(trial)
    classes = coll.classes
    if not t.recording_path.is_file():
        raise CtemError(f"{t.dir}: trial {trial} has no recording.h5 (image-only trials are annotated in full)")
    out = Path(out)
    check_overwrite(out, overwrite)
    entries_cls = classes_entries(classes)
    names = {c["id"]: c["name"] for c in entries_cls}
    palette = formats.cvat_palette(entries_cls)
    ignore = classes.ignore_index
    files: dict[str, bytes] = {}
    listed = []
    with reading(t.dir, "export-annotation"), Recording(t.recording_path) as rec:  # labels of one propagation
        frames = select_frames(t, params, rec.num_frames)
        digest = recording_digest(rec)
        for k in track(frames, f"export {trial}"):
            stem = file_stem(trial, k)
            image, ann = (layout.format(stem) for layout in LAYOUTS[params.format])
            color = rec.color(k)
            label = None
            if params.prelabel == "labels":
                path = t.frame_path("labels", k)
                if not path.is_file():
                    raise CtemError(f"{path}: file not found: no propagated labels for frame {k} (run ctem "
                                    "propagate-labels first, or export without pre-labels)")
                label = read_label(path, rec.shape, classes)
            if params.format == "cvat":
                files[image] = formats.png_bytes(color, "RGB")
                if label is not None:
                    files[ann] = formats.png_bytes(formats.class_mask(label, palette), "RGB")
                    files[f"SegmentationObject/{stem}.png"] = formats.png_bytes(formats.object_mask(label, ignore),
                                                                                  "RGB")
            elif params.format == "labelme":
                files[image] = formats.png_bytes(color, "RGB")
                shapes = formats.label_shapes(label, names, ignore) if label is not None else []
                files[ann] = json.dumps(formats.labelme_json(image, rec.shape, shapes), indent=2).encode() + b"\n"
            else:
                files[image] = formats.png_bytes(color, "RGB")
                if label is not None:
                    files[ann] = formats.png_bytes(label, "L")
            listed.append({"frame": int(k), "stamp": float(rec.stamps[k]), "image": image,
                           "image_digest": pixels_digest(color), "annotation": ann,
                           "prelabel_digest": pixels_digest(label) if label is not None else None})
        h, w = rec.shape
        n = rec.num_frames
    if params.format == "cvat":
        files["labelmap.txt"] = formats.labelmap_text(entries_cls).encode()
        files["ImageSets/Segmentation/default.txt"] = "".join(f"{Path(f['image']).stem}\n" for f in listed).encode()
    task = {"version": 1, "kind": "ctem-annotation-task", "task_id": "0" * 12, "ctem_version": __version__,
            "trial": trial, "format": params.format, "prelabel": params.prelabel, "selection": params.frames,
            "recording": {"digest": digest, "frames": n, "width": w, "height": h}, "classes": entries_cls,
            "ignore_index": ignore, "files": listed}
    files[TASK_NAME] = task_bytes(task)
    task_id = json.loads(files[TASK_NAME])["task_id"]
    if params.format == "cvat":  # atomic_file, as atomic_dir, first removes what killed exports left
        with atomic_file(out, overwrite) as tmp:
            tmp.write_bytes(formats.write_zip(files))
    else:
        with atomic_dir(out, overwrite) as tmp:
            for name, data in files.items():
                (tmp / name).parent.mkdir(parents=True, exist_ok=True)
                (tmp / name).write_bytes(data)
    return ExportReport(trial, params.format, params.prelabel, params.frames, task_id, [int(k) for k in frames],
                        out=out, files=len(files))


__all__ = ["EXPORT_FORMATS", "ExportParams", "ExportReport", "export_annotation", "frame_spans", "parse_frame_list",
           "select_frames"]
