"""One key's votes for the pixels of a target: move them into the key (inverse warping), test that the key
sees the same surface there (the depth test), and weigh the vote (distance, depth residual, holes, edges)."""

from __future__ import annotations

import cv2
import numpy as np

from ctem.geometry.camera import PinholeCamera
from ctem.labels.propagation.keys import FLAG_EDGE, FLAG_FILLED, FLAG_UNLABELLED, KeyFrame

TIME_DECAY = 0.005
"""Vote weight lost per frame of distance to the key (0.95 at 10 frames, 0.90 at 20)."""
TIME_WEIGHT_FLOOR = 0.05
"""The time weight never falls below this, however far the key."""
DEPTH_DECAY = 0.3
"""Vote weight lost where the depth residual is in the last third of the tolerance (half of it in the middle
third, none in the first)."""
EDGE_FACTOR = 0.6
"""Vote weight factor for a key pixel on an edge of its annotation."""
HOLE_FACTOR = 0.7
"""Vote weight factor where the key has no depth of its own (tested against its interpolated depth)."""
STEP_HIDDEN = 3
"""The residual step of a pixel that the key does not see (occluded, occluding, no key depth, outside)."""

FAR = -1e4
"""A key position outside any image (negative), given where a point has none."""
_OFFSET = 16.0  # the cast to int truncates toward zero: shifted by this, it is a floor for x > -16


