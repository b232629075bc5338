"""Residual alignment after the geometric warp, and labels for pixels without depth.

Real RGB-D is not the geometry's ideal: depth is registered to colour with a calibration error of about a
pixel, the streams are exposed a few milliseconds apart while the camera moves, poses carry millimetres of
bias. The warp through 3D then lands a pixel or two beside the right key pixel. This module measures that
residual motion directly: the key's grey image is warped into the target by the geometric correspondence
(target pixel -> key pixel through the target's depth), and DIS optical flow between the target image and
that warped key image gives, per target pixel p, a small displacement f(p) with target(p) ~ warped(p + f).
The key point that p really sees is then the geometric correspondence of q = p + f, so p takes the vote of q
(:func:`gather_votes`): its label *and* its depth test, which still decides occlusion: the residual only
moves a correspondence. It is used only where it is small (``MAX_RESIDUAL`` px), forward-backward consistent
(``FB_TOL`` px) and stays on the same surface of the target (q's depth within the depth tolerance of p's, q not
a mixed pixel), so it never carries a label across an occluding edge.

Pixels without depth of their own (holes) are warped with a depth filled from their surroundings
(:func:`fill_depth`, push-pull on inverse depth) and take the vote of their residual-corrected correspondence
at ``HOLE_VOTE_FACTOR`` times its weight (``fill="flow"``).

Mixed ("flying") pixels: where a pixel's depth lies between the near and the far surface of its 5x5
neighbourhood, more than ``MIXED_RANGE`` times the depth tolerance from both, it belongs to neither surface:
such pixels get no label, and a key's mixed pixels are not used (:func:`mixed_pixels`).
"""

from __future__ import annotations

import cv2
import numpy as np

from ctem.geometry.camera import PinholeCamera
from ctem.labels.propagation.warp import pixel_homography

MIXED_RANGE = 2.0
"""A pixel is mixed where its depth differs by more than ``MIXED_RANGE * depth_tol`` times itself from both the
nearest and the farthest valid depth of its 5x5 neighbourhood: twice the depth test's tolerance, so that a
surface the test accepts as one (noise, slopes) stays unflagged while a depth between two surfaces is flagged."""
MAX_RESIDUAL = 12.0
"""Largest residual displacement (px at full resolution) applied. Registration and pose errors move a
correspondence by a pixel or two on the yard; on 7-Scenes (dense-tracking poses, 640x480) the residual grows
with the distance to the key to several pixels (4 px admitted: agreement 0.795 at 10 frames, 12 px: 0.865)."""
FB_TOL = 1.5
"""Forward-backward consistency (px at full resolution): |f(p) + b(p + f(p))| below this."""
FLOW_SCALE = 0.5
"""The residual flow is computed at this share of the resolution (a few-pixel motion needs no finer grid)."""
HOLE_VOTE_FACTOR = 0.5
"""Vote weight factor for a pixel without depth of its own (its depth filled from the surroundings)."""
PUSH_PULL_LEVELS = 12


def _dis() -> cv2.DISOpticalFlow:
    """A fresh DIS flow object: one reused across calls gives results that depend on the earlier calls (seen:
    4 pixels of a frame's confidence differed between one and two workers), so every call makes its own."""
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)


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


