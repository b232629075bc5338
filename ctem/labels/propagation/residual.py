"""Residual alignment after the geometric warp, and labels for pixels without depth.

Real RGB-D is not the geometry's ideal: depth is registered to colour with a calibration error of a pixel or
more, the streams are exposed a few milliseconds apart while the camera moves, intrinsics and poses carry
errors. The warp through 3D then lands beside the right key pixel, by a pixel or two on a calibrated rig, by
many on an uncalibrated one (7-Scenes: up to 20 px at 20 frames). This module corrects each correspondence
with the images themselves (:func:`refine_correspondence`):

1. The geometric correspondence (target pixel p -> key position g(p), through the target's depth) is the
   initial flow of OpenCV's DIS optical flow from the target image to the key image (ultrafast preset, refined
   down to half resolution by default, ``resolution="full"`` to full). Initialising flow with the geometry,
   rather than aligning the target with the key image warped into it, keeps the flow on real images: the
   warped key is garbled wherever the depth is off at an edge (7-Scenes, 5/10/20 frames: the warped-image
   residual reached agreement 0.926/0.871/0.738, the geometry-initialised flow 0.954/0.913/0.829).
2. One pass of PatchMatch's propagation at full resolution (:func:`neighbour_search`) gives back the
   precision that the half-resolution flow lacks: each pixel may take the key position of one of its 8
   neighbours where that matches its ``SEARCH_WINDOW`` square better. Measured on 7-Scenes (5/10/20 frames,
   the ultrafast preset's iterations): half-resolution flow alone 0.950/0.903/0.797, with the pass
   0.957/0.918/0.822, full-resolution flow alone 0.953/0.908/0.799 at four times the flow's cost; with
   ``DIS_ITERATIONS`` and ``DIS_STRIDE`` the default gives 0.956/0.919/0.824. On the realistic yard (ground
   truth, 270x480) the pass changes the accuracy within 10 frames by -0.02 points (99.70 -> 99.68 %): the
   yard's textures are finer than its registration error.
3. The refined position r(p) is kept only where (a) it is within ``MAX_RESIDUAL`` px of g(p), (b) it matches
   the target better than g(p) does: the grey-level difference summed over a ``SEARCH_WINDOW`` square is lower
   (a photometric test, one flow instead of a forward-backward pair), and (c) it stays on the surface the
   key sees at g(p): the key's depth there is within the depth tolerance of its depth at g(p). So the
   residual only moves a correspondence along a surface; it never crosses an occluding edge, and the depth
   test at r(p) still decides occlusion.

Pixels without depth of their own (holes) are warped with a depth filled from their surroundings
(:func:`fill_depth`, push-pull on inverse depth), refined the same way, tested with ``HOLE_TOL_FACTOR`` times the
depth tolerance (the fill's own error), and vote at ``HOLE_VOTE_FACTOR`` times their weight (``fill="flow"``).

Mixed ("flying") pixels: where a pixel's depth lies between the near and the far surface of its 5x5
neighbourhood, more than ``MIXED_RANGE`` times the depth tolerance from both, it belongs to neither surface:
such pixels get no label, and a key's mixed pixels are not used (:func:`mixed_pixels`).
"""

from __future__ import annotations

import cv2
import numpy as np