def pixel_homography(camera: PinholeCamera, T_key_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M = K R K^-1`` (3, 3) and ``m = K t`` (3,) as float64: a target pixel (u, v) at depth z maps to the
    homogeneous key pixel ``z * M @ (u, v, 1) + m`` whose third entry is the key's z-depth."""
    K = camera.K
    R = T_key_target[:3, :3]
    t = T_key_target[:3, 3]
    return K @ R @ np.linalg.inv(K), K @ t


def project_to_key(
    z: np.ndarray, u: np.ndarray, v: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move target pixels into the key camera.

    z: target z-depth, any shape S broadcastable with u and v (e.g. (h, W) with u (1, W), v (h, 1), or all
    (n,)). Returns (z_key (S,) float32 predicted z-depth in the key, idx (S,) int32 flat index of the nearest
    key pixel (0 where outside), inside (S,) bool: the point projects into the key image). Points behind the
    key camera may count as inside; the visibility test rejects them (their depth cannot agree).
    """
    M, m = pixel_homography(camera, T_key_target)
    # rows 0 and 1 shifted by (OFFSET + 0.5) times row 2: they give u + OFFSET + 0.5 and v + OFFSET + 0.5
    M[:2] += (_OFFSET + 0.5) * M[2]
    m[:2] += (_OFFSET + 0.5) * m[2]
    M = M.astype(np.float32)
    m = m.astype(np.float32)
    W, H = camera.width, camera.height
    z = np.asarray(z, np.float32)
    zk = (M[2, 0] * u + (M[2, 1] * v + M[2, 2])) * z
    zk += m[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = np.float32(1.0) / zk
        uk = (M[0, 0] * u + (M[0, 1] * v + M[0, 2])) * z
        uk += m[0]
        uk *= inv
        vk = (M[1, 0] * u + (M[1, 1] * v + M[1, 2])) * z
        vk += m[1]
        vk *= inv
        inside = (uk >= _OFFSET) & (uk < W + _OFFSET) & (vk >= _OFFSET) & (vk < H + _OFFSET)
        ui = uk.astype(np.int32)  # int32 halves the traffic of int64: an image has fewer than 2^31 pixels
        idx = vk.astype(np.int32)
    idx *= W
    idx += ui
    idx -= int(_OFFSET) * (W + 1)
    idx *= inside
    return zk, idx, inside


def residual_step(z_key: np.ndarray, key_depth_at: np.ndarray, depth_tol: float) -> np.ndarray:
    """The visibility test, graded: (S,) uint8 ``min(floor(3 r), 3)`` with r = |z_key - d| / (depth_tol * d),
    d the key's own depth at the pixel (0 = none, which gives 3). 0-2: visible (residual in the first, second,
    last third of the tolerance); ``STEP_HIDDEN`` (3): not visible (occluded, occluding, or no key depth)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r3 = np.abs(z_key - key_depth_at)
        r3 /= key_depth_at * np.float32(depth_tol / 3.0)
        np.fmin(r3, np.float32(STEP_HIDDEN), out=r3)
        return r3.astype(np.uint8)


def visibility(
    z_key: np.ndarray, idx: np.ndarray, inside: np.ndarray, key_depth: np.ndarray, depth_tol: float
) -> np.ndarray:
    """(S,) bool: visible in the key, i.e. inside its image and agreeing with its depth ``key_depth`` (H*W,)
    within ``depth_tol`` times that depth (see :func:`residual_step`)."""
    return inside & (residual_step(z_key, key_depth[idx], depth_tol) < STEP_HIDDEN)


def time_weight(distance: int | np.ndarray) -> np.ndarray | float:
    """Confidence factor of a vote from a key ``distance`` frames away."""
    return np.maximum(1.0 - TIME_DECAY * np.abs(distance), TIME_WEIGHT_FLOOR)


def vote_table(distance: int) -> np.ndarray:
    """(256,) float32 vote weights by ``flags + step`` (see :class:`KeyFrame`; entries from 32 on unused), for a
    key ``distance`` frames away; 0 for unlabelled key pixels and hidden steps."""
    lut = np.zeros(256, np.float32)
    wt = float(time_weight(distance))
    for flags in range(0, 2 * FLAG_UNLABELLED, FLAG_EDGE):  # every combination of the three flags
        if flags & FLAG_UNLABELLED:
            continue
        for step in range(STEP_HIDDEN):
            w = wt * (1.0 - DEPTH_DECAY * step / 2.0)
            w *= EDGE_FACTOR if flags & FLAG_EDGE else 1.0
            w *= HOLE_FACTOR if flags & FLAG_FILLED else 1.0
            lut[flags + step] = w
    return lut


def key_coordinates(z: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                             np.ndarray]:
    """Where each target pixel's point lies in the key: (z_key, x, y), each (H, W) float32 for the target
    z-depth ``z`` (H, W): its z-depth in the key and its key pixel coordinates (pixel centres at integers); x, y
    NaN where the point has no depth or is not in front of the key."""
    H, W = z.shape
    M, m = (a.astype(np.float32) for a in pixel_homography(camera, T_key_target))
    u = np.arange(W, dtype=np.float32)[None, :]
    v = np.arange(H, dtype=np.float32)[:, None]
    z = np.asarray(z, np.float32)
    p = []
    for i in range(3):  # float32: pixel coordinates to 1e-4 px for images up to 10^4 px
        q = (M[i, 0] * u + (M[i, 1] * v + M[i, 2])) * z
        q += m[i]
        p.append(q)
    with np.errstate(divide="ignore", invalid="ignore"):
        front = (z > 0) & (p[2] > np.float32(1e-6))
        inv = np.where(front, np.float32(1.0) / p[2], np.float32(np.nan))
        p[0] *= inv
        p[1] *= inv
    return p[2], p[0], p[1]


def votes_at(z_key: np.ndarray, x: np.ndarray, y: np.ndarray, key: KeyFrame, distance: int,
             depth_tol: float | np.ndarray, untested: np.ndarray | None = None,
             key_depth_at: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One key's votes for points at key pixel coordinates (x, y) (float32, any shape S, NaN = none) with
    predicted key depth ``z_key``: the nearest key pixel's label and the weight of its depth test, as
    :func:`warp_votes` (``depth_tol`` a number or one per point). ``untested`` (bool, shape S): points that pass
    the depth test where the key pixel's depth is itself filled (``FLAG_FILLED``: no measurement to test against).

    The key's label, depth and flags are looked up by one nearest-neighbour ``cv2.remap`` each (pixel centres at
    integers: the nearest pixel is the rounded position, a tie at exactly half a pixel going to the even one); a
    point outside the key, or without a position, meets the border's depth 0 and gets no vote. ``key_depth_at``
    (shape S): the key's depth looked up so already (by :func:`~ctem.labels.propagation.residual.
    refine_correspondence`), then used as it is."""
    H, W = key.label.shape
    shape = np.shape(x)
    x2 = np.array(x, np.float32).reshape(-1, shape[-1] if len(shape) else 1)  # a copy: NaN patched below
    x2 = cv2.patchNaNs(x2, FAR)  # far outside on every platform (how a NaN rounds is the CPU's choice)
    y2 = np.ascontiguousarray(y, np.float32).reshape(x2.shape)

    def at(img: np.ndarray) -> np.ndarray:
        return cv2.remap(img, x2, y2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0).reshape(shape)

    depth_at = at(key.depth.reshape(H, W)) if key_depth_at is None else key_depth_at
    step = residual_step(z_key, depth_at, depth_tol)  # depth 0 (none, outside): hidden
    flags = at(key.flags.reshape(H, W))
    if untested is not None:
        step[untested & ((flags & FLAG_FILLED) > 0)] = 0
    step += flags
    return at(key.label_flat.reshape(H, W)), cv2.LUT(step, vote_table(distance))


def warp_votes(
    z: np.ndarray, u: np.ndarray, v: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray, key: KeyFrame,
    distance: int, depth_tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """One key's votes for target pixels: (label (S,) uint8, meaningless where the weight is 0; weight (S,)
    float32, 0 = no vote)."""
    zk, idx, inside = project_to_key(z, u, v, camera, T_key_target)
    step = residual_step(zk, key.depth[idx], depth_tol)  # outside: idx 0, but masked just below
    step |= (~inside).view(np.uint8) * np.uint8(STEP_HIDDEN)
    step += key.flags[idx]
    return key.label_flat[idx], cv2.LUT(step, vote_table(distance))


__all__ = ["DEPTH_DECAY", "EDGE_FACTOR", "FAR", "HOLE_FACTOR", "STEP_HIDDEN", "TIME_DECAY", "TIME_WEIGHT_FLOOR",
           "key_coordinates", "pixel_homography", "project_to_key", "residual_step", "time_weight", "visibility",
           "vote_table", "votes_at", "warp_votes"]