def key_map(depth: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray, scale: float) -> tuple[np.ndarray,
                                                                                                          np.ndarray]:
    """Geometric correspondence at ``scale``: (map_x, map_y) (h, w) float32 key pixel coordinates (at that scale)
    of the target grid's pixels with depth ``depth`` (full resolution, resized here); NaN behind the key."""
    H, W = depth.shape
    h, w = max(1, int(round(H * scale))), max(1, int(round(W * scale)))
    z = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST).astype(np.float64)
    sx, sy = W / w, H / h
    u = (np.arange(w) + 0.5) * sx - 0.5
    v = (np.arange(h) + 0.5) * sy - 0.5
    M, m = pixel_homography(camera, T_key_target)
    ray = M[:, 0, None, None] * u[None, None, :] + M[:, 1, None, None] * v[None, :, None] + M[:, 2, None, None]
    p = ray * z[None] + m[:, None, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = p[2] > 1e-6
        mx = np.where(ok, (p[0] / p[2] + 0.5) / sx - 0.5, np.nan).astype(np.float32)
        my = np.where(ok, (p[1] / p[2] + 0.5) / sy - 0.5, np.nan).astype(np.float32)
    return mx, my


def residual_flow(target_gray: np.ndarray, key_gray: np.ndarray, warp_depth: np.ndarray, camera: PinholeCamera,
                  T_key_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The residual displacement of every target pixel after the geometric warp into the key.

    Returns (flow (H, W, 2) float32 px at full resolution: the target pixel p looks at what the geometric
    warp gives for p + flow; ok (H, W) bool: small (``MAX_RESIDUAL``) and forward-backward consistent
    (``FB_TOL``)). ``warp_depth``: the target depth used for the warp (holes filled, :func:`fill_depth`).
    """
    H, W = target_gray.shape
    s = FLOW_SCALE
    mx, my = key_map(warp_depth, camera, T_key_target, s)
    h, w = mx.shape
    key_small = cv2.resize(key_gray, (max(1, int(round(key_gray.shape[1] * s))),
                                      max(1, int(round(key_gray.shape[0] * s)))), interpolation=cv2.INTER_AREA)
    inside = np.isfinite(mx) & (mx >= 0) & (mx <= key_small.shape[1] - 1) & (my >= 0) & (my <= key_small.shape[0] - 1)
    mxf = np.where(inside, mx, -1).astype(np.float32)
    myf = np.where(inside, my, -1).astype(np.float32)
    tgt_small = cv2.resize(target_gray, (w, h), interpolation=cv2.INTER_AREA)
    warped = cv2.remap(key_small, mxf, myf, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    warped = np.where(inside, warped, tgt_small)  # outside the key: nothing to align, zero flow there
    dis = _dis()
    f = dis.calc(tgt_small, warped, None)  # tgt(p) ~ warped(p + f)
    b = dis.calc(warped, tgt_small, None)  # warped(x) ~ tgt(x + b)
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    bq = cv2.remap(b, gx + f[..., 0], gy + f[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    fb = np.hypot(f[..., 0] + bq[..., 0], f[..., 1] + bq[..., 1]) / s
    mag = np.hypot(f[..., 0], f[..., 1]) / s
    ok = inside & (fb < FB_TOL) & (mag <= MAX_RESIDUAL)
    flow = cv2.resize(f, (W, H), interpolation=cv2.INTER_LINEAR) * np.float32(1.0 / s)
    ok_full = cv2.resize(ok.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
    return flow, ok_full


def gather_votes(label: np.ndarray, weight: np.ndarray, flow: np.ndarray, ok: np.ndarray, depth: np.ndarray,
                 usable: np.ndarray, depth_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move each target pixel's vote to its residual-corrected correspondence: p takes the vote (label, weight)
    of q = round(p + flow(p)) where ``ok`` and q is ``usable`` (valid, not mixed) with depth within
    ``depth_tol`` of p's ``depth`` (p without depth: any usable q). Elsewhere p keeps its own vote.

    label, weight: (H, W) one key's geometric votes; returns (label, weight, moved (H, W) bool).
    """
    H, W = label.shape
    gx = np.arange(W, dtype=np.float32)[None, :]
    gy = np.arange(H, dtype=np.float32)[:, None]
    qx = np.floor(gx + flow[..., 0] + 0.5).astype(np.int64)
    qy = np.floor(gy + flow[..., 1] + 0.5).astype(np.int64)
    inb = (qx >= 0) & (qx < W) & (qy >= 0) & (qy < H)
    q = np.where(inb, qy * W + qx, 0)
    zq = depth.ravel()[q]
    same = np.where(depth > 0, np.abs(zq - depth) <= np.float32(depth_tol) * depth, True)
    move = ok & inb & usable.ravel()[q] & same & (weight.ravel()[q] > 0)
    lab = np.where(move, label.ravel()[q], label)
    w = np.where(move, weight.ravel()[q], weight)
    return lab, w, move


__all__ = ["FB_TOL", "FLOW_SCALE", "HOLE_VOTE_FACTOR", "MAX_RESIDUAL", "MIXED_RANGE", "fill_depth", "gather_votes",
           "key_map", "mixed_pixels", "residual_flow", "to_gray"]
