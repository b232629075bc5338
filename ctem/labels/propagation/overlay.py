"""A picture of propagated labels: per frame the camera image, the labels laid over it, the confidence map
and, where the collection has ground truth (synthetic data), the pixels that disagree with it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import atomic_file
from ctem.io.labels import read_confidence, read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.labels.propagation.run import read_report


def _pick_frames(report: dict, count: int) -> list[int]:
    """A key frame, and the targets farthest from any key (where propagation works hardest)."""
    frames = report["frames"]
    keys = report["key_frames"]
    targets = [f for f in frames if not f["is_key"] and f["keys"]]
    targets.sort(key=lambda f: (-min(abs(f["frame"] - k) for k in keys), f["frame"]))
    chosen = [keys[0]] + [f["frame"] for f in targets[: max(0, count - 1)]]
    return sorted(set(chosen))


def save_propagation_overlay(
    root: Path | str, trial: str, frames: Sequence[int] | None = None, out_png: Path | str | None = None,
    alpha: float = 0.55,
) -> Path:
    """Draw ``frames`` (default: a key frame and the two targets farthest from a key) of a propagated trial.

    Rows are frames; columns: image, labels over the image (unknown pixels left bare), confidence and, when
    ``ground_truth/`` exists, errors (red: wrong label, grey: unknown). Written atomically to ``out_png``
    (default ``trials/<trial>/propagation_overlay.png``); returns the path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    coll = Collection.open(root)
    t = coll.trial(trial)
    classes = coll.classes
    report = read_report(t)
    frames = list(frames) if frames is not None else _pick_frames(report, 3)
    by_frame = {f["frame"]: f for f in report["frames"]}
    for i in frames:
        if i not in by_frame:
            raise CtemError(f"trial {trial}: frame {i} is not in {t.dir / 'propagation.json'} "
                            f"(frames 0..{report['num_frames'] - 1})")
    has_gt = all(t.frame_path("ground_truth", i).is_file() for i in frames)
    ncol = 4 if has_gt else 3
    out = Path(out_png) if out_png is not None else t.dir / "propagation_overlay.png"
    with Recording(t.recording_path) as rec:
        H, W = rec.shape
        fig, axes = plt.subplots(len(frames), ncol, figsize=(3.2 * ncol, 3.2 * len(frames) * H / W + 0.6),
                                 squeeze=False)
        for row, i in enumerate(frames):
            img = rec.color(i).astype(np.float32) / 255.0
            lab = read_label(t.frame_path("labels", i), (H, W), classes)
            conf = read_confidence(t.frame_path("confidence", i))
            known = lab != classes.ignore_index
            over = img.copy()
            over[known] = (1 - alpha) * img[known] + alpha * classes.colorize(lab)[known] / 255.0
            f = by_frame[i]
            what = "key frame" if f["is_key"] else f"keys {', '.join(str(k) for k in f['keys']) or 'none'}"
            axes[row, 0].imshow(img)
            axes[row, 0].set_title(f"frame {i} ({what})", fontsize=8)
            axes[row, 1].imshow(over)
            axes[row, 1].set_title(f"labels: coverage {f['coverage']:.1%}", fontsize=8)
            im = axes[row, 2].imshow(conf, vmin=0.0, vmax=1.0, cmap="viridis")
            axes[row, 2].set_title(f"confidence: mean {f['mean_confidence']:.2f}", fontsize=8)
            if has_gt:
                gt = read_label(t.frame_path("ground_truth", i), (H, W))
                err = np.ones((H, W, 3), np.float32)
                judged = known & (gt != classes.ignore_index)
                wrong = judged & (lab != gt)
                err[~known] = 0.75
                err[wrong] = (0.85, 0.1, 0.1)
                acc = 1.0 - wrong.sum() / max(1, judged.sum())
                axes[row, 3].imshow(err)
                axes[row, 3].set_title(f"vs ground truth: accuracy {acc:.2%}", fontsize=8)
            for ax in axes[row]:
                ax.set_axis_off()
        fig.colorbar(im, ax=axes[:, 2].tolist(), fraction=0.03, pad=0.02)
        handles = [Patch(color=np.array(c.color) / 255.0, label=c.name) for c in classes.classes]
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False)
        fig.suptitle(f"{trial}: propagated labels", fontsize=10)
        with atomic_file(out) as tmp:
            fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
        plt.close(fig)
    return out
