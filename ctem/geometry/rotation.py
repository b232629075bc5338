"""Quaternion helpers (x, y, z, w order)."""

from __future__ import annotations

import numpy as np


def normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions scaled to unit norm."""
    q = np.asarray(q, np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def continuous(q: np.ndarray) -> np.ndarray:
    """(M, 4) quaternions with signs flipped so that consecutive ones have a non-negative dot product.

    q and -q are the same rotation; a sign-continuous sequence interpolates along the short arc.
    """
    q = normalize(q).copy()
    if len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


def angle_between(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) between unit quaternions (..., 4), sign-invariant."""
    d = np.abs(np.sum(normalize(q1) * normalize(q2), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))
