"""Tasks of ``ctem export-annotation`` coming back (see :mod:`ctem.io.importers.annotations`), and the provenance
of a trial's key frames (``annotations/annotations.json``, schema ``annotations``).

A task is untrusted input (:mod:`ctem.io.exporters.task` says why its digest proves nothing against malice). Its
trial is a plain name that must exist in the collection it is imported into; its files are read only inside the
task folder (links out of it refused, :mod:`ctem.io.names`); every frame must lie in the trial's recording, with
the recording's stamp, and every image that came back must have the pixels the task exported; nothing is written
but the trial's ``annotations/`` folder, replaced atomically.
"""

from __future__ import annotations

import datetime
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap
from ctem.io.exporters.task import CVAT_BACKGROUND as CVAT_NO_LABEL
from ctem.io.exporters.task import TASK_NAME, Task, pixels_digest
from ctem.io.importers.annotations_decode import (
    check_image_size,
    decode_cvat_mask,
    decode_index_png,
    decode_labelme,
    read_labelmap,
)
from ctem.io.labels import read_label, read_rgb, write_label
from ctem.io.layout import Collection, Trial, frame_name
from ctem.io.names import input_files, regular_input
from ctem.io.recording import Recording
from ctem.io.schema import read_json, write_json

PROVENANCE_SCHEMA = "annotations"
PROVENANCE_NAME = "annotations.json"

Where = Callable[[Path], str]


def now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def provenance(trial: str, entries: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The ``annotations.json`` of ``trial`` with ``entries`` ({frame: entry})."""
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


def _stem(p: Path) -> str:
    return p.name[: -len(p.suffix)]


def task_items(root: Path, task: Task, classes: ClassMap, where: Where) -> list[tuple[Path, dict[str, Any], Any]]:
    """(file, task entry, decoder(shape) -> label) for every annotation the task brings back."""
    files = task.files
    fmt = task.format
    if fmt == "cvat":
        lm_path = root / "labelmap.txt"
        if lm_path.exists() or lm_path.is_symlink():
            regular_input(lm_path, root, where(lm_path))
        labelmap = read_labelmap(lm_path, where(lm_path))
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
        paths = input_files(root, folder, ".png", where, recursive=True) if folder.is_dir() else []
        decode = lambda p, e: (lambda shape: decode_cvat_mask(p, lut, where(lm_path), shape, where(p)))  # noqa: E731
    elif fmt == "labelme":
        names = {c["name"]: int(c["id"]) for c in task.obj["classes"]}
        paths = input_files(root, root, ".json", where, recursive=True, exclude=(TASK_NAME,))
        decode = lambda p, e: (lambda shape: decode_labelme(p, classes, None, shape, names, where(p),  # noqa: E731
                                                            Path(e["image"]).name))
    else:
        folder = root / "masks"
        paths = input_files(root, folder, ".png", where, recursive=True) if folder.is_dir() else []
        decode = lambda p, e: (lambda shape: decode_index_png(p, classes, None, shape, where(p)))  # noqa: E731
    if not paths:
        raise CtemError(f"{where(root)}: no annotations of the task's {fmt} layout (e.g. "
                        f"{task.obj['files'][0]['annotation']})")
    out = []
    for p in paths:
        entry = files.get(_stem(p))
        if entry is None:
            raise CtemError(f"{where(p)}: not a file of task {task.task_id} ({task.path} lists "
                            f"{', '.join(sorted(files))}); a frame of another task or recording?")
        out.append((p, entry, decode(p, entry)))
    return out


def import_task(root: Path, coll: Collection, task: Task, overwrite: bool, where: Where) -> list[int]:
    """Add the annotations of ``task`` (unpacked at ``root``) to its trial's key frames; the frames annotated."""
    t = coll.trial(task.trial)
    classes = coll.classes
    if not t.recording_path.is_file():
        raise CtemError(f"{task.path}: trial {t.id} of {coll.root} has no recording.h5")
    items = task_items(root, task, classes, where)
    labels: dict[int, tuple[np.ndarray, Path, dict[str, Any]]] = {}
    with Recording(t.recording_path) as rec:
        task.check_collection(classes, rec, t.dir)
        declared = task.obj["recording"]
        if (declared["frames"], declared["height"], declared["width"]) != (rec.num_frames, *rec.shape):
            raise CtemError(f"{task.path}: field recording: {declared['frames']} frames of "
                            f"{declared['width']}x{declared['height']}, not the recording's {rec.num_frames} of "
                            f"{rec.shape[1]}x{rec.shape[0]}")
        for path, entry, decode in track(items, f"annotations {t.id}"):
            k = int(entry["frame"])
            if not 0 <= k < rec.num_frames:
                raise CtemError(f"{task.path}: frame {k} is not in trial {t.id} (frames 0..{rec.num_frames - 1})")
            if k in labels:
                raise CtemError(f"{where(path)}: frame {k} is already annotated by {where(labels[k][1])}")
            if abs(float(rec.stamps[k]) - float(entry["stamp"])) > 1e-9:
                raise CtemError(f"{task.path}: frame {k}: field stamp {entry['stamp']} is not the recording's "
                                f"{float(rec.stamps[k])}")
            if pixels_digest(rec.color(k)) != entry["image_digest"]:
                raise CtemError(f"{task.path}: frame {k}: the exported image is not frame {k} of {rec.path}")
            image = root / entry["image"]
            if image.exists() or image.is_symlink():
                regular_input(image, root, where(image))
                check_image_size(image, rec.shape, where(image))
                if pixels_digest(read_rgb(image)) != entry["image_digest"]:
                    raise CtemError(f"{where(image)}: not the image of frame {k} that the task exported (pixels "
                                    "differ: an image of another frame or recording?)")
            if task.format != "labelme":
                check_image_size(path, rec.shape, where(path), f"frame {k}")
            label = decode(rec.shape)
            if label.shape != rec.shape:
                raise CtemError(f"{where(path)}: mask is {label.shape[1]}x{label.shape[0]} (WxH) but frame {k} is "
                                f"{rec.shape[1]}x{rec.shape[0]}")
            classes.check_labels(label, where(path))
            labels[k] = (label, path, entry)
    existing = read_provenance(t)
    entries = dict(existing)
    stamp = now()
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
                      "file": path.relative_to(root).as_posix(), "imported": stamp, "changed": changed}
    folder = t.folder("annotations")
    with atomic_dir(folder, overwrite=True, lock=t.dir) as out:
        for k in existing:
            if k not in labels:
                (out / f"{frame_name(k)}.png").write_bytes(t.frame_path("annotations", k).read_bytes())
        for k, (label, _, _) in labels.items():
            write_label(out / f"{frame_name(k)}.png", label)
        write_json(out / PROVENANCE_NAME, provenance(t.id, entries), PROVENANCE_SCHEMA)
    return sorted(labels)


__all__ = ["PROVENANCE_NAME", "PROVENANCE_SCHEMA", "import_task", "now", "provenance", "read_provenance",
           "task_items"]
