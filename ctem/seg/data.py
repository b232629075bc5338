"""Reading a segmentation dataset in the build-splits layout, and torch datasets over it.

Layout (see ``ctem build-splits``)::

    DATASET/classes.json  splits.json  stats.json
    DATASET/img_dir/{train,val,test}/<stem>.png      RGB
    DATASET/ann_dir/{train,val,test}/<stem>.png      label used for training/evaluation (255 = ignore)
    DATASET/ann_full_dir/train/<stem>.png            optional full label of a train sample
    DATASET/ann_partial_dir/train/<stem>.png         optional partial mask of a train sample

Training samples are resized to the training size (image area/bilinear, label nearest) and augmented
(:mod:`ctem.seg.augment`); evaluation samples resize only the image and keep the label at its own
resolution (the logits are resized to it, labels never are). Each item's randomness is drawn from
``(seed, epoch, index)``, so runs are reproducible whatever the number of loader workers, and whether the
split is read from disk or held in memory (:mod:`ctem.seg.memory_split`).
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler, default_collate, get_worker_info

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.inputs import image_size
from ctem.io.labels import read_label, read_rgb
from ctem.io.schema import read_json, schema_names
from ctem.seg.augment import (
    MEAN_RGB,
    AugmentConfig,
    Placed,
    finish_batch,
    finish_pair,
    normalize,
    place_pair,
    resize_image,
)
from ctem.splits.validate import validate_dataset


@dataclass(frozen=True)
class Sample:
    """One sample of ``splits.json``; paths are absolute."""

    stem: str
    trial: str
    frame: int
    split: str
    kind: str
    image: Path
    annotation: Path
    full_annotation: Path | None = None
    partial_annotation: Path | None = None


@dataclass
class SegDataset:
    """A dataset folder: class map, samples and the training split's class proportions."""

    root: Path
    classes: ClassMap
    samples: list[Sample]
    proportions: np.ndarray | None  #: (K,) train class proportions p_k from stats.json, or None
    splits_meta: dict[str, Any] = field(default_factory=dict)

    def split(self, name: str) -> list[Sample]:
        return [s for s in self.samples if s.split == name]


def _read_meta(path: Path, schema: str) -> Any:
    """Read a dataset JSON, validated against its schema when ctem ships that schema."""
    if schema in schema_names():
        return read_json(path, schema)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise CtemError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None


def check_dataset(root: Path | str) -> None:
    """Raise CtemError if the dataset at ``root`` fails validation (``ctem validate``'s checks)."""
    root = Path(root)
    if not root.is_dir():
        raise CtemError(f"{root}: dataset folder not found")
    problems = list(validate_dataset(root))
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise CtemError(f"{root}: dataset fails validation: {'; '.join(problems[:3])}{more}")


def open_dataset(root: Path | str, validate: bool = True) -> SegDataset:
    """Read ``classes.json``, ``splits.json`` and ``stats.json`` of a dataset (validating it first)."""
    root = Path(root)
    if validate:
        check_dataset(root)
    classes = ClassMap.load(root / "classes.json")
    if sorted(classes.ids) != list(range(classes.num_classes)):
        raise CtemError(f"{root / 'classes.json'}: training needs class ids 0..K-1, got {classes.ids}")
    meta = _read_meta(root / "splits.json", "splits")
    samples = []
    for i, s in enumerate(meta["samples"]):
        try:
            samples.append(
                Sample(
                    stem=s["stem"],
                    trial=str(s.get("trial", "")),
                    frame=int(s.get("frame", -1)),
                    split=s["split"],
                    kind=s.get("kind", "full"),
                    image=root / s["image"],
                    annotation=root / s["annotation"],
                    full_annotation=root / s["full_annotation"] if s.get("full_annotation") else None,
                    partial_annotation=root / s["partial_annotation"] if s.get("partial_annotation") else None,
                )
            )
        except KeyError as e:
            raise CtemError(f"{root / 'splits.json'}: samples/{i}: field {e.args[0]} missing") from None
    proportions = None
    stats_path = root / "stats.json"
    if stats_path.is_file():
        stats = _read_meta(stats_path, "stats")
        props = stats.get("splits", {}).get("train", {}).get("class_proportions")
        if props is not None:
            proportions = np.asarray(props, np.float64)
            if proportions.shape != (classes.num_classes,):
                raise CtemError(
                    f"{stats_path}: field splits/train/class_proportions has {proportions.size} entries for "
                    f"{classes.num_classes} classes"
                )
    return SegDataset(root, classes, samples, proportions, {k: v for k, v in meta.items() if k != "samples"})


def native_size(image: Path) -> tuple[int, int]:
    """(H, W) of an image file, from its header (a regular file, at most :data:`ctem.io.inputs.MAX_PIXELS`)."""
    return image_size(image, "image")


