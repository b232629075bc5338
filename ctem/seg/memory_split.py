"""A training split decoded once and kept in memory as uint8, so that epochs read no file.

:func:`split_bytes` says from the image headers alone what the decoded split would take (3 bytes a pixel for
the RGB image, 1 for the label); :func:`plan_memory` compares it with the budget (``TrainConfig.memory_budget``,
MiB) and, when loader worker processes will share it, with the free shared memory (``/dev/shm``): the split is
held in memory when it fits both, and read from disk every epoch otherwise; :func:`plan_data` makes that choice
for a training configuration, with its loader workers. :meth:`MemorySplit.load` decodes
each distinct (image, label) pair once, in threads (PNG decoding releases the GIL), checking every label as
reading it from disk would.

The pairs live in two flat uint8 torch tensors (all images, all labels) with their offsets and shapes: a
loader worker that receives the split (spawned, so pickled) gets the tensors through torch's shared memory
instead of a copy, two handles in all whatever the number of pairs. Pairs are kept at their own size when the
training augments them (the random scale resizes from the original, exactly as from disk), or resized to the
training size once when it does not (the same resize that each epoch would repeat), so that both ways give
the same bytes.
"""

from __future__ import annotations

import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ctem.compute import available_cpus
from ctem.console import track
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.seg.augment import resize_image, resize_label
from ctem.seg.config import TrainConfig
from ctem.seg.data import native_size

MIB = 1 << 20
SHM = Path("/dev/shm")


def _distinct(items: list[tuple[Path, Path]]) -> tuple[list[tuple[Path, Path]], list[int]]:
    """The distinct pairs of ``items`` (first-seen order) and, for each item, its pair's position."""
    where: dict[tuple[str, str], int] = {}
    order: list[int] = []
    pairs: list[tuple[Path, Path]] = []
    for img, lab in items:
        key = (str(img), str(lab))
        if key not in where:
            where[key] = len(pairs)
            pairs.append((Path(img), Path(lab)))
        order.append(where[key])
    return pairs, order


def split_bytes(items: list[tuple[Path, Path]], size: tuple[int, int] | None = None) -> int:
    """Bytes of the decoded distinct pairs of ``items``: at their own size, or at ``size`` (H, W) when given."""
    pairs, _ = _distinct(items)
    if size is not None:
        return len(pairs) * int(size[0]) * int(size[1]) * 4
    total = 0
    for img, _lab in pairs:
        h, w = native_size(img)
        total += h * w * 4
    return total


def shared_memory_free() -> int | None:
    """Free bytes of ``/dev/shm`` (where torch shares tensors with loader workers), None where there is none."""
    try:
        return shutil.disk_usage(SHM).free
    except OSError:
        return None


@dataclass(frozen=True)
class MemoryPlan:
    """Whether a train split is held in memory, and why."""

    in_memory: bool
    bytes: int  #: decoded size of the split (at its own size, or the training size without augmentation)
    budget_bytes: int
    reason: str  #: one line: why it is (not) held


def plan_memory(items: list[tuple[Path, Path]], size: tuple[int, int], augment: bool, budget_mib: float,
                workers: int) -> MemoryPlan:
    """Decide whether the train split of ``items`` is held in memory under ``budget_mib`` MiB (see the module)."""
    budget = int(budget_mib * MIB)
    if budget <= 0:
        return MemoryPlan(False, 0, 0, "memory_budget is 0: read from disk every epoch")
    need = split_bytes(items, None if augment else size)
    if need > budget:
        return MemoryPlan(False, need, budget, f"the decoded split ({need / MIB:.0f} MiB) exceeds memory_budget "
                                               f"({budget_mib:g} MiB): read from disk every epoch")
    if workers > 0:
        free = shared_memory_free()
        if free is not None and need > free // 2:
            return MemoryPlan(False, need, budget, f"the decoded split ({need / MIB:.0f} MiB) exceeds half the free "
                                                   f"shared memory of {SHM} ({free / MIB:.0f} MiB) that {workers} "
                                                   "loader worker(s) would share it through: read from disk")
    return MemoryPlan(True, need, budget, f"decoded once into memory ({need / MIB:.1f} MiB)")