from ctem.labels.propagation.pixels import MIXED_RANGE, fill_depth, mixed_pixels, to_gray
from ctem.labels.propagation.warp import FAR, key_coordinates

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
HOLE_TOL_FACTOR = 3.0
"""The depth test of a pixel without depth of its own admits this many times the depth tolerance: its depth is
filled from the surroundings (:func:`fill_depth`) and carries the fill's error besides the sensor's. Holes of the
frame 15 later transplanted onto measured depth, share of the fills within 1 / 2 / 3 / 4 tolerances (0.03) of the
measured depth: 7-Scenes 0.78 / 0.89 / 0.94 / 0.97, the realistic yard 0.60 / 0.72 / 0.78 / 0.83.
Measured at 1, 2, 3, 4: 7-Scenes coverage at 10 frames 0.803 / 0.808 / 0.812 / 0.813, agreement 0.919 at each (at
20 frames 0.644 / 0.649 / 0.650 / 0.651, agreement 0.824 / 0.823 / 0.823 / 0.822); the realistic yard's hole pixels
within 10 frames of one key, against ground truth: coverage 0.585 at 1, 0.703 at 3, 0.745 at 4, 0.788 with no
depth test, accuracy 99.22 %, 99.06 %, 99.05 %, 99.04 %. An occluder the key sees in front of a hole is still
rejected where it is nearer than the fill by more than three tolerances (9 % at 0.03)."""
HOLE_VOTE_FACTOR = 0.5
"""Vote weight factor for a pixel without depth of its own (its depth filled from the surroundings)."""
SEARCH_RADIUS = 1
"""Neighbours (px) whose key positions :func:`neighbour_search` tries: the 8 around a pixel."""
SEARCH_WINDOW = 3
"""Side (px) of the square over which the grey-level difference is summed, in the search and the photometric
test (3: on 7-Scenes agreement 0.957/0.918 at 5/10 frames, 5: 0.955/0.914; on the yard the same)."""


DIS_ITERATIONS = 8
DIS_STRIDE = 6
"""The residual flow's DIS settings beyond the ultrafast preset (16 iterations, stride 4): the geometry's
initial flow needs fewer. Measured on 7-Scenes at half resolution with the neighbour search (agreement at 5/10/20
frames; DIS alone at 640x480, one thread): preset 0.957/0.918/0.822 in 17.7 ms, 8 and 6 0.956/0.919/0.824 in 8.6
ms, 4 and 8 0.954/0.917/0.829 in 5.9 ms; on the realistic yard within 10 frames 99.682, 99.683 and 99.674 %."""