def class_proportions(labels: list[Path], classes: ClassMap) -> np.ndarray:
    """(K,) proportions of each class among the labelled pixels of ``labels`` (all zeros if none labelled)."""
    counts = np.zeros(classes.num_classes, np.int64)
    for path in labels:
        lab = read_label(path, classes=classes)
        counts += np.bincount(lab[lab != classes.ignore_index].ravel(), minlength=classes.num_classes)[
            : classes.num_classes
        ]
    total = counts.sum()
    return counts / total if total else counts.astype(np.float64)


def _item_rng(seed: int, epoch: int, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch, index])


class TrainSet(Dataset):
    """Training pairs ``(image path, label path)`` at ``size = (h, w)`` (cropped to ``augment.crop`` where set),
    augmented unless ``augment`` is None,
    read from ``memory`` (a :class:`ctem.seg.memory_split.MemorySplit` of the same items) when given, else from
    disk. Items are keyed by ``index`` (at the epoch of :meth:`set_epoch`) or by ``(epoch, index)``
    (:class:`EpochSampler`, which lets loader workers live across epochs).

    One item (``dataset[key]``) is ``{"image": (h, w, 3) uint8, "label": (h, w) uint8, "rows", "cols", "flip",
    "brightness", "index"}``: the geometry done (:func:`ctem.seg.augment.place_pair`), the arithmetic left to
    :func:`to_network`. A batch (``dataset.__getitems__(keys)``, what the DataLoader asks for; collate it with
    :func:`collate_train`) is built in place, its pairs in threads (cv2 and numpy release the GIL) when in the
    training process; with ``finish_here`` its arithmetic is done too (``"image"`` (B, 3, h, w) float32, by
    table look-up, :func:`ctem.seg.augment.finish_pair`): for training on CPU. Without it the batch stays
    uint8 and :func:`to_network` finishes it on the device (a quarter of the bytes to move to a GPU)."""

    def __init__(
        self,
        items: list[tuple[Path, Path]],
        size: tuple[int, int],
        classes: ClassMap,
        augment: AugmentConfig | None = AugmentConfig(),
        seed: int = 0,
        memory: Any = None,
        finish_here: bool = False,
    ) -> None:
        self.items = list(items)
        self.size = (int(size[0]), int(size[1]))
        #: (h, w) of a pair out: ``augment.crop`` where set, else the training size
        self.out_size = augment.out_size(self.size) if augment is not None else self.size
        self.classes = classes
        self.augment = augment
        self.seed = int(seed)
        self.epoch = 0
        if memory is not None and len(memory) != len(self.items):
            raise ValueError(f"the memory split holds {len(memory)} items, not {len(self.items)}")
        self.memory = memory
        self.finish_here = bool(finish_here)
        self.fill = augment.fill if augment is not None else MEAN_RGB
        self._pool: ThreadPoolExecutor | None = None

    def __getstate__(self) -> dict[str, Any]:  # a loader worker gets no thread pool
        return {**self.__dict__, "_pool": None}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def pair(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Item ``index`` as read: (H, W, 3) uint8 image and (H, W) uint8 label (from memory: possibly resized
        to the training size already, when not augmenting)."""
        if self.memory is not None:
            return self.memory.pair(index)
        img_path, lab_path = self.items[index]
        image = read_rgb(img_path)
        return image, read_label(lab_path, image.shape[:2], self.classes)

    def _key(self, key: int | tuple[int, int]) -> tuple[int, int]:
        return (int(key[0]), int(key[1])) if isinstance(key, tuple) else (self.epoch, int(key))

    def _place(self, key: int | tuple[int, int], out: tuple[np.ndarray, np.ndarray] | None = None) -> Placed:
        epoch, index = self._key(key)
        image, label = self.pair(index)
        rng = _item_rng(self.seed, epoch, index) if self.augment is not None else None
        return place_pair(image, label, self.size, self.augment, rng, out)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        p = self._place(key)
        return {
            "image": torch.from_numpy(p.image),
            "label": torch.from_numpy(p.label),
            "rows": p.rows,
            "cols": p.cols,
            "flip": p.flip,
            "brightness": torch.tensor(p.brightness, dtype=torch.float32),
            "index": self._key(key)[1],
        }

    def __getitems__(self, keys: list) -> dict[str, Any]:
        h, w = self.out_size
        n = len(keys)
        images = np.empty((n, h, w, 3), np.uint8)
        labels = np.empty((n, h, w), np.uint8)
        finished = np.empty((n, 3, h, w), np.float32) if self.finish_here else None

        def one(i: int) -> Placed:
            p = self._place(keys[i], (images[i], labels[i]))
            if finished is not None:
                finish_pair(p, finished[i], self.fill)
            return p

        threads = torch.get_num_threads() if get_worker_info() is None else 1
        if threads > 1 and n > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(threads)
            cv2_threads = cv2.getNumThreads()
            cv2.setNumThreads(1)  # a pair a thread: cv2's own threads on top only compete (1.6 vs 1.2 ms a resize)
            try:
                placed = list(self._pool.map(one, range(n)))
            finally:
                cv2.setNumThreads(cv2_threads)
        else:
            placed = [one(i) for i in range(n)]
        return {
            "image": torch.from_numpy(finished if finished is not None else images),
            "label": torch.from_numpy(labels),
            "rows": torch.tensor([p.rows for p in placed], dtype=torch.int64),
            "cols": torch.tensor([p.cols for p in placed], dtype=torch.int64),
            "flip": torch.tensor([p.flip for p in placed], dtype=torch.bool),
            "brightness": torch.tensor([p.brightness for p in placed], dtype=torch.float32),
            "index": torch.tensor([self._key(k)[1] for k in keys], dtype=torch.int64),
        }


def collate_train(batch: Any) -> dict[str, Any]:
    """The DataLoader's collate of :class:`TrainSet`: its batches come built (``__getitems__``), lists of
    items are stacked."""
    return batch if isinstance(batch, dict) else default_collate(batch)


def to_network(batch: dict[str, Any], device: torch.device | str = "cpu", fill: tuple[float, float, float] = MEAN_RGB,
               non_blocking: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """A batch of :class:`TrainSet` -> ((B, 3, h, w) float32 normalised images, (B, h, w) int64 labels) on
    ``device``: a finished batch is moved; a uint8 one is moved and finished there
    (:func:`ctem.seg.augment.finish_batch`)."""
    images = batch["image"].to(device, non_blocking=non_blocking)
    labels = batch["label"].to(device, non_blocking=non_blocking).long()
    if images.dtype == torch.float32:
        return images, labels
    x = finish_batch(images, batch["rows"], batch["cols"], batch["flip"], batch["brightness"], fill)
    return x, labels


class EpochSampler(Sampler):
    """Yields ``(epoch, index)`` keys of the order ``make_order(epoch)`` gives (an iterable of indices) at the
    epoch of :meth:`set_epoch`: the items then carry their epoch to loader workers that outlive it."""

    def __init__(self, length: int, make_order: Any) -> None:
        self.length = int(length)
        self.make_order = make_order
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self):
        epoch = self.epoch
        return ((epoch, int(i)) for i in self.make_order(epoch))

    def __len__(self) -> int:
        return self.length


class EvalSet(Dataset):
    """Evaluation pairs -> ``{"image": (3, h, w) float32 at ``size``, "label": (H, W) int64 at its own size,
    "index": int}``; batch them with :func:`collate_eval`."""

    def __init__(self, items: list[tuple[Path, Path]], size: tuple[int, int], classes: ClassMap) -> None:
        self.items = list(items)
        self.size = (int(size[0]), int(size[1]))
        self.classes = classes

    def __len__(self) -> int:
        return len(self.items)

    def image(self, index: int) -> np.ndarray:
        """The original (H, W, 3) uint8 image of item ``index``."""
        return read_rgb(self.items[index][0])

    def label(self, index: int) -> np.ndarray:
        """The original (H, W) uint8 label of item ``index``."""
        return read_label(self.items[index][1], classes=self.classes)

    def __getitem__(self, index: int) -> dict[str, Any]:
        img_path, lab_path = self.items[index]
        image = read_rgb(img_path)
        label = read_label(lab_path, image.shape[:2], self.classes)
        return {
            "image": torch.from_numpy(normalize(resize_image(image, *self.size))),
            "label": torch.from_numpy(label.astype(np.int64)),
            "index": index,
        }


def collate_eval(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack images; keep labels (which may differ in size) as a list."""
    return {
        "image": torch.stack([b["image"] for b in batch]),
        "label": [b["label"] for b in batch],
        "index": torch.tensor([b["index"] for b in batch]),
    }


def loader_options(workers: int, persistent: bool = False) -> dict[str, Any]:
    """DataLoader keyword arguments for ``workers`` loader processes (``persistent``: kept from one pass over
    the loader to the next, for a loader made once per run).

    Workers are spawned, not forked: a child forked after torch's OpenMP pool has run can hang in its first
    OpenMP call (seen here in ``torch.set_num_threads`` of the worker set-up).
    """
    if workers <= 0:
        return {"num_workers": 0}
    return {"num_workers": workers, "worker_init_fn": worker_init, "multiprocessing_context": "spawn",
            "persistent_workers": persistent}


def worker_init(_worker_id: int) -> None:
    """Loader worker set-up: one thread each, so workers do not compete with the network's threads."""
    import cv2

    torch.set_num_threads(1)
    cv2.setNumThreads(1)


def training_items(samples: list[Sample]) -> list[tuple[Path, Path]]:
    """(image, annotation) pairs of samples: the label training and evaluation use."""
    return [(s.image, s.annotation) for s in samples]
