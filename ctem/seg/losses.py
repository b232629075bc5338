"""The weighted cross-entropy of the paper (eq. 1-3).

Class weights (eq. 3), with p_k the proportion of class k among the labelled pixels of the training split::

    beta_k = (1 / ln(p_k + c)) / sum_j (1 / ln(p_j + c)),   c = 1.1

(the ENet-style weighting: rare classes weigh more; the weights sum to 1). The loss (eq. 1-2) sums
``-beta_y log softmax(logits)_y`` over the labelled pixels and divides by their number: with full labels this
is eq. 1 exactly (every pixel labelled), and pixels labelled 255 (unknown, or outside a partial mask) take
no part in it, which is how partial labels train. A batch with no labelled pixel gives a loss of 0 with a
zero gradient (no NaN).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ctem.errors import CtemError


def class_weights(proportions: Sequence[float], c: float = 1.1) -> np.ndarray:
    """(K,) class proportions p_k (>= 0) -> (K,) float64 weights beta_k of eq. 3 (summing to 1)."""
    p = np.asarray(proportions, np.float64)
    if p.ndim != 1 or p.size == 0:
        raise CtemError(f"class proportions must be a non-empty list, got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise CtemError(f"class proportions must be finite and non-negative, got {p.tolist()}")
    if c <= 1.0:
        raise CtemError(f"the class-weight constant c must exceed 1 (ln(p + c) > 0), got {c}")
    inv = 1.0 / np.log(p + c)
    return inv / inv.sum()


class WeightedCrossEntropy(nn.Module):
    """``loss(logits (B, K, H, W), target (B, H, W) int64) -> scalar``: eq. 1 over labelled pixels."""

    def __init__(self, weights: Sequence[float] | torch.Tensor, ignore_index: int = 255) -> None:
        super().__init__()
        w = torch.as_tensor(np.asarray(weights, np.float32))
        if w.ndim != 1:
            raise CtemError(f"class weights must be 1-D, got shape {tuple(w.shape)}")
        self.register_buffer("weights", w)
        self.ignore_index = ignore_index

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        if logits.shape[1] != self.weights.numel():
            raise CtemError(f"loss: {logits.shape[1]} logit channels but {self.weights.numel()} class weights")
        # per-pixel -beta_y log p_y, 0 at ignored pixels (reduction='none' does not divide by the weights)
        per_pixel = F.cross_entropy(
            logits.float(), target, weight=self.weights, ignore_index=self.ignore_index, reduction="none"
        )
        labelled = (target != self.ignore_index).sum()
        return per_pixel.sum() / labelled.clamp(min=1).to(per_pixel.dtype)
