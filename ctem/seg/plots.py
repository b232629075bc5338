"""Pictures of segmentation results (matplotlib, Agg backend), written atomically as PNG.

* :func:`plot_confusion`: the row-normalised confusion matrix (recall on the diagonal), like the paper's Fig. 8;
* :func:`plot_predictions`: raw image, ground truth and prediction side by side, like Fig. 9;
* :func:`plot_ratio_curve`: test mIoU against the share of fully labelled training images, like Fig. 11.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ctem.io.atomic import atomic_file
from ctem.io.classes import ClassMap


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    plt = _pyplot()
    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def plot_confusion(cm: np.ndarray, class_names: Sequence[str], path: Path | str, title: str = "") -> None:
    """(K, K) counts (rows truth, columns prediction) -> a picture of the row-normalised matrix in percent."""
    plt = _pyplot()
    cm = np.asarray(cm, np.float64)
    rows = cm.sum(1, keepdims=True)
    norm = np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0) * 100.0
    k = len(class_names)
    fig, ax = plt.subplots(figsize=(1.1 * k + 2.2, 1.0 * k + 1.6))
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=100)
    for i in range(k):
        for j in range(k):
            if rows[i, 0] > 0:
                ax.text(j, i, f"{norm[i, j]:.1f}", ha="center", va="center", fontsize=8,
                        color="white" if norm[i, j] > 55 else "black")
    ax.set_xticks(range(k), class_names, rotation=35, ha="right")
    ax.set_yticks(range(k), [n if rows[i, 0] > 0 else f"{n} (absent)" for i, n in enumerate(class_names)])
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(title or "confusion matrix (% of each true class)")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="%")
    _save(fig, Path(path))


def plot_predictions(
    images: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    preds: Sequence[np.ndarray],
    classes: ClassMap,
    path: Path | str,
    title: str = "",
) -> None:
    """Rows of (raw image (H, W, 3) uint8, ground truth (H, W) uint8, prediction (H, W) uint8); ignored
    ground-truth pixels are shown grey."""
    plt = _pyplot()
    n = len(images)
    if n == 0:
        return
    h, w = labels[0].shape
    fig, axes = plt.subplots(n, 3, figsize=(9.0, 9.0 * h / w / 3 * n + 1.2), squeeze=False)
    pal = classes.colors().copy()
    pal[classes.ignore_index] = (128, 128, 128)
    for r, (img, lab, pred) in enumerate(zip(images, labels, preds, strict=True)):
        panels = ((img, "(a) image"), (pal[lab], "(b) ground truth"), (pal[pred], "(c) prediction"))
        for c, (pic, name) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(pic, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(name)
    from matplotlib.patches import Patch

    handles = [Patch(color=np.asarray(c.color) / 255.0, label=c.name) for c in classes.classes]
    handles.append(Patch(color=(0.5, 0.5, 0.5), label="ignored"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 7), frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97 if title else 1))
    _save(fig, Path(path))


def plot_ratio_curve(
    curves: dict[str, tuple[Sequence[float], Sequence[float]]], path: Path | str, title: str = ""
) -> None:
    """``{model: (full-label shares in %, test mIoU in %)}`` -> one line per model."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, (ratios, mious) in curves.items():
        ax.plot(ratios, mious, marker="o", label=name)
        for x, y in zip(ratios, mious, strict=True):
            ax.annotate(f"{y:.1f}", (x, y), textcoords="offset points", xytext=(0, 6), ha="center", fontsize=8)
    ax.set_xlabel("fully labelled training images (%)")
    ax.set_ylabel("test mIoU (%)")
    ax.set_xlim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "full vs partial annotation")
    _save(fig, Path(path))
