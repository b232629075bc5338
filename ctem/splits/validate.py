"""``ctem validate DATASET``: every check a dataset in the build-splits layout must pass.

* ``classes.json``, ``splits.json`` and ``stats.json`` exist and match their schemas;
* each sample's stem is ``<trial>_<frame:06d>``, unique, and its files sit where the layout puts them
  (``img_dir/<split>/<stem>.png``, ``ann_dir/<split>/<stem>.png``, alternates under ``ann_*_dir/train``);
* the files exist and are readable; images are 8-bit RGB, labels single-channel, all of one sample the same
  size; label values are class ids of ``classes.json`` or its ignore index;
* for a partial sample with a ``partial_annotation`` (a full one with a ``full_annotation``) the annotation
  is that label;
* no trial sits in two splits; partial samples are in train only; no file under the image / label folders
  is missing from ``splits.json``;
* ``stats.json`` agrees with the labels (images, labelled pixels, pixels and proportions per class);
* no near-duplicate pair (block SSIM above ``parameters.max_similarity`` of ``splits.json``, 0.95 when
  absent) crosses splits (found by the candidate search of :mod:`ctem.splits.candidates`, decided by the exact
  block SSIM; the thumbnails and descriptors are kept in a temporary file, so memory holds only a 16-d
  projection, 128 bytes, of each sample);
* a pack (``pack/<split>.h5``) holds the split's samples in order with the same pixels.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.inputs import decode_image
from ctem.io.labels import read_label, read_rgb
from ctem.io.schema import read_json
from ctem.splits.assign import SPLITS
from ctem.splits.candidates import DiskRows, near_duplicate_pairs, scratch_rows
from ctem.splits.pack import PackedSplit
from ctem.splits.similarity import thumbnail

DEFAULT_MAX_SIMILARITY = 0.95
FOLDERS = ("img_dir", "ann_dir", "ann_full_dir", "ann_partial_dir")
MAX_LISTED_PAIRS = 10


class _Problems(list):
    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit = limit
        self.extra = 0

    def add(self, message: str) -> None:
        if len(self) < self.limit:
            self.append(message)
        else:
            self.extra += 1


def _read_image(path: Path) -> np.ndarray:
    try:
        return decode_image(path, "image", modes=("RGB",))
    except CtemError as e:
        if "has mode" in str(e):
            raise CtemError(f"{path}: an image must be 8-bit RGB, got {str(e).rsplit('has ', 1)[-1]}") from None
        raise


def validate_dataset(path: Path | str, max_problems: int = 200) -> list[str]:
    """The problems of the dataset at ``path`` (empty when it is valid), each one line naming the file."""
    root = Path(path)
    if not root.is_dir():
        return [f"{root}: dataset folder not found"]
    problems = _Problems(max_problems)
    classes = splits = stats = None
    try:
        classes = ClassMap.load(root / "classes.json")
    except CtemError as e:
        problems.add(str(e))
    try:
        splits = read_json(root / "splits.json", "splits")
    except CtemError as e:
        problems.add(str(e))
    try:
        stats = read_json(root / "stats.json", "stats")
    except CtemError as e:
        problems.add(str(e))
    if splits is not None:
        with scratch_rows() as store:  # the samples' thumbnails, on disk for the run
            _check(root, classes, splits, stats, problems, store)
    out = list(problems)
    if problems.extra:
        out.append(f"{root}: ... and {problems.extra} more problem(s)")
    return out


def _check(root: Path, classes: ClassMap | None, splits: dict[str, Any], stats: dict[str, Any] | None,
           problems: _Problems, store: DiskRows) -> None:
    sp = root / "splits.json"
    samples = splits["samples"]
    seen: dict[str, int] = {}
    trial_splits: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    listed: set[str] = set()
    for i, s in enumerate(samples):
        where = f"{sp}: samples/{i} ({s['stem']})"
        stem, split = s["stem"], s["split"]
        if stem != f"{s['trial']}_{s['frame']:06d}":
            problems.add(f"{where}: stem should be <trial>_<frame:06d> = {s['trial']}_{s['frame']:06d}")
        if stem in seen:
            problems.add(f"{where}: stem also used by samples/{seen[stem]}")
        seen.setdefault(stem, i)
        trial_splits[s["trial"]][split] += 1
        if s["kind"] == "partial" and split != "train":
            problems.add(f"{where}: partial sample in split {split} (partial samples are train only)")
        expected = {"image": f"img_dir/{split}/{stem}.png", "annotation": f"ann_dir/{split}/{stem}.png",
                    "full_annotation": f"ann_full_dir/train/{stem}.png",
                    "partial_annotation": f"ann_partial_dir/train/{stem}.png"}
        for key, want in expected.items():
            got = s[key]
            if got is None:
                continue
            listed.add(got)
            if key in ("full_annotation", "partial_annotation") and split != "train":
                problems.add(f"{where}: field {key} on a {split} sample (alternate labels are train only)")
            elif got != want:
                problems.add(f"{where}: field {key} is {got}, the layout puts it at {want}")
    for trial, by_split in sorted(trial_splits.items()):
        if len(by_split) > 1:
            parts = ", ".join(f"{n} in {s}" for s, n in sorted(by_split.items(), key=lambda x: SPLITS.index(x[0])))
            problems.add(f"{sp}: trial {trial} sits in {len(by_split)} splits ({parts}); a trial belongs to one split")
    for j, row in enumerate(splits.get("trials", [])):
        by_split = trial_splits.get(row["trial"], {})
        n = sum(by_split.values())
        if n != row["kept"] or (n and set(by_split) != {row["split"]}):
            problems.add(f"{sp}: trials/{j} ({row['trial']}): says {row['kept']} sample(s) in {row['split']}, the "
                         f"samples have {n} in {', '.join(sorted(by_split)) or 'none'}")
    for folder in FOLDERS:
        base = root / folder
        if base.is_dir():
            for f in sorted(base.rglob("*")):
                if f.is_file() and f.relative_to(root).as_posix() not in listed:
                    problems.add(f"{f}: not listed in splits.json")

    k = classes.num_classes if classes is not None else 0
    counts = {s: np.zeros(max(k, 1), np.int64) for s in SPLITS}
    images = {s: 0 for s in SPLITS}
    counts_ok = classes is not None
    thumbs: dict[str, list[tuple[str, int]]] = {s: [] for s in SPLITS}  #: split -> (stem, row of ``store``)
    for i, s in enumerate(samples):
        split = s["split"]
        images[split] += 1
        where = f"{sp}: samples/{i} ({s['stem']})"
        try:
            img = _read_image(root / s["image"])
        except CtemError as e:
            problems.add(f"{e} ({where}, field image)")
            counts_ok = False
            continue
        thumbs[split].append((s["stem"], len(store)))
        store.append(thumbnail(img).astype(np.float32))  # exact: computed in float32
        shape = img.shape[:2]
        labels = {}
        for key in ("annotation", "full_annotation", "partial_annotation"):
            if s[key] is None:
                continue
            try:
                labels[key] = read_label(root / s[key], shape, classes)
            except CtemError as e:
                problems.add(f"{e} ({where}, field {key})")
        if "annotation" not in labels:
            counts_ok = False
            continue
        ann = labels["annotation"]
        alt = "partial_annotation" if s["kind"] == "partial" else "full_annotation"
        if alt in labels and not np.array_equal(labels[alt], ann):
            problems.add(f"{root / s['annotation']}: differs from {s[alt]} although the sample's kind is {s['kind']} "
                         f"({where})")
        if classes is not None:
            lab = ann[ann != classes.ignore_index]
            counts[split] += np.bincount(lab.ravel(), minlength=k)[:k]

    if stats is not None:
        _check_stats(root, classes, stats, images, counts if counts_ok else None, problems)
    _check_duplicates(root, splits, thumbs, store, problems)
    _check_packs(root, samples, classes, problems)


def _check_stats(root: Path, classes: ClassMap | None, stats: dict[str, Any], images: dict[str, int],
                 counts: dict[str, np.ndarray] | None, problems: _Problems) -> None:
    st = root / "stats.json"
    if classes is not None and stats["classes"] != classes.names:
        problems.add(f"{st}: field classes {stats['classes']} differs from classes.json {classes.names}")
    for s in SPLITS:
        entry = stats["splits"][s]
        if entry["images"] != images[s]:
            problems.add(f"{st}: field splits/{s}/images is {entry['images']}, splits.json has {images[s]}")
        px, pr = entry["class_pixels"], entry["class_proportions"]
        if classes is not None and (len(px) != classes.num_classes or len(pr) != classes.num_classes):
            problems.add(f"{st}: splits/{s}: class_pixels / class_proportions need {classes.num_classes} entries, "
                         f"got {len(px)} / {len(pr)}")
            continue
        if sum(px) != entry["labelled_pixels"]:
            problems.add(f"{st}: field splits/{s}/labelled_pixels {entry['labelled_pixels']} is not the sum of "
                         f"class_pixels ({sum(px)})")
        total = sum(px)
        want = [c / total for c in px] if total else [0.0] * len(px)
        if not np.allclose(pr, want, atol=1e-9, rtol=0):
            problems.add(f"{st}: field splits/{s}/class_proportions are not class_pixels / labelled_pixels")
        if counts is not None and list(map(int, counts[s])) != list(px):
            problems.add(f"{st}: field splits/{s}/class_pixels {list(px)} differ from the labels in ann_dir/{s} "
                         f"({counts[s].tolist()})")


def _check_duplicates(root: Path, splits: dict[str, Any], thumbs: dict[str, list[tuple[str, int]]],
                      store: DiskRows, problems: _Problems) -> None:
    threshold = splits["parameters"].get("max_similarity", DEFAULT_MAX_SIMILARITY)
    if not isinstance(threshold, (int, float)) or not 0 < threshold <= 1:
        problems.add(f"{root / 'splits.json'}: field parameters/max_similarity {threshold!r} is not in (0, 1]; "
                     f"checked near-duplicates at {DEFAULT_MAX_SIMILARITY}")
        threshold = DEFAULT_MAX_SIMILARITY
    # the candidate search proposes, the exact block SSIM decides (n log n, not all pairs of two splits)
    order = [s for s in SPLITS if thumbs[s]]
    flat = store.view([r for s in order for _, r in thumbs[s]])
    split_of = np.repeat(np.arange(len(order)), [len(thumbs[s]) for s in order])
    local = np.concatenate([np.arange(len(thumbs[s])) for s in order]) if order else np.zeros(0, int)
    pairs, sims = near_duplicate_pairs(flat, split_of, threshold=threshold, scratch=store.path.parent)
    # listed as all pairs of (train, val), (train, test), (val, test) list them: by similarity, then split pair,
    # then row, then column
    keyed = sorted((-v, int(split_of[i]), int(split_of[j]), int(local[i]), int(local[j]))
                   for (i, j), v in zip(pairs.tolist(), sims.tolist(), strict=True))
    found = [(-v, order[a], thumbs[order[a]][i][0], order[b], thumbs[order[b]][j][0]) for v, a, b, i, j in keyed]
    for sim, a, sa, b, sb in found[:MAX_LISTED_PAIRS]:
        problems.add(f"{root}: near-duplicate pair across splits: {a}/{sa} and {b}/{sb} (similarity {sim:.3f} > "
                     f"{threshold:g})")
    if len(found) > MAX_LISTED_PAIRS:
        problems.add(f"{root}: {len(found) - MAX_LISTED_PAIRS} more near-duplicate pair(s) across splits")


def _check_packs(root: Path, samples: list[dict[str, Any]], classes: ClassMap | None, problems: _Problems) -> None:
    folder = root / "pack"
    if not folder.is_dir():
        return
    for path in sorted(folder.iterdir()):
        if path.suffix != ".h5" or path.stem not in SPLITS:
            problems.add(f"{path}: not a pack (pack/ holds <split>.h5 for splits {', '.join(SPLITS)})")
            continue
        rows = [s for s in samples if s["split"] == path.stem]
        try:
            with PackedSplit(path) as pk:
                if pk.meta["split"] != path.stem:
                    problems.add(f"{path}: meta split is {pk.meta['split']}, the file name says {path.stem}")
                if classes is not None and pk.meta["classes"] != classes.names:
                    problems.add(f"{path}: meta classes differ from classes.json")
                if pk.stems != [s["stem"] for s in rows]:
                    problems.add(f"{path}: stems differ from the {path.stem} samples of splits.json (in order)")
                    continue
                for i, s in enumerate(rows):
                    image, ann = pk[i]
                    try:
                        same = (np.array_equal(image, read_rgb(root / s["image"]))
                                and np.array_equal(ann, read_label(root / s["annotation"])))
                    except CtemError:
                        continue  # already reported with the sample
                    if not same:
                        problems.add(f"{path}: sample {i} ({s['stem']}) differs from its PNG files")
        except CtemError as e:
            problems.add(str(e))
