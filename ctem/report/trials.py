"""What the report reads of one trial of a collection: its frames, which folders have a PNG for which frame,
``propagation.json``, ``partial.json``, ``review.json``, and what is missing. Missing or unreadable pieces
become problem lines, not errors (a report shows what there is)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.layout import IMAGE_FOLDER, LABEL_SOURCES, Trial
from ctem.io.recording import Recording
from ctem.report.common import try_read_json
from ctem.report.html import frame_ranges

# layers of the viewer, bottom to top: (name, label, extension)
LAYERS = (
    ("color", "colour", "jpg"),
    ("depth", "depth", "jpg"),
    ("confidence", "confidence", "jpg"),
    ("label", "labels", "png"),
    ("partial", "partial labels", "png"),
    ("error", "error vs ground truth", "png"),
)
DEFAULT_ON = ("color", "label")
WHAT = {"labels": "a propagated label", "confidence": "a confidence map", "partial": "a partial label",
        "ground_truth": "a ground-truth label", "annotations": "an annotation"}


@dataclass
class TrialInfo:
    """What the trial page shows, read from the trial's folder."""

    trial: Trial
    frames: list[int]
    shape: tuple[int, int] | None
    image_only: bool
    label_source: str | None
    have: dict[str, set[int]] = field(default_factory=dict)  # folder -> frames with a PNG
    propagation: dict[str, Any] | None = None
    partial: dict[str, Any] | None = None
    review: dict[int, float] | None = None
    problems: list[str] = field(default_factory=list)
    missing: dict[str, list[int]] = field(default_factory=dict)  # folder -> frames without a PNG
    absent: list[str] = field(default_factory=list)  # folders other trials have and this one lacks
    shown: list[int] = field(default_factory=list)
    name: str = ""  # the trial's safe name: its page is <name>.html, its pictures <name>/ (ctem.report.safe)

    @property
    def id(self) -> str:
        return self.trial.id


def sample_frames(frames: list[int], max_frames: int) -> list[int]:
    """``max_frames`` of ``frames`` evenly spaced (first and last included), or all of them."""
    if len(frames) <= max_frames:
        return list(frames)
    idx = np.unique(np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int))
    return [frames[i] for i in idx]


def _read_review(path: Path, root: Path, problems: list[str]) -> dict[int, float] | None:
    obj = try_read_json(path, None, problems, root=root)
    if obj is None:
        return None
    try:
        out = {}
        for i, f in enumerate(obj["frames"]):
            d = float(f["doubt"])
            if not math.isfinite(d):
                raise ValueError(f"frames[{i}].doubt is {d}")
            out[int(f["frame"])] = d
        return out
    except (KeyError, TypeError, ValueError) as e:
        problems.append(f"{path}: no doubt scores read ({e}); expected {{\"frames\": [{{\"frame\", \"doubt\"}}]}}")
        return None


def read_trial(trial: Trial, max_frames: int, folders_seen: set[str], name: str | None = None) -> TrialInfo:
    """Read what is on disk for ``trial``; missing or unreadable pieces become problems, not errors. ``name``:
    the trial's safe name in the report (default: its id)."""
    problems: list[str] = []
    image_only = trial.image_only
    shape = None
    if image_only:
        frames = trial.frames_in(IMAGE_FOLDER)
    elif trial.recording_path.is_file():
        with Recording(trial.recording_path) as rec:
            frames = list(range(rec.num_frames))
            shape = rec.shape
    else:
        frames = []
        problems.append(f"{trial.dir}: no recording.h5 and no images/: nothing to show")
    have: dict[str, set[int]] = {}
    for kind in ("annotations", "ground_truth", "labels", "confidence", "partial"):
        if trial.folder(kind).is_dir():
            try:
                have[kind] = set(trial.frames_in(kind))
            except CtemError as e:
                problems.append(str(e))
                have[kind] = set()
    label_source = next((k for k in LABEL_SOURCES if k in have), None)
    info = TrialInfo(trial, frames, shape, image_only, label_source, have, problems=problems,
                     name=trial.id if name is None else name)
    root = trial.collection.root
    info.propagation = try_read_json(trial.dir / "propagation.json", "propagation", problems, root=root)
    info.partial = try_read_json(trial.dir / "partial.json", "partial", problems, root=root)
    review = trial.dir / "review.json"
    info.review = _read_review(review, root, problems) if os.path.lexists(review) else None
    every = set(frames)
    for kind in ("labels", "confidence", "partial", "ground_truth"):
        if kind in have:
            lack = sorted(every - have[kind])
            if lack:
                info.missing[kind] = lack
    for kind in sorted(folders_seen - set(have)):
        if kind != "annotations":
            info.absent.append(kind)
    if "labels" in have and info.propagation is None and not any("propagation.json" in p for p in problems):
        problems.append(f"{trial.dir}: labels/ but no propagation.json: the timeline has no coverage")
    info.shown = sample_frames(frames, max_frames)
    return info


def missing_lines(info: TrialInfo) -> list[str]:
    """One line per folder of what the trial lacks: ``labels: 6 of 12 frames lack a propagated label (...)``."""
    n = len(info.frames)
    lines = []
    for kind, lack in info.missing.items():
        lines.append(f"{info.id}: {kind}/: {len(lack)} of {n} frames lack {WHAT[kind]} ({frame_ranges(lack, 12)})")
    for kind in info.absent:
        lines.append(f"{info.id}: no {kind}/ folder (other trials have one): every frame lacks {WHAT[kind]}")
    return lines


__all__ = ["DEFAULT_ON", "LAYERS", "WHAT", "TrialInfo", "missing_lines", "read_trial", "sample_frames"]
