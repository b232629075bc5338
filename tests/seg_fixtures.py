"""A tiny segmentation dataset in the build-splits layout, for the segmentation tests.

Each image is a mosaic of class regions (a random Voronoi partition); a region is the class colour of the
CTEM default map plus a class-specific texture and noise, so a network can learn it from a few samples.
Train samples have a full label and a partial mask (random discs of the full label, 255 elsewhere); the
first ``n_partial`` of them train on the partial mask (``kind = "partial"``).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from ctem.io.classes import default_ctem
from ctem.io.labels import write_label, write_rgb
from ctem.seg.models import build
from ctem.seg.profile import complexity_gmac


def _label_map(rng: np.random.Generator, h: int, w: int, k: int) -> np.ndarray:
    n_seeds = int(rng.integers(3, 7))
    ys, xs = rng.uniform(0, h, n_seeds), rng.uniform(0, w, n_seeds)
    cls = rng.integers(0, k, n_seeds)
    yy, xx = np.mgrid[0:h, 0:w]
    d = (yy[None] - ys[:, None, None]) ** 2 + (xx[None] - xs[:, None, None]) ** 2
    return cls[np.argmin(d, axis=0)].astype(np.uint8)


def _image(rng: np.random.Generator, label: np.ndarray, colors: np.ndarray) -> np.ndarray:
    h, w = label.shape
    yy, xx = np.mgrid[0:h, 0:w]
    img = colors[label].astype(np.float64)
    stripes = np.sin((xx + 2 * label * yy) * (0.5 + 0.3 * label))  # class-dependent texture
    img += 18.0 * stripes[..., None]
    img += rng.normal(0, 12.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _partial(rng: np.random.Generator, label: np.ndarray) -> np.ndarray:
    h, w = label.shape
    keep = np.zeros_like(label, bool)
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(4):
        cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(3, max(4, min(h, w) / 3))
        keep |= (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
    out = np.full_like(label, 255)
    out[keep] = label[keep]
    return out


def make_tiny_dataset(
    root: Path,
    n_train: int = 8,
    n_val: int = 2,
    n_test: int = 3,
    size: tuple[int, int] = (32, 48),
    n_partial: int = 0,
    seed: int = 0,
) -> Path:
    """Write a dataset to ``root`` (created) and return ``root``."""
    rng = np.random.default_rng(seed)
    classes = default_ctem()
    k = classes.num_classes
    colors = classes.colors()[:k]
    root.mkdir(parents=True, exist_ok=True)
    classes.save(root / "classes.json")
    samples = []
    counts = {s: np.zeros(k, np.int64) for s in ("train", "val", "test")}
    images = {s: 0 for s in counts}
    frame = 0
    for split, n in (("train", n_train), ("val", n_val), ("test", n_test)):
        trial = f"{split}01"
        for _ in range(n):
            stem = f"{trial}_{frame:06d}"
            label = _label_map(rng, *size, k)
            image = _image(rng, label, colors)
            write_rgb(root / "img_dir" / split / f"{stem}.png", image)
            full_rel = part_rel = None
            kind = "full"
            ann = label
            if split == "train":
                partial = _partial(rng, label)
                full_rel = f"ann_full_dir/train/{stem}.png"
                part_rel = f"ann_partial_dir/train/{stem}.png"
                write_label(root / full_rel, label)
                write_label(root / part_rel, partial)
                if images["train"] < n_partial:
                    kind, ann = "partial", partial
            write_label(root / "ann_dir" / split / f"{stem}.png", ann)
            lab = ann[ann != 255]
            counts[split] += np.bincount(lab.ravel(), minlength=k)
            images[split] += 1
            samples.append(
                {
                    "stem": stem,
                    "trial": trial,
                    "frame": frame,
                    "split": split,
                    "kind": kind,
                    "image": f"img_dir/{split}/{stem}.png",
                    "annotation": f"ann_dir/{split}/{stem}.png",
                    "full_annotation": full_rel,
                    "partial_annotation": part_rel,
                    "source_image": f"trials/{trial}/recording.h5#{frame}",
                    "source_label": f"trials/{trial}/labels/{frame:06d}.png",
                }
            )
            frame += 1
    splits = {"version": 1, "collection": "tiny", "parameters": {"seed": seed}, "samples": samples}
    (root / "splits.json").write_text(json.dumps(splits, indent=2))
    stats = {"version": 1, "classes": classes.names, "splits": {}}
    for split, c in counts.items():
        total = int(c.sum())
        stats["splits"][split] = {
            "images": images[split],
            "labelled_pixels": total,
            "class_pixels": c.tolist(),
            "class_proportions": (c / total).tolist() if total else [0.0] * k,
        }
    (root / "stats.json").write_text(json.dumps(stats, indent=2))
    return root


@functools.cache
def peer_model(name: str, num_classes: int) -> nn.Module:
    """Registered model ``name`` built once per test run (seed 0, eval mode): the peer-model tests share it."""
    torch.manual_seed(0)
    return build(name, num_classes).eval()


@functools.cache
def peer_gmac(name: str, num_classes: int, height: int, width: int = 960) -> float:
    """ptflops GMac of :func:`peer_model` at ``height`` x ``width``, measured once."""
    return complexity_gmac(peer_model(name, num_classes), height, width)