def _dis(finest_scale: int = 0) -> cv2.DISOpticalFlow:
    """A fresh DIS flow object (ultrafast preset, refined down to ``finest_scale``: 0 = full resolution, 1 = half):
    one reused across calls gives results that depend on the earlier calls (seen: 4 pixels of a frame's confidence
    differed between one and two workers), so every call makes its own."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    dis.setFinestScale(finest_scale)
    dis.setGradientDescentIterations(DIS_ITERATIONS)
    dis.setPatchStride(DIS_STRIDE)
    return dis


def _box_error(target_gray: np.ndarray, sampled: np.ndarray) -> np.ndarray:
    """(H, W) uint16 grey difference between the target and a key sample, summed over a ``SEARCH_WINDOW``
    square."""
    return cv2.boxFilter(cv2.absdiff(target_gray, sampled), cv2.CV_16U, (SEARCH_WINDOW, SEARCH_WINDOW),
                         normalize=False, borderType=cv2.BORDER_REPLICATE)


def neighbour_search(target_gray: np.ndarray, key_gray: np.ndarray, x: np.ndarray, y: np.ndarray,
                     radius: int = SEARCH_RADIUS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pass of PatchMatch's propagation at full resolution: every target pixel p takes the key position
    (x, y)(p + d) of one of its neighbours d in ``[-radius, radius]^2`` (itself included) where the key image
    sampled there matches the target's grey levels around p best, summed over a ``SEARCH_WINDOW`` square (ties
    keep p's own, then the nearer neighbour). The key image is sampled once (bilinear at (x, y)); a candidate's
    error is that sample shifted by d against the target: an image difference and a box sum a candidate.

    x, y: (H, W) float32 key positions of the target pixels. Returns the chosen (x, y), (H, W) float32 each, and
    their error (H, W) uint16."""
    H, W = x.shape
    r = int(radius)
    sampled = cv2.remap(key_gray, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    pad = [cv2.copyMakeBorder(np.ascontiguousarray(a), r, r, r, r, cv2.BORDER_REPLICATE) for a in (sampled, x, y)]
    offsets = sorted(((dx, dy) for dy in range(-r, r + 1) for dx in range(-r, r + 1)),
                     key=lambda o: (abs(o[0]) + abs(o[1]), o[1], o[0]))
    best = _box_error(target_gray, sampled)
    nx, ny = x.copy(), y.copy()
    for dx, dy in offsets[1:]:  # offsets[0] = (0, 0): the pixel's own position
        rows, cols = slice(r + dy, r + dy + H), slice(r + dx, r + dx + W)
        err = _box_error(target_gray, pad[0][rows, cols])
        won = cv2.compare(err, best, cv2.CMP_LT)
        cv2.min(err, best, dst=best)
        cv2.copyTo(pad[1][rows, cols], won, nx)
        cv2.copyTo(pad[2][rows, cols], won, ny)
    return nx, ny, best


POSE_FLOW_SCALE = 2
"""Finest scale of the flow that :func:`refine_pose` fits the pose to (2 = a quarter of the resolution): the pose
needs correspondences, not their last pixel."""
POSE_SAMPLES_ACROSS = 160
"""Points across the frame's width (a grid) that :func:`refine_pose` fits the pose to."""
POSE_RANSAC_POINTS = 3000
"""About this many of the grid's points (every n-th) go into the RANSAC of :func:`refine_pose`; the pose it finds
is then refined (Levenberg-Marquardt) on every point that agrees with it."""
POSE_INLIER_PX = 3.0
"""A correspondence agrees with a pose where the pose projects the point within this many pixels of it."""
POSE_MIN_POINTS = 30
"""Fewer sampled points with depth than this: the pose is kept as it is."""
POSE_PHOTO_GAIN = 0.9
"""The corrected pose is kept only where the key image, sampled where it puts the target's points, differs from
the target by less than this share of the given pose's difference (mean absolute grey level, both slightly
blurred)."""
POSE_FIT_BELOW = 0.6
"""A pose is fitted only where fewer than this share of the points agree with it (:func:`pose_agreement`, on the
residual alignment's own flow: a check that costs nothing). The share on the realistic yard (480x270) 0.99 / 0.94
/ 0.85 / 0.74 / 0.63 at 3 / 6 / 10 / 15 / 20 frames (its poses are right within the calibration error; the flow
errs more with distance), 7-Scenes 0.42 / 0.16 / 0.07 at 5 / 10 / 20, DTTD 0.10 / 0.10 / 0.08."""
POSE_MIN_GAIN = 0.02
"""The corrected pose is kept only where the share of the points agreeing with it exceeds the given pose's by
this much: a pose the images already confirm is not moved by a fit's sub-pixel noise."""


POSE_RETRY_BELOW = 0.1
"""Where the fit keeps nothing and fewer than this share of the points agree with the given pose on its flow (the
pose far off, or that quick flow lost), it is tried once more on a finer flow: DIS's fast preset down to
``POSE_RETRY_SCALE``, from the same geometric start. DTTD imported by the documented commands (frames undistorted),
20 frames from the key: the first fit finds nothing (0.019 of the points agree before and after), the retry moves
0.040 -> 0.191 of them and the agreement 0.762 -> 0.906 (DIS flow: 0.848); the medium preset there 0.898, at a
quarter of the resolution 0.826, from a zero flow 0.792. On the yard a fit runs where about half the points agree
(``POSE_FIT_BELOW``) and never retries."""
POSE_RETRY_SCALE = 1
"""Finest scale of the retry's flow (1 = half the resolution)."""


def refine_pose(target_gray: np.ndarray, key_gray: np.ndarray, depth: np.ndarray, camera,
                T_key_target: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The relative pose corrected by the images: DIS flow from the target to the key initialised with the
    geometric correspondence of ``T_key_target`` (at ``POSE_FLOW_SCALE``), the target's points with depth on a
    grid (``POSE_SAMPLES_ACROSS``), their flow positions in the key, a RANSAC PnP from the given pose. The new pose
    is kept only where more of the correspondences agree with it (``POSE_INLIER_PX``) than with the given one, by
    ``POSE_MIN_GAIN`` of them, and the key image matches the target better where it puts the points
    (``POSE_PHOTO_GAIN``); a given pose that ``POSE_FIT_BELOW`` of the points confirm is not fitted. On a
    well-tracked rig nothing changes; on DTTD (one OptiTrack pose per frame, off by 7-31 px from the images at
    5-20 frames) it brings the warp within a pixel of the flow at 5 and 10 frames.

    target_gray, key_gray: (H, W) uint8; depth: (H, W) float32 the target's usable depth (0 = none); camera: a
    :class:`~ctem.geometry.camera.PinholeCamera`. Returns (T_key_target (4, 4), share of the points agreeing
    with the given pose, share agreeing with the returned one). Where that keeps nothing and fewer than
    ``POSE_RETRY_BELOW`` of the points agreed with the given pose, the fit is tried once more on a finer flow
    (``POSE_RETRY_SCALE``)."""
    H, W = depth.shape
    step = max(1, int(round(W / POSE_SAMPLES_ACROSS)))
    grid = np.zeros((H, W), bool)
    grid[step // 2::step, step // 2::step] = True
    vv, uu = np.nonzero(grid & (depth > 0))
    if len(vv) < POSE_MIN_POINTS:
        return T_key_target, 0.0, 0.0
    _, gx, gy = key_coordinates(depth, camera, T_key_target)
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    init = cv2.patchNaNs(np.dstack([gx - u, gy - v]).astype(np.float32), 0.0)  # the geometry's flow: the start
    points = (uu, vv, init)
    first = _fit_pose(target_gray, key_gray, depth, camera, T_key_target, points,
                      cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, POSE_FLOW_SCALE)
    if first[0] is not T_key_target or first[1] >= POSE_RETRY_BELOW:
        return first
    retry = _fit_pose(target_gray, key_gray, depth, camera, T_key_target, points, cv2.DISOPTICAL_FLOW_PRESET_FAST,
                      POSE_RETRY_SCALE)
    return retry if retry[0] is not T_key_target else first


def _fit_pose(target_gray: np.ndarray, key_gray: np.ndarray, depth: np.ndarray, camera, T_key_target: np.ndarray,
              points: tuple[np.ndarray, np.ndarray, np.ndarray], preset: int,
              scale: int) -> tuple[np.ndarray, float, float]:
    """One fit of :func:`refine_pose` on a DIS flow of ``preset`` down to finest scale ``scale``, started from
    ``points``' initial flow: (uu, vv) the grid's pixels with depth, (H, W, 2) the geometry's flow."""
    uu, vv, init = points
    # the preset's 16 iterations and stride 4: with DIS_ITERATIONS and DIS_STRIDE (40 % faster) DTTD's agreement
    # at 10 / 20 frames fell 0.917 / 0.873 -> 0.906 / 0.780
    dis = cv2.DISOpticalFlow_create(preset)
    dis.setFinestScale(scale)
    flow = dis.calc(target_gray, key_gray, init.copy())  # calc writes into its flow argument
    K = camera.K
    z = depth[vv, uu].astype(np.float64)
    pts = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], 1)
    img = np.stack([uu + flow[vv, uu, 0], vv + flow[vv, uu, 1]], 1).astype(np.float64)

    def agreeing(T: np.ndarray) -> int:
        return int(np.count_nonzero(_agreeing_mask(pts, img, K, T[:3, :3], T[:3, 3])))

    before = agreeing(T_key_target)
    if before >= POSE_FIT_BELOW * len(pts):  # the images confirm the pose
        return T_key_target, before / len(pts), before / len(pts)
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_key_target[:3, :3]))[0]
    tvec = T_key_target[:3, 3].reshape(3, 1).copy()
    # RANSAC on a subsample (POSE_RANSAC_POINTS), then Levenberg-Marquardt on every point that agrees with its pose
    sub = slice(None, None, max(1, len(pts) // POSE_RANSAC_POINTS))
    ok, rvec, tvec, _ = cv2.solvePnPRansac(pts[sub], img[sub], K, None, rvec, tvec, useExtrinsicGuess=True,
                                           iterationsCount=100, reprojectionError=POSE_INLIER_PX,
                                           flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
        return T_key_target, before / len(pts), before / len(pts)
    inl = _agreeing_mask(pts, img, K, cv2.Rodrigues(rvec)[0], tvec.ravel())
    if np.count_nonzero(inl) >= POSE_MIN_POINTS:
        rvec, tvec = cv2.solvePnPRefineLM(pts[inl], img[inl], K, None, rvec, tvec)
    if not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
        return T_key_target, before / len(pts), before / len(pts)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    after = agreeing(T)
    if after <= before + POSE_MIN_GAIN * len(pts) or not _matches_better(target_gray, key_gray, uu, vv, pts, K, T,
                                                                          T_key_target):
        return T_key_target, before / len(pts), before / len(pts)
    return T, before / len(pts), after / len(pts)


def _agreeing_mask(pts: np.ndarray, img: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N,) bool: the points ``pts`` (N, 3) that the pose (R, t) projects within ``POSE_INLIER_PX`` of ``img``
    (N, 2)."""
    p = pts @ R.T + t
    with np.errstate(divide="ignore", invalid="ignore"):
        q = p[:, :2] / p[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        return (p[:, 2] > 0) & (np.hypot(*(q - img).T) < POSE_INLIER_PX)


def _matches_better(target_gray: np.ndarray, key_gray: np.ndarray, uu: np.ndarray, vv: np.ndarray, pts: np.ndarray,
                    K: np.ndarray, T_new: np.ndarray, T_old: np.ndarray) -> bool:
    """Whether the key image, sampled where ``T_new`` projects the target's points ``pts`` (seen at pixels uu, vv),
    matches the target's grey levels better than where ``T_old`` does, by ``POSE_PHOTO_GAIN``: a flow misled by a
    repetitive texture (stripes alias at a quarter of the resolution) can make a wrong pose agree with more of its
    correspondences, never with the images themselves."""
    t = cv2.GaussianBlur(target_gray, (0, 0), 1.0).astype(np.float32)
    k = cv2.GaussianBlur(key_gray, (0, 0), 1.0)
    H, W = key_gray.shape
    err, inside = [], []
    for T in (T_new, T_old):
        p = pts @ T[:3, :3].T + T[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (p[:, 0] / p[:, 2] * K[0, 0] + K[0, 2]).astype(np.float32)
            y = (p[:, 1] / p[:, 2] * K[1, 1] + K[1, 2]).astype(np.float32)
            inside.append((p[:, 2] > 0) & (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1))
        sampled = cv2.remap(k, cv2.patchNaNs(x[None, :], FAR), cv2.patchNaNs(y[None, :], FAR), cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float32)
        err.append(np.abs(sampled - t[vv, uu]))
    both = inside[0] & inside[1]
    if np.count_nonzero(both) < POSE_MIN_POINTS:
        return False
    return float(err[0][both].mean()) < POSE_PHOTO_GAIN * float(err[1][both].mean())


def pose_agreement(depth: np.ndarray, gx: np.ndarray, gy: np.ndarray, rx: np.ndarray, ry: np.ndarray) -> float:
    """Share of the target's points with depth (on :func:`refine_pose`'s grid) whose flow position (rx, ry) in the
    key lies within ``POSE_INLIER_PX`` of the geometric one (gx, gy): how far the images confirm the pose (1.0
    where there are too few points to tell)."""
    H, W = depth.shape
    step = max(1, int(round(W / POSE_SAMPLES_ACROSS)))
    sl = (slice(step // 2, None, step), slice(step // 2, None, step))
    ok = depth[sl] > 0
    if np.count_nonzero(ok) < POSE_MIN_POINTS:
        return 1.0
    with np.errstate(invalid="ignore"):
        near = np.hypot(rx[sl] - gx[sl], ry[sl] - gy[sl]) < POSE_INLIER_PX
    return float(np.count_nonzero(near & ok)) / float(np.count_nonzero(ok))


def refine_correspondence(target_color: np.ndarray, key_color: np.ndarray, gx: np.ndarray, gy: np.ndarray,
                          key_depth: np.ndarray, depth_tol: float, resolution: str = "half", raw: bool = False,
                          with_depth: bool = False) -> tuple[np.ndarray, ...]:
    """Correct the geometric correspondence of every target pixel by the images (see the module's doc).

    target_color, key_color: (H, W, 3) uint8 RGB or (H, W) uint8 grey (:func:`to_gray`, e.g. a key's, made
    once); gx, gy: (H, W) float32 key pixel coordinates of each target pixel from the geometry (NaN: none);
    key_depth: (H*W,) float32 the key's depth (0 = none); resolution: of the flow, "half" or "full". Returns
    (x, y, moved): the corrected coordinates (the geometric ones where not moved; NaN where none) and (H, W)
    bool where corrected; with ``raw``, also the flow's own positions (rx, ry) before the checks; with
    ``with_depth``, last, the key's depth at the nearest key pixel of (x, y) (H, W) float32, 0 where none: the
    lookup of :func:`~ctem.labels.propagation.warp.votes_at`, made here from the two this test makes anyway.
    """
    H, W = gx.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    init = np.empty((H, W, 2), np.float32)
    np.subtract(gx, u, out=init[..., 0])
    np.subtract(gy, v, out=init[..., 1])
    init = cv2.patchNaNs(init, 0.0)  # no geometry: the flow starts from zero
    sx = cv2.patchNaNs(gx.astype(np.float32), FAR)  # a sample far outside: the border value, never "better"
    sy = cv2.patchNaNs(gy.astype(np.float32), FAR)
    tg = target_color if target_color.ndim == 2 else to_gray(target_color)
    kg = key_color if key_color.ndim == 2 else to_gray(key_color)
    flow = _dis(0 if resolution == "full" else 1).calc(tg, kg, init)
    rx, ry, err_r = neighbour_search(tg, kg, flow[..., 0] + u, flow[..., 1] + v)
    err_g = _box_error(tg, cv2.remap(kg, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
    kd = key_depth.reshape(H, W)
    # the key's depth at both positions, 0 outside the key: a position outside is never moved to
    at_r = cv2.remap(kd, rx, ry, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    at_g = cv2.remap(kd, sx, sy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    moved = cv2.magnitude(rx - sx, ry - sy) <= np.float32(MAX_RESIDUAL)
    moved &= err_r < err_g
    moved &= at_g > 0
    # the same surface (at_r > 0 follows: the tolerance is below 1)
    moved &= np.abs(at_r - at_g) <= np.float32(depth_tol) * at_g
    out = [np.where(moved, rx, gx), np.where(moved, ry, gy), moved]
    if raw:
        out += [rx, ry]
    if with_depth:
        out.append(np.where(moved, at_r, at_g))
    return tuple(out)


__all__ = ["CONFIRMED_TOL_FACTOR", "DIS_ITERATIONS", "DIS_STRIDE", "HOLE_TOL_FACTOR", "HOLE_VOTE_FACTOR",
           "MAX_RESIDUAL", "MIXED_RANGE", "POSE_FIT_BELOW", "POSE_FLOW_SCALE", "POSE_INLIER_PX", "POSE_MIN_GAIN",
           "POSE_MIN_POINTS", "POSE_PHOTO_GAIN", "POSE_RANSAC_POINTS", "POSE_RETRY_BELOW", "POSE_RETRY_SCALE",
           "POSE_SAMPLES_ACROSS", "SEARCH_RADIUS",
           "SEARCH_WINDOW", "fill_depth", "mixed_pixels", "neighbour_search", "pose_agreement", "refine_correspondence",
           "refine_pose", "to_gray"]
