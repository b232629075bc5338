"""``ctem build-splits``: a collection to a CTEM dataset split by trial, thinned of near-duplicates.

Steps:

1. per trial, the candidate frames: every frame of the recording for ``--label-source labels`` or
   ``ground_truth`` (each selected frame must then have a label), the annotated key frames for
   ``annotations``, the frames with a ``partial/`` mask for a partially labelled trial;
2. frame selection (:mod:`ctem.splits.select`): pose thinning, then image similarity to the last kept frame;
   then a frame that is a near-duplicate (block SSIM above ``max_similarity``) of a kept frame of another
   trial is dropped too (the later trial loses it; full trials come before partial ones), so that no
   near-duplicate pair can straddle two splits;
3. assignment of whole trials to train / val / test (:mod:`ctem.splits.assign`), partial trials in train;
4. the dataset is written atomically (see :mod:`ctem.splits` for the layout), with ``splits.json``,
   ``stats.json``, ``class_proportions.png`` (bar chart) and optional HDF5 packs; a summary table is printed.

Image-only trials (``ctem import-images``: ``images/`` + ``annotations/``, no recording) mix freely with
recorded ones. Their candidates are all their images; having no poses, they are thinned by image similarity
alone (``dropped_still`` is 0; the trial row says ``"thinning": "similarity"``). Their full labels come from
the ``--label-source`` folder when they have one, else from ``annotations/`` (every frame of an image-only
trial is labelled by a person, and they have no propagated ``labels/``): the trial row's ``label_source`` and
the printed summary say so. Their images may differ in size, from trial to trial and frame to frame (only
``--pack`` needs one size per split).

Same inputs and seed, same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import console, is_quiet, make_progress, track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb, write_label, write_rgb
from ctem.io.layout import IMAGE_FOLDER, Collection, Trial, frame_name
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.splits.assign import SPLITS, Assignment, Unit, assign_trials
from ctem.splits.pack import write_pack
from ctem.splits.select import Selection, select_frames
from ctem.splits.similarity import DESCRIPTION, similarity_matrix, thumbnail

LABEL_SOURCES = ("labels", "annotations", "ground_truth")
DEFAULT_RATIOS = (0.7, 0.13, 0.17)
RATIO_SLACK = 0.01
CHART = "class_proportions.png"


@dataclass
class _TrialPlan:
    trial: Trial
    kind: str  # full | partial
    num_frames: int
    candidates: int
    selection: Selection
    ann_folder: str  # the folder the annotation (label used for training) comes from
    full_folder: str  # the folder of full labels (label source, or annotations for an image-only trial)
    shapes: dict[int, tuple[int, int]]  # kept frame -> (H, W) of its image
    frame_pixels: dict[int, np.ndarray]  # kept frame -> (K,) class pixels of its annotation
    has_full: dict[int, bool] = field(default_factory=dict)
    has_partial: dict[int, bool] = field(default_factory=dict)
    split: str | None = None
    dropped_cross: set[int] = field(default_factory=set)

    @property
    def image_only(self) -> bool:
        return self.trial.image_only

    @property
    def final(self) -> list[int]:
        return [f for f in self.selection.kept if f not in self.dropped_cross]

    @property
    def class_pixels(self) -> np.ndarray:
        return sum((self.frame_pixels[f] for f in self.final), np.zeros_like(next(iter(self.frame_pixels.values()))))


@dataclass
class SplitsReport:
    """What :func:`build_splits` wrote."""

    out: Path
    trials: dict[str, list[str]]  #: split -> trial ids
    images: dict[str, int]  #: split -> samples
    achieved: dict[str, float]  #: split -> share of the images
    stats: dict[str, Any]  #: the content of stats.json
    assignment: Assignment
    trial_rows: list[dict[str, Any]]  #: per trial: kind, split, frames, candidates, kept, dropped_*
    chart: Path
    packs: list[Path]


def parse_ratios(text: str) -> tuple[float, float, float]:
    """``"0.7,0.13,0.17"`` -> (0.7, 0.13, 0.17); a clear error on anything else (sum checked later)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise CtemError(f"--ratios must be three numbers (train,val,test) such as 0.7,0.13,0.17, "
                        f"got {text!r}") from None
    if len(values) != 3:
        raise CtemError(f"--ratios must be three numbers (train,val,test), got {len(values)}: {text!r}")
    return values  # type: ignore[return-value]


