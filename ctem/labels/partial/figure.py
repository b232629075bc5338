"""The picture of the paper's Fig. 7 for ctem's partial labels: per frame the colour image, the full label
and the partial label side by side (matplotlib, Agg backend, written atomically as PNG)."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label
from ctem.io.layout import Collection, frame_name
from ctem.labels.partial.run import read_report

UNLABELLED_GREY = 200


def _show_label(label: np.ndarray, classes: ClassMap) -> np.ndarray:
    """(H, W) label -> (H, W, 3) uint8 picture; unlabelled pixels light grey."""
    rgb = classes.colorize(label)
    rgb[label == classes.ignore_index] = UNLABELLED_GREY
    return rgb


def draw_partial_figure(
    path: Path | str,
    images: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    partials: Sequence[np.ndarray],
    classes: ClassMap,
    titles: Sequence[str] | None = None,
) -> Path:
    """Write a PNG with one row per frame: image, full label, partial label (unlabelled in light grey),
    and a legend of the classes shown.

    images: (H, W, 3) uint8 RGB each; labels, partials: (H, W) uint8 each, same sizes as the images;
    titles: optional row titles (e.g. "trial t01 frame 000042").
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    n = len(images)
    if n == 0 or len(labels) != n or len(partials) != n:
        raise CtemError(f"{path}: need as many images, labels and partial labels (got {n}, {len(labels)}, "
                        f"{len(partials)}), at least one")
    for k, (im, lab, par) in enumerate(zip(images, labels, partials, strict=True)):
        im, lab, par = np.asarray(im), np.asarray(lab), np.asarray(par)
        if im.ndim != 3 or im.shape[2] != 3 or im.shape[:2] != lab.shape or par.shape != lab.shape:
            raise CtemError(f"{path}: row {k}: image {im.shape}, label {lab.shape} and partial {par.shape} "
                            f"do not match (need (H, W, 3), (H, W), (H, W))")
    h, w = np.asarray(labels[0]).shape
    col_w = 4.0
    row_h = col_w * h / w
    fig = Figure(figsize=(3 * col_w, n * row_h + 0.9), dpi=110)
    axes = fig.subplots(n, 3, squeeze=False)
    present: set[int] = set()
    for k in range(n):
        lab, par = np.asarray(labels[k]), np.asarray(partials[k])
        present.update(int(v) for v in np.unique(lab) if v != classes.ignore_index)
        coverage = float(np.mean(par != classes.ignore_index))
        panels = [
            (np.asarray(images[k], np.uint8), "image"),
            (_show_label(lab, classes), "full label"),
            (_show_label(par, classes), f"partial label ({100 * coverage:.1f} % labelled)"),
        ]
        for j, (pic, name) in enumerate(panels):
            ax = axes[k, j]
            ax.imshow(pic, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            title = name if not titles else f"{titles[k]}: {name}" if j == 0 else name
            ax.set_title(title, fontsize=8)
    handles = [Patch(color=np.asarray(c.color) / 255.0, label=c.name) for c in classes.classes if c.id in present]
    handles.append(Patch(color=(UNLABELLED_GREY / 255.0,) * 3, label="unlabelled"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)
    fig.subplots_adjust(left=0.01, right=0.99, top=1 - 0.35 / fig.get_figheight(), bottom=0.6 / fig.get_figheight(),
                        wspace=0.03, hspace=0.25)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    path = Path(path)
    write_bytes(path, buf.getvalue())
    return path


def partial_figure_from_collection(
    root: Path | str,
    trial_id: str,
    images: Mapping[int, np.ndarray],
    path: Path | str,
) -> Path:
    """Fig. 7 for frames of one trial after ``ctem make-partial``: ``images`` maps frame index -> (H, W, 3)
    uint8 RGB (e.g. read from the trial's recording); the full labels come from the source folder that
    ``partial.json`` names, the partial labels from ``partial/``."""
    coll = Collection.open(root)
    classes = coll.classes
    trial = coll.trial(trial_id)
    report = read_report(trial)
    source = report["source"]
    frames = sorted(int(i) for i in images)
    if not frames:
        raise CtemError(f"trial {trial_id}: no frames given for the partial-label figure")
    labels, partials = [], []
    for i in frames:
        part_path = trial.frame_path("partial", i)
        if not part_path.is_file():
            raise CtemError(f"trial {trial_id} frame {frame_name(i)}: no partial label ({part_path})")
        labels.append(read_label(trial.frame_path(source, i), classes=classes))
        partials.append(read_label(part_path, shape=labels[-1].shape, classes=classes))
    return draw_partial_figure(
        path,
        [images[i] for i in frames],
        labels,
        partials,
        classes,
        titles=[f"{trial_id} {frame_name(i)}" for i in frames],
    )


def pick_figure_frames(root: Path | str, trial_id: str, n: int = 3) -> list[int]:
    """``n`` frames worth showing: from ``partial.json``, the frames with the most shape kinds drawn (ties:
    more classes touched, then earlier frame)."""
    trial = Collection.open(root).trial(trial_id)
    report = read_report(trial)
    scored = [
        (-len({s["kind"] for s in fr["shapes"]}), -len(fr["classes"]), fr["frame"]) for fr in report["frames"]
    ]
    return sorted(f for *_, f in sorted(scored)[:n])
