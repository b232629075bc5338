"""Pictures of segmentation results (matplotlib, Agg backend), written atomically as PNG.

* :func:`plot_confusion`: the row-normalised confusion matrix (recall on the diagonal), like the paper's Fig. 8;
* :func:`plot_predictions`: raw image, ground truth and prediction side by side, like Fig. 9;
* :func:`plot_ratio_curve`: test mIoU against the share of fully labelled training images, like Fig. 11 (with
  an optional dashed reference, e.g. the paper's curve as its text describes it);
* :func:`plot_learning_curve`: training loss and validation mIoU per epoch of one run (with an optional fitted
  extrapolation and a goal line);
* :func:`plot_val_curves`: validation mIoU per epoch of several runs on one axis.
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
    curves: dict[str, tuple[Sequence[float], Sequence[float]]],
    path: Path | str,
    title: str = "",
    reference: dict[str, tuple[Sequence[float], Sequence[float]]] | None = None,
    bands: dict[str, tuple[Sequence[float], Sequence[float]]] | None = None,
) -> None:
    """``{model: (full-label shares in %, test mIoU in %)}`` -> one line per model; ``reference`` (same form):
    dashed grey lines without value labels; ``bands`` (``{model: (lowest, highest mIoU in %)}`` at the model's
    shares): the spread between seeds, shaded around the model's line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, (ratios, mious) in (reference or {}).items():
        ax.plot(ratios, mious, linestyle="--", marker="s", markersize=4, color="0.55", label=name)
    for name, (ratios, mious) in curves.items():
        line = ax.plot(ratios, mious, marker="o", label=name)[0]
        if bands and name in bands:
            lo, hi = bands[name]
            ax.fill_between(ratios, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0,
                            label=f"{name}: min-max over seeds")
        for x, y in zip(ratios, mious, strict=True):
            ax.annotate(f"{y:.1f}", (x, y), textcoords="offset points", xytext=(0, 6), ha="center", fontsize=8)
    ax.set_xlabel("fully labelled training images (%)")
    ax.set_ylabel("test mIoU (%)")
    ax.set_xlim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), fontsize=8)  # below the axes: clear of the data
    ax.set_title(title or "full vs partial annotation")
    _save(fig, Path(path))


def plot_learning_curve(
    history: Sequence[dict],
    path: Path | str,
    title: str = "",
    extrapolation: tuple[Sequence[float], Sequence[float], str] | None = None,
    goal: tuple[float, str] | None = None,
) -> None:
    """Loss (left axis) and validation mIoU in % (right axis) per epoch, from a training history (the records of
    ``train.json``: ``epoch``, ``loss``, ``val_miou`` as a fraction or None). ``extrapolation``: (epochs, mIoU
    in %, label) drawn dashed; ``goal``: (mIoU in %, label) drawn as a dotted horizontal line."""
    plt = _pyplot()
    epochs = [int(h["epoch"]) for h in history]
    loss = [float(h["loss"]) for h in history]
    val = [(int(h["epoch"]), 100.0 * float(h["val_miou"])) for h in history if h.get("val_miou") is not None]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(epochs, loss, marker="o", markersize=3, color="tab:red", label="training loss")
    ax.set_xlabel("epoch")
    ax.set_ylabel("training loss (weighted cross-entropy)", color="tab:red")
    ax.tick_params(axis="y", labelcolor="tab:red")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    handles = ax.get_lines()[:1]
    if val:
        (line,) = ax2.plot([e for e, _ in val], [v for _, v in val], marker="o", markersize=3, color="tab:blue",
                           label="validation mIoU")
        handles.append(line)
    if extrapolation is not None:
        xs, ys, label = extrapolation
        (line,) = ax2.plot(xs, ys, linestyle="--", color="tab:blue", alpha=0.6, label=label)
        handles.append(line)
    if goal is not None:
        handles.append(ax2.axhline(goal[0], linestyle=":", color="0.3", label=goal[1]))
    ax2.set_ylabel("validation mIoU (%)", color="tab:blue")
    ax2.tick_params(axis="y", labelcolor="tab:blue")
    ax2.set_ylim(0, 100)
    ax.set_xlim(0.5, max(epochs + [int(x) for x in (extrapolation[0] if extrapolation else [])] + [1]) + 0.5)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(handles=handles, labels=[h.get_label() for h in handles], loc="center right", fontsize=8)
    ax.set_title(title or "learning curve")
    _save(fig, Path(path))


def plot_row_bars(rows: Sequence[tuple[str, float, float, float]], path: Path | str, title: str = "") -> None:
    """``[(row, mean, lowest, highest test mIoU in %)]`` -> one bar per row at its mean, with a min-max whisker
    where the row has several runs (seeds)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 0.45 * len(rows) + 1.2))
    names = [r[0] for r in rows][::-1]
    means = np.array([r[1] for r in rows][::-1])
    lo, hi = np.array([r[2] for r in rows][::-1]), np.array([r[3] for r in rows][::-1])
    ax.barh(names, means, color="tab:blue", alpha=0.7)
    ax.errorbar(means, names, xerr=[means - lo, hi - means], fmt="none", ecolor="black", capsize=3)
    for y, (m, h) in enumerate(zip(means, hi, strict=True)):
        ax.annotate(f"{m:.1f}", (h, y), textcoords="offset points", xytext=(4, -3), fontsize=8)
    ax.set_xlabel("test mIoU (%): mean, whisker min-max over seeds")
    ax.set_xlim(0, 105)
    ax.grid(alpha=0.3, axis="x")
    ax.set_title(title)
    _save(fig, Path(path))


def plot_val_curves(curves: dict[str, tuple[Sequence[float], Sequence[float]]], path: Path | str,
                    title: str = "") -> None:
    """``{run: (epochs, validation mIoU in %)}`` -> one line per run."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, (epochs, mious) in curves.items():
        ax.plot(epochs, mious, marker="o", markersize=3, label=name)
    ax.set_xlabel("epoch")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("validation mIoU (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title or "validation mIoU per epoch")
    _save(fig, Path(path))
