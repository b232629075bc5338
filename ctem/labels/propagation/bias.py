"""The smooth depth bias of a warp, taken out before the depth test.

An error in a key's relative pose (the tracker's noise, a calibration bias, a clock offset) moves every
predicted key depth by an amount that varies slowly across the image: a translation along the key's axis scales
the depth of everything, a rotation tilts it from one side to the other. Far from the key it grows past the
depth tolerance over whole regions, and the depth test then calls a surface that both frames see occluded. On
7-Scenes at 20 frames from the key, the pixels that the key sees but that failed the test had a median relative
residual of -4.9 % (key nearer), with a tolerance of 3 %: a bias, not an occlusion.

:func:`depth_bias` estimates that bias from the frame's own correspondences: the relative residual
``d / z_key - 1`` (``d`` the key's measured depth at the correspondence, ``z_key`` the predicted one) of every
target pixel with measured depth whose residual is within ``BIAS_LOOSE``, as a median per ``BIAS_CELL`` square
(cells with fewer than ``BIAS_MIN_SHARE`` of their pixels give none), interpolated bilinearly between the
cells' centres and clipped to ``BIAS_MAX`` times the depth tolerance. The predicted depths are scaled by
``1 + bias`` before the test, so the tolerance applies to what is left. The clip keeps the test: an occluder
stands off its background by far more than a tolerance, and a region whose correspondences are wrong (DTTD at
20 frames: the extrinsic's error moves the warp by 17-29 px) shows biases of 8-14 %, which the clip refuses.

Measured with one key (``tools/bench_propagation_real.py``'s proxy), agreement (coverage of the frame) at 5 / 10
/ 20 frames. 7-Scenes: without 0.957 (0.89) / 0.926 (0.82) / 0.859 (0.61), with 0.957 (0.89) / 0.926 (0.83) /
0.867 (0.67). DTTD: without 0.939 (0.90) / 0.917 (0.87) / 0.873 (0.75), with 0.939 (0.90) / 0.914 (0.88) /
0.868 (0.79). Unclipped, DTTD at 20 frames gained 0.05 of the frame at 0.67 agreement; clipped at the
tolerance, 0.036 at 0.78. On the realistic yard (``tools/bench_propagation.py``, ground truth, keys every 20th
frame, targets within 10 frames) accuracy 99.771 -> 99.772 %, coverage of the valid-depth pixels 98.59 ->
98.83 %. Applied only where the images confirmed the correspondence (moved by the residual alignment), it gained
a third as much (7-Scenes at 20 frames 0.63, DTTD 0.76).
"""

from __future__ import annotations

import cv2
import numpy as np

from ctem.labels.propagation.warp import FAR

BIAS_CELL = 32
"""Side (px) of the squares over which the bias is a median. 16 and 64 gave the same coverage within 0.01 on
7-Scenes and DTTD at 20 frames."""
BIAS_STRIDE = 2
"""The median of a cell is taken over every BIAS_STRIDE-th pixel of every BIAS_STRIDE-th row (256 of a 32-px cell's
1024): a median of a smooth bias needs no more, at a quarter of the sort."""
BIAS_LOOSE = 0.15
"""Relative residuals beyond this are no evidence of a bias (occlusions, wrong correspondences)."""
BIAS_MIN_SHARE = 0.1
"""A cell with fewer than this share of its pixels as evidence gives no bias."""
BIAS_MAX = 1.0
"""The bias is clipped to this many depth tolerances."""


def depth_bias(z_key: np.ndarray, x: np.ndarray, y: np.ndarray, key_depth: np.ndarray, measured: np.ndarray,
               depth_tol: float, key_depth_at: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float32 relative depth bias of a warp (see the module docstring): ``z_key`` (H, W) predicted key
    z-depth of each target pixel, ``x, y`` (H, W) float32 its key position (NaN = none), ``key_depth`` (h, w)
    the key's depth (0 = none), ``measured`` (H, W) bool the target pixels with depth of their own. 0 where no
    cell near has evidence. ``key_depth_at``: the key's depth at the nearest pixel of (x, y) (0 = none) where the
    caller has it already (then ``key_depth`` is not looked up)."""
    H, W = z_key.shape
    if key_depth_at is None:
        xs = cv2.patchNaNs(np.array(x, np.float32), FAR)
        ys = np.ascontiguousarray(y, np.float32)
        d = cv2.remap(np.ascontiguousarray(key_depth, np.float32), xs, ys, cv2.INTER_NEAREST,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    else:
        d = key_depth_at
    with np.errstate(divide="ignore", invalid="ignore"):
        r = d / z_key - np.float32(1.0)
    ok = measured & (d > 0) & (z_key > 0) & (np.abs(r) < BIAS_LOOSE)
    c, s = BIAS_CELL, BIAS_STRIDE
    ny, nx = -(-H // c), -(-W // c)
    e = c // s  # evidence per cell side: every s-th pixel of every s-th row
    grid = np.full((ny * e, nx * e), np.nan, np.float32)
    sub = np.where(ok[::s, ::s], r[::s, ::s], np.float32(np.nan))
    grid[: sub.shape[0], : sub.shape[1]] = sub
    cells = grid.reshape(ny, e, nx, e).transpose(0, 2, 1, 3).reshape(ny, nx, e * e)
    n = np.count_nonzero(~np.isnan(cells), axis=2)
    med = np.zeros((ny, nx), np.float32)
    enough = n >= BIAS_MIN_SHARE * e * e
    if not enough.any():
        return np.zeros((H, W), np.float32)
    # the median of each cell's evidence: NaN sorts last, so the middle of its first n values (np.nanmedian's
    # value, 9x faster than its per-row loop at 960x540)
    sort, k = np.sort(cells[enough], axis=1), n[enough]
    rows = np.arange(len(k))
    med[enough] = (sort[rows, (k - 1) // 2] + sort[rows, k // 2]) / np.float32(2)
    # bilinear between cell centres (cv2.resize aligns centres), then cut to the frame
    full = cv2.resize(med, (nx * c, ny * c), interpolation=cv2.INTER_LINEAR)[:H, :W]
    lim = np.float32(BIAS_MAX * depth_tol)
    return np.clip(full, -lim, lim).astype(np.float32)


__all__ = ["BIAS_CELL", "BIAS_LOOSE", "BIAS_STRIDE", "BIAS_MAX", "BIAS_MIN_SHARE", "depth_bias"]