def _check_params(ratios, min_translation, min_rotation, max_similarity, label_source, pack) -> tuple[float, ...]:
    ratios = tuple(float(r) for r in ratios)
    if len(ratios) != 3 or not all(math.isfinite(r) and r > 0 for r in ratios):
        raise CtemError(f"--ratios must be three positive numbers (train,val,test), got {list(ratios)}")
    if abs(sum(ratios) - 1.0) > 1e-6:
        raise CtemError(f"--ratios must sum to 1, got {','.join(f'{r:g}' for r in ratios)} (sum {sum(ratios):.6g})")
    for name, v in (("--min-translation", min_translation), ("--min-rotation", min_rotation)):
        if not (math.isfinite(v) and v >= 0):
            raise CtemError(f"{name} must be a number >= 0, got {v}")
    if not (math.isfinite(max_similarity) and 0 < max_similarity <= 1):
        raise CtemError(f"--max-similarity must be in (0, 1], got {max_similarity}")
    if label_source not in LABEL_SOURCES:
        raise CtemError(f"--label-source must be one of {', '.join(LABEL_SOURCES)}, got {label_source!r}")
    bad = [p for p in pack if p not in SPLITS]
    if bad:
        raise CtemError(f"--pack takes split names ({', '.join(SPLITS)} or all), got {', '.join(bad)}")
    return ratios


def _check_out(collection: Path, out: Path) -> None:
    c, o = collection.resolve(), out.resolve()
    if o == c or o in c.parents or (c / "trials") in (o, *o.parents):
        raise CtemError(f"{out}: the dataset folder must not be the collection {collection}, hold it, "
                        "or lie inside its trials/ folder")


def _class_counts(label: np.ndarray, classes: ClassMap) -> np.ndarray:
    lab = label[label != classes.ignore_index]
    return np.bincount(lab.ravel(), minlength=classes.num_classes)[: classes.num_classes].astype(np.int64)


class _ImageFrames:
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
def _colors(trial: Trial) -> Iterator[Recording | _ImageFrames]:
    """The trial's colour frames: its recording, or its ``images/`` for an image-only trial."""
    if trial.image_only:
        yield _ImageFrames(trial)
    else:
        with Recording(trial.recording_path) as rec:
            yield rec


def _image_only_label_source(trial: Trial, label_source: str) -> str:
    """The folder an image-only trial's full labels come from: ``label_source`` when the trial has label PNGs
    there, else ``annotations`` (which ``ctem import-images`` fills for every frame)."""
    return label_source if trial.frames_in(label_source) else "annotations"


def _plan_image_trial(trial: Trial, kind: str, label_source: str, classes: ClassMap,
                      max_similarity: float) -> _TrialPlan:
    src = _ImageFrames(trial)
    full_folder = _image_only_label_source(trial, label_source)
    ann_folder = "partial" if kind == "partial" else full_folder
    images = set(src.frames)
    if kind == "partial":
        candidates = trial.frames_in("partial")
        if not candidates:
            raise CtemError(f"{trial.folder('partial')}: trial {trial.id} is listed in --partial-trials but has "
                            "no partial masks (run ctem make-partial)")
        missing = [f for f in candidates if f not in images]
        if missing:
            raise CtemError(f"{trial.frame_path('partial', missing[0])}: frame {missing[0]} of image-only trial "
                            f"{trial.id} has no image {trial.frame_path(IMAGE_FOLDER, missing[0])}")
    else:
        if not trial.frames_in(full_folder):
            raise CtemError(f"{trial.folder(full_folder)}: image-only trial {trial.id} has no label PNGs "
                            f"(--label-source {label_source}; image-only trials fall back to annotations/)")
        candidates = src.frames
    shapes: dict[int, tuple[int, int]] = {}

    def thumb(f: int) -> np.ndarray:
        rgb = src.color(f)
        shapes[f] = rgb.shape[:2]
        return thumbnail(rgb)

    sel = select_frames(candidates, None, thumb, 0.0, 0.0, max_similarity)
    shapes = {f: shapes[f] for f in sel.kept}
    return _count_kept(trial, kind, len(src.frames), candidates, sel, ann_folder, full_folder, shapes, label_source,
                       classes)


