"""Segmentation metrics in the mmsegmentation convention, and evaluation of a model over a split.

The confusion matrix ``cm`` (K, K) int64 has rows = ground-truth class, columns = predicted class, and is
accumulated over the whole evaluation set; pixels labelled with the ignore index (255) are dropped.

* IoU_k = cm[k, k] / (row_k + col_k - cm[k, k]); NaN when the union is empty (class absent from labels and
  predictions); a class that is present but never hit has IoU 0.
* mIoU = mean of IoU over classes with a non-empty union.
* recall_k (mmseg "Acc") = cm[k, k] / row_k; precision_k = cm[k, k] / col_k (NaN when the denominator is 0).
* pixel accuracy (mmseg "aAcc") = trace / sum; mean accuracy ("mAcc") = mean of the recalls that exist.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch

from ctem.errors import CtemError


def confusion_matrix(
    pred: np.ndarray | torch.Tensor, label: np.ndarray | torch.Tensor, num_classes: int, ignore_index: int = 255
) -> np.ndarray:
    """(K, K) int64 confusion matrix of one prediction/label pair of equal shape (any shape)."""
    if tuple(pred.shape) != tuple(label.shape):
        raise CtemError(f"prediction shape {tuple(pred.shape)} does not match label shape {tuple(label.shape)}")
    p = torch.as_tensor(pred).reshape(-1).long()
    t = torch.as_tensor(label).reshape(-1).long().to(p.device)
    keep = t != ignore_index
    p, t = p[keep], t[keep]
    if t.numel() and (int(t.max()) >= num_classes or int(t.min()) < 0):
        raise CtemError(f"label values outside 0..{num_classes - 1} (and ignore {ignore_index}) in evaluation")
    if p.numel() and (int(p.max()) >= num_classes or int(p.min()) < 0):
        raise CtemError(f"predicted class outside 0..{num_classes - 1}")
    cm = torch.bincount(t * num_classes + p, minlength=num_classes * num_classes)
    return cm.reshape(num_classes, num_classes).cpu().numpy().astype(np.int64)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    out = np.full(num.shape, np.nan)
    ok = den > 0
    out[ok] = num[ok] / den[ok]
    return out


def scores(cm: np.ndarray) -> dict[str, Any]:
    """Scores of a (K, K) confusion matrix: ``iou``, ``recall``, ``precision`` (K,) float arrays (NaN where
    undefined), ``miou``, ``pixel_accuracy``, ``mean_accuracy`` floats (NaN when nothing was labelled)."""
    cm = np.asarray(cm, np.float64)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
        raise CtemError(f"a confusion matrix must be square, got shape {cm.shape}")
    tp = np.diag(cm)
    rows, cols = cm.sum(1), cm.sum(0)
    iou = _ratio(tp, rows + cols - tp)
    recall = _ratio(tp, rows)
    total = cm.sum()
    return {
        "iou": iou,
        "recall": recall,
        "precision": _ratio(tp, cols),
        "miou": float(np.nanmean(iou)) if np.any(~np.isnan(iou)) else float("nan"),
        "pixel_accuracy": float(tp.sum() / total) if total > 0 else float("nan"),
        "mean_accuracy": float(np.nanmean(recall)) if np.any(~np.isnan(recall)) else float("nan"),
    }


def jsonable(values: Iterable[float]) -> list[float | None]:
    """Floats for JSON: NaN becomes null."""
    return [None if (v is None or not np.isfinite(v)) else float(v) for v in values]


def evaluate(
    model: torch.nn.Module,
    loader: Iterable,
    num_classes: int,
    device: torch.device | str = "cpu",
    ignore_index: int = 255,
    keep: Iterable[int] = (),
    on_batch: Callable[[], None] | None = None,
) -> tuple[np.ndarray, list[dict[str, np.ndarray]]]:
    """Run ``model`` over ``loader`` (batches of ``{"image": (B, 3, h, w), "label": list of (H, W) int64,
    "index": (B,)}``) and accumulate the confusion matrix at each label's own resolution.

    Returns the (K, K) confusion matrix and the predictions of the samples whose index is in ``keep``
    (``{"index": int, "pred": (H, W) uint8}``, in loader order) for pictures.
    """
    device = torch.device(device)
    was_training = model.training
    model.eval()
    cm = torch.zeros(num_classes * num_classes, dtype=torch.int64, device=device)
    kept: list[dict[str, Any]] = []
    keep = set(int(i) for i in keep)
    try:
        with torch.no_grad():
            for batch in loader:
                images = batch["image"].to(device, non_blocking=True)
                logits_small = model(images)
                for i, label in enumerate(batch["label"]):
                    label = label.to(device)
                    lg = logits_small[i : i + 1]
                    if tuple(lg.shape[-2:]) != tuple(label.shape):
                        lg = torch.nn.functional.interpolate(
                            lg, size=tuple(label.shape), mode="bilinear", align_corners=False
                        )
                    pred = lg[0].argmax(0)
                    m = label != ignore_index
                    cm += torch.bincount(label[m] * num_classes + pred[m], minlength=num_classes * num_classes)
                    if int(batch["index"][i]) in keep:
                        kept.append({"index": int(batch["index"][i]), "pred": pred.to(torch.uint8).cpu().numpy()})
                if on_batch is not None:
                    on_batch()
    finally:
        model.train(was_training)
    return cm.reshape(num_classes, num_classes).cpu().numpy(), kept
