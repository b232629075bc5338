"""Filling target pixels without depth (``fill="splat"``): labelled key points are moved forward into the
target and the nearest one per pixel (a z-buffer) gives its label."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ctem.geometry.camera import PinholeCamera
from ctem.labels.propagation.keys import FLAG_EDGE, FLAG_FILLED, FLAG_UNLABELLED, KeyFrame
from ctem.labels.propagation.warp import EDGE_FACTOR, project_to_key, time_weight

SPLAT_FACTOR = 0.5
"""Confidence factor of labels filled by splatting into pixels without depth."""


def splat_keys(
    keys: Sequence[KeyFrame], target: int, T_world_target: np.ndarray, camera: PinholeCamera, holes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Forward-splat labelled key points into target pixels without depth, with a z-buffer.

    Every labelled key pixel with measured depth is moved into the target camera and rounded to the nearest
    pixel; among the points landing on one of the ``holes`` ((H*W,) bool), the nearest to the target camera
    wins. Its confidence is ``SPLAT_FACTOR * time weight`` (times ``EDGE_FACTOR`` on an edge of the key's
    annotation). Returns (label (H*W,) uint8, 255 where nothing landed; confidence (H*W,) float32).
    """
    H, W = camera.height, camera.width
    n = H * W
    all_idx, all_z, all_lab, all_w = [], [], [], []
    for key in keys:
        src = np.flatnonzero((key.depth > 0) & ((key.flags & (FLAG_FILLED | FLAG_UNLABELLED)) == 0))
        sv, su = np.divmod(src, W)
        T_t_k = np.linalg.inv(T_world_target) @ key.T_world_camera
        zt, idx, inside = project_to_key(key.depth[src], su.astype(np.float32), sv.astype(np.float32), camera, T_t_k)
        inside &= (zt > 0) & holes[idx]
        wt = float(time_weight(target - key.index))
        all_idx.append(idx[inside])
        all_z.append(zt[inside])
        all_lab.append(key.label_flat[src][inside])
        edge = (key.flags[src][inside] & FLAG_EDGE) > 0
        all_w.append(np.where(edge, np.float32(SPLAT_FACTOR * wt * EDGE_FACTOR), np.float32(SPLAT_FACTOR * wt)))
    label = np.full(n, 255, np.uint8)
    conf = np.zeros(n, np.float32)
    idx = np.concatenate(all_idx)
    if idx.size == 0:
        return label, conf
    z, lab, w = np.concatenate(all_z), np.concatenate(all_lab), np.concatenate(all_w)
    order = np.lexsort((z, idx))  # by target pixel, nearest first
    idx, lab, w = idx[order], lab[order], w[order]
    first = np.ones(idx.size, bool)
    first[1:] = idx[1:] != idx[:-1]
    label[idx[first]] = lab[first]
    conf[idx[first]] = w[first]
    return label, conf


def splat_depth(key: KeyFrame, T_target_key: np.ndarray, camera: PinholeCamera, holes: np.ndarray) -> np.ndarray:
    """Depth completion of a target from a key's geometry: (H, W) float32 z-depth in the target of the key's
    measured points (not its filled ones) that land on ``holes`` ((H, W) bool), the nearest per pixel (a
    z-buffer); 0 elsewhere."""
    H, W = camera.height, camera.width
    z = key.measured_depth.reshape(H, W)
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    zt, idx, inside = project_to_key(z, u, v, camera, T_target_key)  # the whole grid at once (no gathers)
    inside &= (z > 0) & (zt > 0)
    inside &= holes.ravel()[idx.ravel()].reshape(H, W)
    idx, zt = idx[inside], zt[inside]
    out = np.full(H * W, np.inf, np.float32)
    np.minimum.at(out, idx, zt.astype(np.float32))  # the nearest point per pixel (7x an argsort's speed)
    out[np.isinf(out)] = 0.0
    return out.reshape(H, W)


__all__ = ["SPLAT_FACTOR", "splat_depth", "splat_keys"]
