"""Residual alignment after the geometric warp, and labels for pixels without depth.

Real RGB-D is not the geometry's ideal: depth is registered to colour with a calibration error of a pixel or
more, the streams are exposed a few milliseconds apart while the camera moves, intrinsics and poses carry
errors. The warp through 3D then lands beside the right key pixel, by a pixel or two on a calibrated rig, by
many on an uncalibrated one (7-Scenes: up to 20 px at 20 frames). This module corrects each correspondence
with the images themselves (:func:`refine_correspondence`):

1. The geometric correspondence (target pixel p -> key position g(p), through the target's depth) is the
   initial flow of OpenCV's DIS optical flow from the target image to the key image, which refines it at
   full resolution (finest scale 0, the ultrafast preset's few iterations: a good initial flow needs no
   search). Initialising flow with the geometry, rather than aligning the target with the key image warped
   into it, keeps the flow on real images: the warped key is garbled wherever the depth is off at an edge,
   and (measured on 7-Scenes, 5/10/20 frames) the warped-image residual reached agreement 0.926/0.871/0.738,
   the geometry-initialised flow 0.954/0.913/0.829.
2. The refined position r(p) is kept only where (a) it is within ``MAX_RESIDUAL`` px of g(p), (b) it matches
   the target better than g(p) does: the grey-level difference summed over a ``PHOTO_WINDOW`` square is lower
   (a photometric test, one flow instead of a forward-backward pair), and (c) it stays on the surface the
   key sees at g(p): the key's depth there is within the depth tolerance of its depth at g(p). So the
   residual only moves a correspondence along a surface; it never crosses an occluding edge, and the depth
   test at r(p) still decides occlusion.

Pixels without depth of their own (holes) are warped with a depth filled from their surroundings
(:func:`fill_depth`, push-pull on inverse depth), refined the same way, and vote at ``HOLE_VOTE_FACTOR`` times
their weight (``fill="flow"``).

Mixed ("flying") pixels: where a pixel's depth lies between the near and the far surface of its 5x5
neighbourhood, more than ``MIXED_RANGE`` times the depth tolerance from both, it belongs to neither surface:
such pixels get no label, and a key's mixed pixels are not used (:func:`mixed_pixels`).
"""

from __future__ import annotations

import cv2
import numpy as np

MIXED_RANGE = 2.0
"""A pixel is mixed where its depth differs by more than ``MIXED_RANGE * depth_tol`` times itself from both the
nearest and the farthest valid depth of its 5x5 neighbourhood: twice the depth test's tolerance, so that a
surface the test accepts as one (noise, slopes) stays unflagged while a depth between two surfaces is flagged."""
MAX_RESIDUAL = 24.0
"""Largest correction (px at full resolution) of a geometric correspondence. Registration and pose errors move
a correspondence by a pixel or two on the yard; on 7-Scenes (uncalibrated depth-to-colour registration) the
correction grows with the distance to the key to well over 12 px at 20 frames (12 px admitted: agreement
0.725 at 20 frames, unbounded: 0.831)."""
CONFIRMED_TOL_FACTOR = 2.0
"""The depth test of a correspondence the images confirmed (moved by :func:`refine_correspondence`) admits this
many times the depth tolerance: on an uncalibrated rig the point's predicted depth in the key is off by a few
per cent where the correction was large (7-Scenes, 10 frames: 3 % of the pixels have a residual between one and
two tolerances, agreement 0.917 there, as the rest). An occluder is still rejected: it is nearer by far more,
and the correction never moved onto it (same-surface test)."""
PHOTO_WINDOW = 5
"""Side (px) of the square over which the photometric test sums the colour difference."""
HOLE_VOTE_FACTOR = 0.5
"""Vote weight factor for a pixel without depth of its own (its depth filled from the surroundings)."""
PUSH_PULL_LEVELS = 12


def _dis(finest_scale: int = 0) -> cv2.DISOpticalFlow:
    """A fresh DIS flow object (ultrafast preset, refined down to ``finest_scale``: 0 = full resolution, 1 = half):
    one reused across calls gives results that depend on the earlier calls (seen: 4 pixels of a frame's confidence
    differed between one and two workers), so every call makes its own."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    dis.setFinestScale(finest_scale)
    return dis


def to_gray(color: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey."""
    return cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)


def mixed_pixels(depth: np.ndarray, depth_tol: float) -> np.ndarray:
    """(H, W) bool: valid pixels lying between two surfaces: their depth is more than ``MIXED_RANGE * depth_tol``
    times itself beyond the nearest *and* short of the farthest valid depth of their 5x5 neighbourhood (a clean
    occluding edge, each pixel on its own surface, is not flagged; a flying pixel between them is)."""
    d = np.ascontiguousarray(depth, np.float32)
    valid = d > 0
    kernel = np.ones((5, 5), np.uint8)
    hi = cv2.dilate(d, kernel)
    lo = cv2.erode(np.where(valid, d, np.float32(np.inf)), kernel)
    t = np.float32(MIXED_RANGE * depth_tol) * d
    return valid & (d - lo > t) & (hi - d > t)


