"""Which frames of which trial a dataset keeps: the planning half of ``ctem build-splits`` (nothing is written).

Per trial (:func:`plan_trial`):

1. the candidate frames: every frame of the recording for label source ``labels`` or ``ground_truth`` (each
   selected frame must then have a label), the annotated key frames for ``annotations``, the frames with a
   ``partial/`` mask for a partially labelled trial; all the images of an image-only trial;
2. frame selection (:mod:`ctem.splits.select`): pose thinning, then image similarity to the last kept frame
   (image-only trials have no poses: similarity alone);
3. the class pixels of each kept frame's annotation (for the assignment and the statistics).

Across trials (:func:`drop_cross_trial`): a kept frame that is a near-duplicate (block SSIM above
``max_similarity``) of a kept frame of another trial is dropped (the later trial loses it; full trials come
before partial ones), so that no near-duplicate pair can straddle two splits. The pairs come from a candidate
search (:mod:`ctem.splits.candidates`), never from all pairs.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.io.layout import IMAGE_FOLDER, Trial, frame_name
from ctem.io.recording import Recording
from ctem.splits.candidates import DiskRows, near_duplicate_pairs, scratch_rows
from ctem.splits.params import SplitParams
from ctem.splits.select import Selection, select_frames
from ctem.splits.similarity import thumbnail


@dataclass
class TrialPlan:
    """One trial's share of the dataset: its kept frames, where their labels come from, and its split."""

    trial: Trial
    kind: str  #: full | partial
    num_frames: int
    candidates: int
    selection: Selection
    ann_folder: str  #: the folder the annotation (label used for training) comes from
    full_folder: str  #: the folder of full labels (label source, or annotations for an image-only trial)
    shapes: dict[int, tuple[int, int]]  #: kept frame -> (H, W) of its image
    frame_pixels: dict[int, np.ndarray]  #: kept frame -> (K,) class pixels of its annotation
    has_full: dict[int, bool] = field(default_factory=dict)
    has_partial: dict[int, bool] = field(default_factory=dict)
    split: str | None = None
    dropped_cross: set[int] = field(default_factory=set)
    #: rows [start, stop) of the kept frames' thumbnails in the run's :class:`DiskRows` (then
    #: ``selection.thumbs`` is emptied), None while the selection holds them
    thumb_rows: tuple[int, int] | None = None

    @property
    def image_only(self) -> bool:
        return self.trial.image_only

    @property
    def final(self) -> list[int]:
        """The kept frames less those dropped as near-duplicates of other trials."""
        return [f for f in self.selection.kept if f not in self.dropped_cross]

    @property
    def class_pixels(self) -> np.ndarray:
        """(K,) class pixels of the final frames' annotations."""
        return sum((self.frame_pixels[f] for f in self.final), np.zeros_like(next(iter(self.frame_pixels.values()))))

    def row(self) -> dict[str, object]:
        """The trial's row of ``splits.json``."""
        return {"trial": self.trial.id, "kind": self.kind, "split": self.split, "frames": self.num_frames,
                "candidates": self.candidates, "kept": len(self.final),
                "dropped_still": len(self.selection.dropped_still),
                "dropped_similar": len(self.selection.dropped_similar), "dropped_cross_trial": len(self.dropped_cross),
                "source": "images" if self.image_only else "recording", "label_source": self.full_folder,
                "thinning": "similarity" if self.image_only else "poses+similarity"}


def class_counts(label: np.ndarray, classes: ClassMap) -> np.ndarray:
    """(K,) int64 pixels of each class in an (H, W) label map (the ignore index not counted)."""
    lab = label[label != classes.ignore_index]
    return np.bincount(lab.ravel(), minlength=classes.num_classes)[: classes.num_classes].astype(np.int64)