class MemorySplit:
    """Decoded (image, label) pairs of a train split; ``pair(i)`` -> ((H, W, 3) uint8, (H, W) uint8) views of
    item ``i`` (read only: augmentation copies)."""

    def __init__(self, images: torch.Tensor, labels: torch.Tensor, offsets: np.ndarray, shapes: np.ndarray,
                 order: list[int], resized: tuple[int, int] | None) -> None:
        self.images = images  #: (sum 3 H W,) uint8, every distinct pair's image, row-major
        self.labels = labels  #: (sum H W,) uint8
        self.offsets = offsets  #: (P,) int64 pixel offset of each distinct pair
        self.shapes = shapes  #: (P, 2) int64 (H, W) of each distinct pair
        self.order = list(order)  #: item -> distinct pair
        self.resized = resized  #: the size pairs were resized to at load, None: their own

    @classmethod
    def load(cls, items: list[tuple[Path, Path]], classes: ClassMap, resize_to: tuple[int, int] | None = None,
             threads: int | None = None, progress: bool = False) -> MemorySplit:
        """Decode the distinct pairs of ``items`` (at ``resize_to`` (H, W) when given, else at their own size),
        in ``threads`` threads (default: one a core), with a progress bar when ``progress``."""
        pairs, order = _distinct(items)

        def decode(pair: tuple[Path, Path]) -> tuple[np.ndarray, np.ndarray]:
            image = read_rgb(pair[0])
            label = read_label(pair[1], image.shape[:2], classes)
            if resize_to is not None:
                image, label = resize_image(image, *resize_to), resize_label(label, *resize_to)
            return np.ascontiguousarray(image), np.ascontiguousarray(label)

        workers = max(1, min(threads or available_cpus(), len(pairs)))
        with ThreadPoolExecutor(workers) as pool:
            done = pool.map(decode, pairs)
            decoded = list(track(done, "decoding the train split", total=len(pairs)) if progress else done)
        shapes = np.array([lab.shape for _, lab in decoded], np.int64).reshape(-1, 2)
        pixels = shapes[:, 0] * shapes[:, 1]
        offsets = np.concatenate([[0], np.cumsum(pixels)[:-1]]).astype(np.int64)
        images = torch.empty(int(pixels.sum()) * 3, dtype=torch.uint8)
        labels = torch.empty(int(pixels.sum()), dtype=torch.uint8)
        img_np, lab_np = images.numpy(), labels.numpy()
        for (image, label), off, n in zip(decoded, offsets, pixels, strict=True):
            img_np[3 * off : 3 * (off + n)] = image.reshape(-1)
            lab_np[off : off + n] = label.reshape(-1)
        return cls(images, labels, offsets, shapes, order, tuple(resize_to) if resize_to else None)

    def __len__(self) -> int:
        return len(self.order)

    @property
    def nbytes(self) -> int:
        return self.images.numel() + self.labels.numel()

    def pair(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        p = self.order[index]
        off, (h, w) = int(self.offsets[p]), (int(self.shapes[p, 0]), int(self.shapes[p, 1]))
        image = self.images.numpy()[3 * off : 3 * (off + h * w)].reshape(h, w, 3)
        label = self.labels.numpy()[off : off + h * w].reshape(h, w)
        return image, label




def plan_data(config: TrainConfig, items: list[tuple[Path, Path]], device: torch.device) -> tuple[MemoryPlan, int]:
    """Whether the train split is held in memory, and the loader workers (``config.workers``, or the default:
    0 on CPU with the split in memory, 2 reading from disk, min(4, cores - 1) on CUDA)."""
    assert config.size is not None
    if config.workers is not None:
        workers = config.workers
        plan = plan_memory(items, config.size, config.augment, config.memory_budget, workers)
    elif device.type == "cuda":
        workers = max(0, min(4, available_cpus() - 1))
        plan = plan_memory(items, config.size, config.augment, config.memory_budget, workers)
    else:
        plan = plan_memory(items, config.size, config.augment, config.memory_budget, 0)
        workers = 0 if plan.in_memory else 2
    return plan, workers


__all__ = ["MIB", "MemoryPlan", "MemorySplit", "plan_data", "plan_memory", "shared_memory_free", "split_bytes"]