def _count_kept(trial: Trial, kind: str, n: int, candidates: list[int], sel: Selection, ann_folder: str,
                full_folder: str, shapes: dict[int, tuple[int, int]], label_source: str,
                classes: ClassMap) -> _TrialPlan:
    frame_pixels = {}
    has_full, has_partial = {}, {}
    for f in sel.kept:
        path = trial.frame_path(ann_folder, f)
        if not path.is_file():
            raise CtemError(f"{path}: label missing for selected frame {f} of trial {trial.id} "
                            f"(--label-source {label_source})")
        frame_pixels[f] = _class_counts(read_label(path, shapes[f], classes), classes)
        has_full[f] = trial.frame_path(full_folder, f).is_file()
        has_partial[f] = trial.frame_path("partial", f).is_file()
    return _TrialPlan(trial, kind, n, len(candidates), sel, ann_folder, full_folder, shapes, frame_pixels, has_full,
                      has_partial)


def _plan_trial(trial: Trial, kind: str, label_source: str, classes: ClassMap, min_translation: float,
                min_rotation: float, max_similarity: float) -> _TrialPlan:
    if trial.image_only:
        return _plan_image_trial(trial, kind, label_source, classes, max_similarity)
    with Recording(trial.recording_path) as rec:
        n = rec.num_frames
        ann_folder = "partial" if kind == "partial" else label_source
        if kind == "partial":
            candidates = trial.frames_in("partial")
            if not candidates:
                raise CtemError(f"{trial.folder('partial')}: trial {trial.id} is listed in --partial-trials but has "
                                "no partial masks (run ctem make-partial)")
        elif label_source == "annotations":
            candidates = trial.frames_in("annotations")
            if not candidates:
                raise CtemError(f"{trial.folder('annotations')}: trial {trial.id} has no annotated frames "
                                "(--label-source annotations)")
        else:
            if not trial.frames_in(label_source):
                hint = " (run ctem propagate-labels)" if label_source == "labels" else ""
                raise CtemError(f"{trial.folder(label_source)}: trial {trial.id} has no label PNGs "
                                f"(--label-source {label_source}){hint}")
            candidates = list(range(n))
        beyond = [f for f in candidates if f >= n]
        if beyond:
            raise CtemError(f"{trial.frame_path(ann_folder, beyond[0])}: frame {beyond[0]} of trial {trial.id} is "
                            f"not in its recording (frames 0..{n - 1})")
        poses = rec.camera_poses(np.asarray(candidates, int))
        sel = select_frames(candidates, poses, lambda f: thumbnail(rec.color(f)), min_translation, min_rotation,
                            max_similarity)
        shape = rec.shape
    return _count_kept(trial, kind, n, candidates, sel, ann_folder, label_source, {f: shape for f in sel.kept},
                       label_source, classes)


def _drop_cross_trial(plans: list[_TrialPlan], max_similarity: float) -> None:
    """Drop kept frames that are near-duplicates (block SSIM > ``max_similarity``) of a kept frame of an earlier
    trial, full trials before partial ones (by id within each), so no near-duplicate pair can end up in two
    splits and none is counted twice."""
    kept: list[np.ndarray] = []
    for p in sorted(plans, key=lambda p: (p.kind == "partial", p.trial.id)):
        thumbs = np.stack(p.selection.thumbs)
        if kept:
            sim = similarity_matrix(thumbs, np.stack(kept))
            for f, row in zip(p.selection.kept, sim, strict=True):
                if np.any(row > max_similarity):
                    p.dropped_cross.add(f)
        kept += [t for f, t in zip(p.selection.kept, thumbs, strict=True) if f not in p.dropped_cross]