class ImageFrames:
    """The frames of an image-only trial (``images/<frame>.png``), read like a recording's colour frames."""

    def __init__(self, trial: Trial) -> None:
        self.trial = trial
        self.frames = trial.frames_in(IMAGE_FOLDER)
        if not self.frames:
            raise CtemError(f"{trial.folder(IMAGE_FOLDER)}: image-only trial {trial.id} has no images")

    def color(self, f: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``f``."""
        return read_rgb(self.trial.frame_path(IMAGE_FOLDER, f))


@contextmanager
def trial_colors(trial: Trial) -> Iterator[Recording | ImageFrames]:
    """The trial's colour frames: its recording, or its ``images/`` for an image-only trial."""
    if trial.image_only:
        yield ImageFrames(trial)
    else:
        with Recording(trial.recording_path) as rec:
            yield rec


def _thumb(rgb: np.ndarray) -> np.ndarray:
    """The (48, 64) thumbnail kept for a frame, as float32: exactly its values (computed in float32), half the
    memory of float64 (12 KB a kept frame; the block SSIM computes in float32 either way)."""
    return thumbnail(rgb).astype(np.float32)


def _partial_candidates(trial: Trial) -> list[int]:
    candidates = trial.frames_in("partial")
    if not candidates:
        raise CtemError(f"{trial.folder('partial')}: trial {trial.id} is listed in partial_trials but has "
                        "no partial masks (run ctem make-partial)")
    return candidates


def image_only_label_source(trial: Trial, label_source: str) -> str:
    """The folder an image-only trial's full labels come from: ``label_source`` when the trial has label PNGs
    there, else ``annotations`` (which ``ctem import-images`` fills for every frame)."""
    return label_source if trial.frames_in(label_source) else "annotations"


def plan_trial(trial: Trial, kind: str, classes: ClassMap, params: SplitParams,
               store: DiskRows | None = None) -> TrialPlan:
    """Candidates, selection and class pixels of one trial (``kind`` full or partial). With ``store`` the kept
    frames' thumbnails are appended to it (the plan's ``thumb_rows`` says where) instead of staying in the
    selection, so that a collection's thumbnails are on disk, not in memory."""
    plan = _plan(trial, kind, classes, params)
    if store is not None:
        start = len(store)
        store.append(np.asarray(plan.selection.thumbs, np.float32).reshape(-1, *store.row))
        plan.thumb_rows = (start, len(store))
        plan.selection.thumbs = []
    return plan


def _plan(trial: Trial, kind: str, classes: ClassMap, params: SplitParams) -> TrialPlan:
    if trial.image_only:
        return _plan_image_trial(trial, kind, classes, params)
    label_source = params.label_source
    with Recording(trial.recording_path) as rec:
        n = rec.num_frames
        ann_folder = "partial" if kind == "partial" else label_source
        if kind == "partial":
            candidates = _partial_candidates(trial)
        elif label_source == "annotations":
            candidates = trial.frames_in("annotations")
            if not candidates:
                raise CtemError(f"{trial.folder('annotations')}: trial {trial.id} has no annotated frames "
                                "(label_source annotations)")
        else:
            if not trial.frames_in(label_source):
                hint = " (run ctem propagate-labels)" if label_source == "labels" else ""
                raise CtemError(f"{trial.folder(label_source)}: trial {trial.id} has no label PNGs "
                                f"(label_source {label_source}){hint}")
            candidates = list(range(n))
        beyond = [f for f in candidates if f >= n]
        if beyond:
            raise CtemError(f"{trial.frame_path(ann_folder, beyond[0])}: frame {beyond[0]} of trial {trial.id} is "
                            f"not in its recording (frames 0..{n - 1})")
        poses = rec.camera_poses(np.asarray(candidates, int))
        sel = select_frames(candidates, poses, lambda f: _thumb(rec.color(f)), params.min_translation,
                            params.min_rotation, params.max_similarity)
        shape = rec.shape
    return _count_kept(trial, kind, n, candidates, sel, ann_folder, label_source, {f: shape for f in sel.kept},
                       label_source, classes)


def _plan_image_trial(trial: Trial, kind: str, classes: ClassMap, params: SplitParams) -> TrialPlan:
    src = ImageFrames(trial)
    label_source = params.label_source
    full_folder = image_only_label_source(trial, label_source)
    ann_folder = "partial" if kind == "partial" else full_folder
    images = set(src.frames)
    if kind == "partial":
        candidates = _partial_candidates(trial)
        missing = [f for f in candidates if f not in images]
        if missing:
            raise CtemError(f"{trial.frame_path('partial', missing[0])}: frame {missing[0]} of image-only trial "
                            f"{trial.id} has no image {trial.frame_path(IMAGE_FOLDER, missing[0])}")
    else:
        if not trial.frames_in(full_folder):
            raise CtemError(f"{trial.folder(full_folder)}: image-only trial {trial.id} has no label PNGs "
                            f"(label_source {label_source}; image-only trials fall back to annotations/)")
        candidates = src.frames
    shapes: dict[int, tuple[int, int]] = {}

    def thumb(f: int) -> np.ndarray:
        rgb = src.color(f)
        shapes[f] = rgb.shape[:2]
        return _thumb(rgb)

    sel = select_frames(candidates, None, thumb, 0.0, 0.0, params.max_similarity)
    shapes = {f: shapes[f] for f in sel.kept}
    return _count_kept(trial, kind, len(src.frames), candidates, sel, ann_folder, full_folder, shapes, label_source,
                       classes)


def _count_kept(trial: Trial, kind: str, n: int, candidates: list[int], sel: Selection, ann_folder: str,
                full_folder: str, shapes: dict[int, tuple[int, int]], label_source: str,
                classes: ClassMap) -> TrialPlan:
    frame_pixels = {}
    has_full, has_partial = {}, {}
    for f in sel.kept:
        path = trial.frame_path(ann_folder, f)
        if not path.is_file():
            raise CtemError(f"{path}: label missing for selected frame {f} of trial {trial.id} "
                            f"(label_source {label_source})")
        frame_pixels[f] = class_counts(read_label(path, shapes[f], classes), classes)
        has_full[f] = trial.frame_path(full_folder, f).is_file()
        has_partial[f] = trial.frame_path("partial", f).is_file()
    return TrialPlan(trial, kind, n, len(candidates), sel, ann_folder, full_folder, shapes, frame_pixels, has_full,
                     has_partial)


def drop_cross_trial(plans: list[TrialPlan], max_similarity: float, store: DiskRows | None = None) -> None:
    """Drop kept frames that are near-duplicates (block SSIM > ``max_similarity``) of a kept frame of an earlier
    trial, full trials before partial ones (by id within each), so no near-duplicate pair can end up in two
    splits and none is counted twice.

    The pairs come from the candidate search of :mod:`ctem.splits.candidates` (a nearest-neighbour index on
    small descriptors proposes, the exact block SSIM decides), not from all pairs: n log n, not n^2. Then, trial
    after trial in that order, a frame is dropped when it has such a pair with a frame of an earlier trial that
    was not dropped itself: where the search finds every pair that all pairs would, the result is theirs.
    Memory: the thumbnails are read from ``store`` (where :func:`plan_trial` put them; plans without
    ``thumb_rows`` hold theirs in their selection) and the descriptors are written to a scratch file beside it,
    so only their 16-d projections (128 bytes a frame), the pairs and the kept frames' numbers are held; nothing
    of size n^2.
    """
    order = sorted(plans, key=lambda p: (p.kind == "partial", p.trial.id))
    frames = [f for p in order for f in p.selection.kept]
    if store is not None and all(getattr(p, "thumb_rows", None) is not None for p in order):
        rows = [np.arange(*p.thumb_rows) for p in order]
        sizes = [len(r) for r in rows]
        thumbs = store.view(np.concatenate(rows) if rows else np.zeros(0, np.int64))
        pairs = _pairs(thumbs, sizes, frames, max_similarity, store.path.parent)
    else:
        sizes = [len(p.selection.thumbs) for p in order]
        with scratch_rows() as scratch:
            thumbs = [t for p in order for t in p.selection.thumbs]  # references, not a copy
            pairs = _pairs(thumbs, sizes, frames, max_similarity, scratch.path.parent)
    groups = np.repeat(np.arange(len(order)), sizes)
    # pairs i < j, so j belongs to the later trial: j is dropped if some earlier i is not
    pairs = pairs[np.argsort(pairs[:, 1], kind="stable")]
    later = pairs[:, 1]
    starts = np.flatnonzero(np.r_[True, later[1:] != later[:-1]]) if len(pairs) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], len(pairs)] if len(pairs) else starts
    dropped = np.zeros(len(frames), bool)
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):  # j rising: every i < j is settled
        j = int(later[a])
        if not dropped[pairs[a:b, 0]].all():
            dropped[j] = True
            order[groups[j]].dropped_cross.add(frames[j])


