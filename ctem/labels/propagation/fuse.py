"""Fusion of the votes of several keys for one target: the class of largest weighted vote wins, with a
confidence from the keys' agreement and the best vote; a close contest leaves the pixel unknown."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

PRIORITY_SCALE = 5.0
"""Where keys disagree, a key d frames away counts 1 / (1 + d / PRIORITY_SCALE): the nearer key prevails."""
CONTEST_MARGIN = 0.1
"""Disagreeing keys whose winner leads by less than this share of the total weight leave the pixel 255."""
CONFIDENCE_LEVELS = 20
"""Confidence is quantised to multiples of 1 / CONFIDENCE_LEVELS (compact, fast confidence PNGs)."""


def key_priority(distance: int) -> float:
    """How strongly a key ``distance`` frames away counts when keys disagree: 1 / (1 + d / PRIORITY_SCALE)."""
    return 1.0 / (1.0 + abs(distance) / PRIORITY_SCALE)


def fuse_votes(
    labels: Sequence[np.ndarray], weights: Sequence[np.ndarray], priorities: Sequence[float] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted vote of K keys: labels K x (S,) uint8, weights K x (S,) float32 (0 = no vote, label ignored),
    priorities K floats (default 1): a key's votes count ``weight * priority``.

    The class of largest summed vote wins; its confidence is ``agreement * max(weight of its votes)`` with
    agreement = its vote / all votes. Where keys voted for different classes and the winner leads the
    runner-up by less than ``CONTEST_MARGIN`` of all votes the pixel is unresolved (255, confidence 0).
    Returns (label (S,) uint8, 255 where no vote or unresolved; confidence (S,) float32 in [0, 1];
    contested (S,) bool: keys voted for different classes).
    """
    K = len(labels)
    pri = [np.float32(1.0)] * K if priorities is None else [np.float32(p) for p in priorities]
    if K == 1:
        lab = np.where(weights[0] > 0, labels[0], np.uint8(255))
        return lab, weights[0], np.zeros(lab.shape, bool)
    if K == 2:
        (l0, l1), (q0, q1) = labels, weights
        v0, v1 = q0 * pri[0], q1 * pri[1]
        first = v0 >= v1
        lab = np.where(first, l0, l1)
        contested = (l0 != l1) & (np.minimum(q0, q1) > 0)
        total = v0 + v1
        vmax = np.maximum(v0, v1)
        unresolved = contested & ((vmax + vmax - total) < np.float32(CONTEST_MARGIN) * total)
        conf = np.maximum(q0, q1)
        with np.errstate(divide="ignore", invalid="ignore"):
            conf = np.where(contested, np.where(first, q0, q1) * vmax / total, conf)
        conf[unresolved] = 0.0
        lab[unresolved | (vmax <= 0)] = 255
        return lab, conf, contested
    votes = [w * p for w, p in zip(weights, pri, strict=True)]
    support = []
    for i in range(K):
        s = votes[i].copy()
        for j in range(K):
            if j != i:
                s += np.where((labels[j] == labels[i]) & (weights[i] > 0), votes[j], np.float32(0.0))
        support.append(s)
    total = votes[0].copy()
    for j in range(1, K):
        total += votes[j]
    best_lab = labels[0].copy()
    best_sup = support[0].copy()
    for i in range(1, K):
        better = support[i] > best_sup
        best_lab = np.where(better, labels[i], best_lab)
        best_sup = np.where(better, support[i], best_sup)
    runner = np.zeros_like(best_sup)
    best_q = np.zeros_like(best_sup)
    for i in range(K):
        same = (labels[i] == best_lab) & (weights[i] > 0)
        runner = np.maximum(runner, np.where(same | (weights[i] <= 0), np.float32(0.0), support[i]))
        best_q = np.maximum(best_q, np.where(same, weights[i], np.float32(0.0)))
    contested = runner > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        agreement = np.where(total > 0, best_sup / total, np.float32(0.0))
        unresolved = contested & (best_sup - runner < np.float32(CONTEST_MARGIN) * total)
    conf = np.where(unresolved, np.float32(0.0), agreement * best_q).astype(np.float32)
    lab = np.where(unresolved | (best_q <= 0), np.uint8(255), best_lab)
    return lab, conf, contested


_CONFIDENCE_BYTES = np.round(np.arange(CONFIDENCE_LEVELS + 1) * 255.0 / CONFIDENCE_LEVELS).astype(np.uint8)


def confidence_bytes(conf: np.ndarray) -> np.ndarray:
    """Confidence in [0, 1] (any shape, float32) -> uint8 as stored in confidence PNGs (round(255 c)),
    quantised to multiples of 1 / CONFIDENCE_LEVELS."""
    k = np.clip(conf, 0.0, 1.0) * np.float32(CONFIDENCE_LEVELS)
    k += np.float32(0.5)
    return _CONFIDENCE_BYTES[k.astype(np.uint8)]


__all__ = ["CONFIDENCE_LEVELS", "CONTEST_MARGIN", "PRIORITY_SCALE", "confidence_bytes", "fuse_votes",
           "key_priority"]
