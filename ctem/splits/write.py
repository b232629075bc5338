"""Writing a planned dataset: the samples of the mmsegmentation folder pair, ``stats.json``'s per-split counts,
the class-proportion chart and the HDF5 packs (the layout is in :mod:`ctem.splits`). Every function writes
under a folder that :func:`ctem.splits.build.build_splits` renames into place when all is written."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import make_progress
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb, write_label, write_rgb
from ctem.io.layout import IMAGE_FOLDER, frame_name
from ctem.splits.assign import SPLITS
from ctem.splits.pack import write_pack
from ctem.splits.plan import TrialPlan, class_counts, trial_colors

CHART = "class_proportions.png"


def write_samples(root: Path, plans: Sequence[TrialPlan], classes: ClassMap
                  ) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Write every final frame of ``plans`` under ``root``; return the ``splits.json`` samples and the (K,)
    class pixels of each split's annotations."""
    counts = {s: np.zeros(classes.num_classes, np.int64) for s in SPLITS}
    samples: list[dict[str, Any]] = []
    with make_progress() as progress:
        task = progress.add_task("write dataset", total=sum(len(p.final) for p in plans))
        for p in plans:
            with trial_colors(p.trial) as src:
                for f in p.final:
                    samples.append(write_sample(root, p, f, src.color(f), classes, counts))
                    progress.advance(task)
    return samples, counts


def write_sample(root: Path, p: TrialPlan, f: int, color: np.ndarray, classes: ClassMap,
                 counts: dict[str, np.ndarray]) -> dict[str, Any]:
    """Write frame ``f`` of plan ``p`` with its (H, W, 3) ``color``, add its class pixels to ``counts``; return
    its splits.json sample."""
    tid, split = p.trial.id, p.split
    stem = f"{tid}_{frame_name(f)}"
    image_rel = f"img_dir/{split}/{stem}.png"
    ann_rel = f"ann_dir/{split}/{stem}.png"
    shape = p.shapes[f]
    write_rgb(root / image_rel, color)
    src = p.trial.frame_path(p.ann_folder, f)
    ann = read_label(src, shape, classes)
    write_label(root / ann_rel, ann)
    counts[split] += class_counts(ann, classes)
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


def dataset_stats(classes: ClassMap, plans: Sequence[TrialPlan], counts: dict[str, np.ndarray]) -> dict[str, Any]:
    """The content of ``stats.json``: per split its images, labelled pixels, class pixels and proportions and
    its trials."""
    splits = {}
    for s in SPLITS:
        total = int(counts[s].sum())
        splits[s] = {"images": sum(len(p.final) for p in plans if p.split == s), "labelled_pixels": total,
                     "class_pixels": [int(c) for c in counts[s]],
                     "class_proportions": (counts[s] / total).tolist() if total else [0.0] * len(counts[s]),
                     "trials": [p.trial.id for p in plans if p.split == s]}
    return {"version": 1, "classes": classes.names, "splits": splits}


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


def write_packs(root: Path, splits: Sequence[str], samples: Sequence[dict[str, Any]], classes: ClassMap) -> None:
    """``root/pack/<split>.h5`` for each of ``splits``, from the PNG files already written under ``root``."""
    for s in splits:
        rows = [x for x in samples if x["split"] == s]
        write_pack(root / "pack" / f"{s}.h5", s, [x["stem"] for x in rows],
                   ((read_rgb(root / x["image"]), read_label(root / x["annotation"])) for x in rows),
                   classes.names, classes.ignore_index)


__all__ = ["CHART", "dataset_stats", "plot_class_proportions", "write_packs", "write_sample", "write_samples"]