def _pairs(thumbs: DiskRows | list[np.ndarray], sizes: list[int], frames: list[int], max_similarity: float,
           scratch: Path) -> np.ndarray:
    """The near-duplicate pairs of ``thumbs`` across trials (``sizes``: thumbnails per trial, in order)."""
    if len(frames) != len(thumbs):
        raise ValueError(f"selections hold {len(thumbs)} thumbnails for {len(frames)} kept frames")
    groups = np.repeat(np.arange(len(sizes)), sizes)
    return near_duplicate_pairs(thumbs, groups, threshold=max_similarity, scratch=scratch)[0]


def pack_size_conflict(plans: list[TrialPlan], split: str) -> str | None:
    """Why split ``split`` cannot be packed (a pack holds one image size; image-only trials may have many), or
    None when it can."""
    sizes: dict[tuple[int, int], str] = {}
    for p in plans:
        for f in p.final if p.split == split else ():
            sizes.setdefault(p.shapes[f], f"{p.trial.id}_{frame_name(f)}")
    if len(sizes) <= 1:
        return None
    (a, sa), (b, sb) = list(sizes.items())[:2]
    return (f"a pack needs one image size per split, split {split} has {len(sizes)} sizes ({sa} is {a[1]}x{a[0]}, "
            f"{sb} is {b[1]}x{b[0]})")


__all__ = ["ImageFrames", "TrialPlan", "class_counts", "drop_cross_trial", "image_only_label_source",
           "pack_size_conflict", "plan_trial", "trial_colors"]