def fill_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth with every hole (0) filled by push-pull on inverse depth (a pyramid of normalised
    averages, holes take the coarsest level that reaches them); valid pixels keep theirs. All zero in, all zero
    out."""
    d = np.ascontiguousarray(depth, np.float32)
    valid = d > 0
    if valid.all() or not valid.any():
        return d.copy()
    num = np.where(valid, np.float32(1.0) / np.where(valid, d, np.float32(1.0)), np.float32(0.0))
    den = valid.astype(np.float32)
    pyr = [(num, den)]
    for _ in range(PUSH_PULL_LEVELS):
        n, w = pyr[-1]
        if min(n.shape) < 2:
            break
        size = ((n.shape[1] + 1) // 2, (n.shape[0] + 1) // 2)
        pyr.append((cv2.resize(n, size, interpolation=cv2.INTER_AREA),
                    cv2.resize(w, size, interpolation=cv2.INTER_AREA)))
    n, w = pyr[-1]
    est = np.where(w > 0, n / np.maximum(w, 1e-12), 0.0).astype(np.float32)
    for n, w in reversed(pyr[:-1]):
        up = cv2.resize(est, (n.shape[1], n.shape[0]), interpolation=cv2.INTER_LINEAR)
        with np.errstate(divide="ignore", invalid="ignore"):
            own = n / w
        a = np.clip(w * 4.0, 0.0, 1.0)  # trust the level's own average where it has support
        est = np.where(w > 0, a * own + (1 - a) * up, up).astype(np.float32)
    out = d.copy()
    hole = ~valid & (est > 0)
    out[hole] = np.float32(1.0) / est[hole]
    return out


def _photo_error(target_gray: np.ndarray, key_gray: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(H, W) uint16 grey difference between the target and the key sampled at (x, y) (bilinear), summed over a
    ``PHOTO_WINDOW`` square."""
    sampled = cv2.remap(key_gray, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    diff = cv2.absdiff(target_gray, sampled).astype(np.uint16)
    return cv2.boxFilter(diff, -1, (PHOTO_WINDOW, PHOTO_WINDOW), normalize=False, borderType=cv2.BORDER_REPLICATE)


def refine_correspondence(target_color: np.ndarray, key_color: np.ndarray, gx: np.ndarray, gy: np.ndarray,
                          key_depth: np.ndarray, depth_tol: float, resolution: str = "full",
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Correct the geometric correspondence of every target pixel by the images (see the module's doc).

    target_color, key_color: (H, W, 3) uint8 RGB; gx, gy: (H, W) float32 key pixel coordinates of each target
    pixel from the geometry (NaN: none); key_depth: (H*W,) float32 the key's depth (0 = none). Returns (x, y,
    moved): the corrected coordinates (the geometric ones where not moved) and (H, W) bool where corrected.
    """
    H, W = gx.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    known = np.isfinite(gx) & np.isfinite(gy)
    init = np.zeros((H, W, 2), np.float32)
    init[..., 0] = np.where(known, gx - u, 0.0)
    init[..., 1] = np.where(known, gy - v, 0.0)
    tg, kg = to_gray(target_color), to_gray(key_color)
    flow = _dis(0 if resolution == "full" else 1).calc(tg, kg, init)
    rx = u + flow[..., 0]
    ry = v + flow[..., 1]
    sx = np.where(known, gx, np.float32(-1e4)).astype(np.float32)
    sy = np.where(known, gy, np.float32(-1e4)).astype(np.float32)
    inside = (rx >= -0.5) & (rx < W - 0.5) & (ry >= -0.5) & (ry < H - 0.5)
    small = known & inside & (np.hypot(rx - sx, ry - sy) <= MAX_RESIDUAL)
    better = _photo_error(tg, kg, rx, ry) < _photo_error(tg, kg, sx, sy)
    kd = key_depth.reshape(H, W)
    at_r = cv2.remap(kd, rx, ry, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    at_g = cv2.remap(kd, sx, sy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    same = (at_r > 0) & (at_g > 0) & (np.abs(at_r - at_g) <= np.float32(depth_tol) * at_g)
    moved = small & better & same
    return np.where(moved, rx, sx), np.where(moved, ry, sy), moved


__all__ = ["CONFIRMED_TOL_FACTOR", "HOLE_VOTE_FACTOR", "MAX_RESIDUAL", "MIXED_RANGE", "PHOTO_WINDOW", "fill_depth",
           "mixed_pixels", "refine_correspondence", "to_gray"]