def _stats_split(images: int, counts: np.ndarray, trials: list[str]) -> dict[str, Any]:
    total = int(counts.sum())
    props = (counts / total).tolist() if total else [0.0] * len(counts)
    return {"images": images, "labelled_pixels": total, "class_pixels": [int(c) for c in counts],
            "class_proportions": props, "trials": trials}


def plot_class_proportions(stats: dict[str, Any], path: Path) -> None:
    """Bar chart of the class proportions p_k per split (grouped bars, one group per class)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = stats["classes"]
    x = np.arange(len(names))
    width = 0.8 / len(SPLITS)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(names) + 2), 4.0), dpi=100)
    for i, s in enumerate(SPLITS):
        st = stats["splits"][s]
        ax.bar(x + (i - (len(SPLITS) - 1) / 2) * width, st["class_proportions"], width,
               label=f"{s} ({st['images']} images)", color=("#4c72b0", "#dd8452", "#55a868")[i % 3])
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylabel("share of labelled pixels")
    ax.set_title("class proportions per split")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def _print_summary(report: SplitsReport, ratios: Sequence[float], classes: ClassMap, label_source: str) -> None:
    if is_quiet():
        return
    from rich.table import Table

    table = Table(title=f"dataset {report.out}")
    for col in ("split", "trials", "images", "share", "target", "labelled px"):
        table.add_column(col, justify="left" if col == "split" else "right")
    props = Table(title="class proportions p_k (share of labelled pixels)")
    props.add_column("split")
    for name in classes.names:
        props.add_column(name, justify="right")
    for i, s in enumerate(SPLITS):
        st = report.stats["splits"][s]
        table.add_row(s, str(len(report.trials[s])), str(st["images"]), f"{report.achieved[s]:.3f}",
                      f"{ratios[i]:.3f}", f"{st['labelled_pixels']:,}")
        props.add_row(s, *(f"{p:.3f}" for p in st["class_proportions"]))
    console.print(table)
    console.print(props)
    dropped = {k: sum(r[k] for r in report.trial_rows) for k in ("dropped_still", "dropped_similar",
                                                                   "dropped_cross_trial")}
    image_rows = [r for r in report.trial_rows if r["source"] == "images"]
    if image_rows:
        fallback = [r["trial"] for r in image_rows if r["label_source"] != label_source]
        line = (f"{len(image_rows)} image-only trial(s) ({', '.join(r['trial'] for r in image_rows)}): no poses, "
                "thinned by image similarity only")
        if fallback:
            line += (f"; full labels of {', '.join(fallback)} from annotations/ (they have no {label_source}/ "
                     f"for --label-source {label_source})")
        console.print(line)
    console.print(f"frames dropped: {dropped['dropped_still']} still, {dropped['dropped_similar']} similar, "
                  f"{dropped['dropped_cross_trial']} near-duplicates of other trials; assignment by "
                  f"{report.assignment.method}, ratio error {report.assignment.ratio_error:.3f} "
                  f"(best {report.assignment.best_ratio_error:.3f}), class distance "
                  f"{report.assignment.class_distance:.3f}; chart {report.chart}")


def build_splits(
    collection: Path | str,
    out: Path | str,
    ratios: Sequence[float] = DEFAULT_RATIOS,
    min_translation: float = 0.05,
    min_rotation: float = 3.0,
    max_similarity: float = 0.95,
    partial_trials: Sequence[str] = (),
    label_source: str = "labels",
    seed: int = 0,
    pack: Sequence[str] = (),
    overwrite: bool = False,
) -> SplitsReport:
    """Build a dataset from ``collection`` into ``out`` (see the module docstring).

    ``ratios``: target shares of kept images (train, val, test), positive, summing to 1.
    ``min_translation`` (m) / ``min_rotation`` (degrees): camera motion needed since the last kept frame.
    ``max_similarity``: block SSIM above which a frame is a near-duplicate.
    ``partial_trials``: trials trained on their ``partial/`` masks, train only.
    ``label_source``: full-label folder (``labels`` = propagated, ``annotations``, ``ground_truth``).
    ``pack``: splits to write as HDF5 packs too (``pack/<split>.h5``).
    """
    collection, out = Path(collection), Path(out)
    pack = tuple(SPLITS if "all" in pack else pack)
    ratios = _check_params(ratios, float(min_translation), float(min_rotation), float(max_similarity),
                           label_source, pack)
    coll = Collection.open(collection)
    _check_out(collection, out)
    check_overwrite(out, overwrite)
    classes = coll.classes
    if sorted(classes.ids) != list(range(classes.num_classes)):
        raise CtemError(f"{coll.classes_path}: a dataset needs class ids 0..K-1, got {classes.ids}")
    trials = coll.trials()
    partial = sorted(set(partial_trials))
    for t in partial:
        coll.trial(t)  # a clear error for an unknown id
    n_free = len(trials) - len(partial)
    if len(trials) < len(SPLITS) or n_free < len(SPLITS) - (1 if partial else 0):
        raise CtemError(f"{collection}: {len(trials)} trial(s) ({len(partial)} partial, train only) cannot fill "
                        f"{len(SPLITS)} splits; every split needs a whole trial of its own, val and test "
                        "fully labelled ones")

    plans = [
        _plan_trial(t, "partial" if t.id in partial else "full", label_source, classes, float(min_translation),
                    float(min_rotation), float(max_similarity))
        for t in track(trials, "select frames")
    ]
    _drop_cross_trial(plans, float(max_similarity))
    empty = [p.trial.id for p in plans if not p.final]
    units = [Unit(p.trial.id, len(p.final), p.class_pixels, "train" if p.kind == "partial" else None)
             for p in plans if p.final]
    try:
        assignment = assign_trials(units, ratios, seed=seed, slack=RATIO_SLACK)
    except CtemError as e:
        why = f" (trials {', '.join(empty)} are near-duplicates of other trials throughout)" if empty else ""
        raise CtemError(f"{collection}: {e}{why}") from None
    for p in plans:
        p.split = assignment.splits.get(p.trial.id)

    for s in pack:  # a pack holds one image size (image-only trials may have many): say so before writing
        sizes: dict[tuple[int, int], str] = {}
        for p in plans:
            for f in p.final if p.split == s else ():
                sizes.setdefault(p.shapes[f], f"{p.trial.id}_{frame_name(f)}")
        if len(sizes) > 1:
            (a, sa), (b, sb) = list(sizes.items())[:2]
            raise CtemError(f"{out}: --pack {s}: a pack needs one image size per split, split {s} has "
                            f"{len(sizes)} sizes ({sa} is {a[1]}x{a[0]}, {sb} is {b[1]}x{b[0]}); leave --pack out "
                            "(or import the image sets with --tile)")
    images = {s: sum(len(p.final) for p in plans if p.split == s) for s in SPLITS}
    total = sum(images.values())
    achieved = {s: images[s] / total for s in SPLITS}
    trial_rows = [
        {"trial": p.trial.id, "kind": p.kind, "split": p.split, "frames": p.num_frames, "candidates": p.candidates,
         "kept": len(p.final), "dropped_still": len(p.selection.dropped_still),
         "dropped_similar": len(p.selection.dropped_similar), "dropped_cross_trial": len(p.dropped_cross),
         "source": "images" if p.image_only else "recording", "label_source": p.full_folder,
         "thinning": "similarity" if p.image_only else "poses+similarity"}
        for p in plans
    ]
    parameters = {
        "ratios": list(ratios),
        "min_translation": float(min_translation),
        "min_rotation": float(min_rotation),
        "max_similarity": float(max_similarity),
        "similarity": DESCRIPTION,
        "partial_trials": partial,
        "label_source": label_source,
        "seed": int(seed),
        "ratio_slack": RATIO_SLACK,
        "pack": list(pack),
        "assignment": {"method": assignment.method, "ratio_error": assignment.ratio_error,
                       "best_ratio_error": assignment.best_ratio_error,
                       "class_distance": assignment.class_distance, "achieved_ratios": achieved},
    }

    counts = {s: np.zeros(classes.num_classes, np.int64) for s in SPLITS}
    samples: list[dict[str, Any]] = []
    packs: list[Path] = []
    with atomic_dir(out, overwrite) as tmp:
        classes.save(tmp / "classes.json")
        with make_progress() as progress:
            task = progress.add_task("write dataset", total=total)
            for p in plans:
                with _colors(p.trial) as src:
                    for f in p.final:
                        samples.append(_write_sample(tmp, p, f, src.color(f), classes, counts))
                        progress.advance(task)
        stats = {"version": 1, "classes": classes.names,
                 "splits": {s: _stats_split(images[s], counts[s], [p.trial.id for p in plans if p.split == s])
                            for s in SPLITS}}
        write_json(tmp / "stats.json", stats, "stats")
        write_json(tmp / "splits.json", {"version": 1, "collection": str(collection.resolve()),
                                         "parameters": parameters, "samples": samples, "trials": trial_rows},
                   "splits")
        plot_class_proportions(stats, tmp / CHART)
        for s in pack:
            rows = [x for x in samples if x["split"] == s]
            write_pack(tmp / "pack" / f"{s}.h5", s, [x["stem"] for x in rows],
                       ((read_rgb(tmp / x["image"]), read_label(tmp / x["annotation"])) for x in rows),
                       classes.names, classes.ignore_index)
            packs.append(out / "pack" / f"{s}.h5")
    report = SplitsReport(out, {s: [p.trial.id for p in plans if p.split == s] for s in SPLITS}, images, achieved,
                          stats, assignment, trial_rows, out / CHART, packs)
    _print_summary(report, ratios, classes, label_source)
    return report


def _write_sample(root: Path, p: _TrialPlan, f: int, color: np.ndarray, classes: ClassMap,
                  counts: dict[str, np.ndarray]) -> dict[str, Any]:
    """Write frame ``f`` of plan ``p`` with its (H, W, 3) ``color``; return its splits.json sample."""
    tid, split = p.trial.id, p.split
    stem = f"{tid}_{frame_name(f)}"
    image_rel = f"img_dir/{split}/{stem}.png"
    ann_rel = f"ann_dir/{split}/{stem}.png"
    shape = p.shapes[f]
    write_rgb(root / image_rel, color)
    src = p.trial.frame_path(p.ann_folder, f)
    ann = read_label(src, shape, classes)
    write_label(root / ann_rel, ann)
    counts[split] += _class_counts(ann, classes)
    full_rel = partial_rel = None
    if split == "train" and p.has_full.get(f) and p.has_partial.get(f):
        full_rel = f"ann_full_dir/train/{stem}.png"
        partial_rel = f"ann_partial_dir/train/{stem}.png"
        full = ann if p.kind == "full" else read_label(p.trial.frame_path(p.full_folder, f), shape, classes)
        part = ann if p.kind == "partial" else read_label(p.trial.frame_path("partial", f), shape, classes)
        write_label(root / full_rel, full)
        write_label(root / partial_rel, part)
    return {
        "stem": stem, "trial": tid, "frame": int(f), "split": split, "kind": p.kind,
        "image": image_rel, "annotation": ann_rel, "full_annotation": full_rel, "partial_annotation": partial_rel,
        "source_image": (f"trials/{tid}/{IMAGE_FOLDER}/{frame_name(f)}.png" if p.image_only
                         else f"trials/{tid}/recording.h5#{f}"),
        "source_label": f"trials/{tid}/{p.ann_folder}/{frame_name(f)}.png",
    }
