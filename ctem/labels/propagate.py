"""Label propagation (``ctem propagate-labels``): full label maps for every frame of a trial from a few
annotated key frames, through 3D.

Method (inverse warping). For every pixel of a target frame with valid depth: back-project it with the
target's depth, move it into each of the nearest key frames (up to ``max_keys`` within ``window`` frames,
the nearest before and the nearest after first), project it there and round to the nearest key pixel. The
key accepts the pixel only when its own depth there agrees with the predicted depth within a relative
tolerance (``|z_pred - z_key| <= depth_tol * z_key``): a surface hidden in the key (by a rock, say) fails
the test and gets no label from that key, instead of the occluder's. Each accepting key casts a vote of
weight ``q = w_time * w_depth * w_hole * w_edge``:

* ``w_time = 1 - TIME_DECAY * d`` for a key ``d`` frames away (0.95 at 10 frames);
* ``w_depth = 1 - DEPTH_DECAY * step / 2`` where ``step`` = 0, 1, 2 is the third of the tolerance that the
  residual ``|z_pred - z_key| / (depth_tol * z_key)`` falls in (graded in steps: confidence maps stay a few
  flat levels, which PNG stores small and fast);
* ``w_hole = HOLE_FACTOR`` where the key has no depth of its own at that pixel and the test used its depth
  interpolated from around the hole (small holes only, see :func:`fill_holes`), else 1;
* ``w_edge = EDGE_FACTOR`` when the key pixel lies on an edge of its annotation (a 4-neighbour has another
  label), else 1: a pixel next to a class boundary may belong to either side.

Fusion: per pixel, a key's vote counts ``q * priority`` with ``priority = 1 / (1 + d / PRIORITY_SCALE)``
(where keys disagree, the nearer one prevails); the class of largest summed vote wins. Its confidence is
``agreement * max(q of its votes)`` with ``agreement`` = its vote / all votes (1 where the keys agree);
where keys disagree and the winner leads the runner-up by less than ``CONTEST_MARGIN`` of all votes the
pixel is unresolved (255, confidence 0). Confidence is quantised to steps of ``1 / CONFIDENCE_LEVELS``.
Key frames keep their annotation byte for byte (confidence 1 where labelled, 0 where not). Target pixels
without valid depth stay 255, unless ``fill="splat"``: then the labelled key pixels with valid depth are
forward-projected (splatted, nearest pixel) into the target, a z-buffer keeps the nearest point per target
pixel, and the no-depth pixels it reaches get its label with confidence ``SPLAT_FACTOR * w_time * w_edge``.

Poses: ``T_world_camera`` of every frame from the recording's mocap at the frame stamps plus the clock
offset (the recording's, or ``time_offset``), denoised by a local quadratic fit over +-``pose_smoothing``
seconds (:mod:`ctem.labels.poses`: mocap jitter of 0.1 degree is more than a pixel at 540x960). Memory:
only the key frames in use are cached; targets are streamed. Outputs per trial (``labels/``,
``confidence/``, ``propagation.json``) are built in a temporary folder inside the trial and swapped in at
the end; on any error nothing changes.
"""

from __future__ import annotations

import bisect
import contextlib
import multiprocessing
import os
import shutil
import time
import uuid
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ctem import __version__
from ctem.console import make_progress, warn
from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.io.atomic import check_overwrite
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, write_confidence, write_label
from ctem.io.layout import Collection, Trial, frame_name
from ctem.io.recording import Recording
from ctem.io.schema import read_json, write_json
from ctem.labels.poses import smoothed_camera_poses

SCHEMA = "propagation"
REPORT_NAME = "propagation.json"
OUTPUTS = ("labels", "confidence", REPORT_NAME)
FILLS = ("none", "splat")

TIME_DECAY = 0.005
"""Vote weight lost per frame of distance to the key (0.95 at 10 frames, 0.90 at 20)."""
PRIORITY_SCALE = 5.0
"""Where keys disagree, a key d frames away counts 1 / (1 + d / PRIORITY_SCALE): the nearer key prevails."""
DEPTH_DECAY = 0.3
"""Vote weight lost where the depth residual is in the last third of the tolerance (half of it in the middle
third, none in the first)."""
EDGE_FACTOR = 0.6
"""Vote weight factor for a key pixel on an edge of its annotation."""
HOLE_FACTOR = 0.7
"""Vote weight factor where the key has no depth of its own (tested against its interpolated depth)."""
HOLE_RADIUS = 0.02
"""Radius of the key-hole interpolation, as a share of the image width."""
HOLE_SUPPORT = 0.25
"""Least share of valid pixels in the interpolation window for a key hole to be filled."""
SPLAT_FACTOR = 0.5
"""Confidence factor of labels filled by splatting into pixels without depth."""
CONTEST_MARGIN = 0.1
"""Disagreeing keys whose winner leads by less than this share of the total weight leave the pixel 255."""
CONFIDENCE_LEVELS = 20
"""Confidence is quantised to multiples of 1 / CONFIDENCE_LEVELS (compact, fast confidence PNGs)."""
CONFIDENCE_PNG_LEVEL = 1
"""zlib level of confidence PNGs: level 6 takes twice the time for files a quarter smaller."""
_BLOCK_ROWS = 48  # rows per processing block: keeps the working arrays in cache


# --- parameters ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PropagationParams:
    """window: largest key distance in frames; max_keys: keys per target; depth_tol: relative depth
    tolerance of the visibility test; fill: ``"none"`` or ``"splat"``."""

    window: int = 20
    max_keys: int = 2
    depth_tol: float = 0.03
    fill: str = "none"

    def check(self) -> None:
        if self.window < 1:
            raise CtemError(f"--window must be at least 1 frame, got {self.window}")
        if self.max_keys < 1:
            raise CtemError(f"--max-keys must be at least 1, got {self.max_keys}")
        if not 0.0 < self.depth_tol < 1.0:
            raise CtemError(f"--depth-tol is a relative tolerance in (0, 1), got {self.depth_tol}")
        if self.fill not in FILLS:
            raise CtemError(f"--fill must be one of {', '.join(FILLS)}, got {self.fill!r}")


def resolve_time_offset(recording: Recording, value: float | str | None) -> tuple[float, str]:
    """The clock offset (s, mocap = camera + offset) to use for ``recording``, and where it came from.

    ``None`` means the recording's own ``clock_offset``; a number (or its text) overrides it.
    """
    if value is None:
        return float(recording.info.clock_offset), "recording"
    if isinstance(value, str) and value.strip().lower() == "auto":  # ctem estimate-clock-offset, not stored
        from ctem.labels.clock import estimate_clock_offset

        return estimate_clock_offset(recording).offset, "estimated"
    try:
        offset = float(value)
    except (TypeError, ValueError):
        raise CtemError(f"--time-offset {value!r}: expected seconds (a number)") from None
    if not np.isfinite(offset):
        raise CtemError(f"--time-offset {value!r}: must be finite")
    return offset, "option"


# --- key frames ------------------------------------------------------------------------------------------
def select_keys(target: int, keys: Sequence[int], window: int, max_keys: int) -> list[int]:
    """The key frames that label ``target``: sorted list (``[target]`` for a key frame itself).

    ``keys`` sorted ascending. Candidates lie within ``window`` frames; the nearest before and the nearest
    after are taken first (``max_keys`` = 1: the nearer of the two, the earlier on a tie), then the nearest
    remaining ones, up to ``max_keys``.
    """
    i = bisect.bisect_left(keys, target)
    if i < len(keys) and keys[i] == target:
        return [target]
    lo = bisect.bisect_left(keys, target - window)
    hi = bisect.bisect_right(keys, target + window)
    before = list(keys[lo:i])[::-1]  # nearest first
    after = list(keys[i:hi])
    firsts = ([before[0]] if before else []) + ([after[0]] if after else [])
    firsts.sort(key=lambda k: (abs(k - target), k))
    chosen = firsts[:max_keys]
    rest = sorted(before[1:] + after[1:] + firsts[max_keys:], key=lambda k: (abs(k - target), k))
    chosen += rest[: max_keys - len(chosen)]
    return sorted(chosen)


def time_weight(distance: int | np.ndarray) -> np.ndarray | float:
    """Confidence factor of a vote from a key ``distance`` frames away."""
    return np.maximum(1.0 - TIME_DECAY * np.abs(distance), 0.05)


def key_priority(distance: int) -> float:
    """How strongly a key ``distance`` frames away counts when keys disagree: 1 / (1 + d / PRIORITY_SCALE)."""
    return 1.0 / (1.0 + abs(distance) / PRIORITY_SCALE)


def label_edges(label: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour of another value."""
    e = np.zeros(label.shape, bool)
    dv = label[1:] != label[:-1]
    dh = label[:, 1:] != label[:, :-1]
    e[1:] |= dv
    e[:-1] |= dv
    e[:, 1:] |= dh
    e[:, :-1] |= dh
    return e


def fill_holes(depth: np.ndarray, radius: int) -> np.ndarray:
    """(H, W) float32 depth with its holes (0) filled where the surroundings allow, 0 elsewhere.

    Inverse depth (linear in the pixel coordinates on a plane) is averaged over the valid pixels of a
    symmetric tent window of half-width ``2 * radius`` (normalised convolution: exact for planes when the
    valid pixels lie symmetrically around the hole); holes with less than ``HOLE_SUPPORT`` valid pixels in
    the window stay 0. Valid pixels keep their depth.
    """
    valid = depth > 0
    inv = np.where(valid, np.float32(1.0) / np.where(valid, depth, np.float32(1.0)), np.float32(0.0))
    w = valid.astype(np.float32)
    k = (2 * radius + 1, 2 * radius + 1)
    num, den = inv, w
    for _ in range(2):  # box twice = tent
        num = cv2.boxFilter(num, -1, k, borderType=cv2.BORDER_CONSTANT)
        den = cv2.boxFilter(den, -1, k, borderType=cv2.BORDER_CONSTANT)
    ok = ~valid & (den >= HOLE_SUPPORT) & (num > 0)
    out = depth.astype(np.float32, copy=True)
    out[ok] = den[ok] / num[ok]
    return out


FLAG_EDGE, FLAG_FILLED, FLAG_UNLABELLED = 4, 8, 16
"""Key pixel flags (times 4, so that ``flags + residual step`` indexes :func:`vote_table`)."""


@dataclass
class KeyFrame:
    """An annotated key frame, ready for lookups (flat arrays of H*W pixels): ``label_flat`` uint8,
    ``depth`` float32 metres with small holes filled (0 = none), ``flags`` uint8 (FLAG_EDGE: a 4-neighbour
    has another label; FLAG_FILLED: the depth was interpolated; FLAG_UNLABELLED: annotation 255), and
    ``T_world_camera`` (4, 4). ``label`` is the (H, W) annotation itself."""

    index: int
    label: np.ndarray
    label_flat: np.ndarray
    depth: np.ndarray
    flags: np.ndarray
    T_world_camera: np.ndarray

    @classmethod
    def build(cls, index: int, label: np.ndarray, depth: np.ndarray, T_world_camera: np.ndarray) -> KeyFrame:
        depth = np.ascontiguousarray(depth, np.float32)
        filled = fill_holes(depth, max(1, int(round(HOLE_RADIUS * depth.shape[1]))))
        flags = np.zeros(label.shape, np.uint8)
        flags[label_edges(label)] |= FLAG_EDGE
        flags[(depth <= 0) & (filled > 0)] |= FLAG_FILLED
        flags[label == 255] |= FLAG_UNLABELLED
        return cls(index, label, label.ravel().copy(), filled.ravel(), flags.ravel(),
                   np.asarray(T_world_camera, np.float64))


# --- warping ---------------------------------------------------------------------------------------------
def _pixel_homography(camera: PinholeCamera, T_key_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M = K R K^-1`` (3, 3) and ``m = K t`` (3,) as float64: a target pixel (u, v) at depth z maps to the
    homogeneous key pixel ``z * M @ (u, v, 1) + m`` whose third entry is the key's z-depth."""
    K = camera.K
    R = T_key_target[:3, :3]
    t = T_key_target[:3, 3]
    return K @ R @ np.linalg.inv(K), K @ t


_OFFSET = 16.0  # the cast to int truncates toward zero: shifted by this, it is a floor for x > -16


def project_to_key(
    z: np.ndarray, u: np.ndarray, v: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move target pixels into the key camera.

    z: target z-depth, any shape S broadcastable with u and v (e.g. (h, W) with u (1, W), v (h, 1), or all
    (n,)). Returns (z_key (S,) float32 predicted z-depth in the key, idx (S,) int64 flat index of the nearest
    key pixel (0 where outside), inside (S,) bool: the point projects into the key image). Points behind the
    key camera may count as inside; the visibility test rejects them (their depth cannot agree).
    """
    M, m = _pixel_homography(camera, T_key_target)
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
        ui = uk.astype(np.int64)
        idx = vk.astype(np.int64)
    idx *= W
    idx += ui
    idx -= int(_OFFSET) * (W + 1)
    idx *= inside
    return zk, idx, inside


def residual_step(z_key: np.ndarray, key_depth_at: np.ndarray, depth_tol: float) -> np.ndarray:
    """The visibility test, graded: (S,) uint8 ``min(floor(3 r), 3)`` with r = |z_key - d| / (depth_tol * d),
    d the key's own depth at the pixel (0 = none, which gives 3). 0-2: visible (residual in the first, second,
    last third of the tolerance); 3: not visible (occluded, occluding, or no key depth)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r3 = np.abs(z_key - key_depth_at)
        r3 /= key_depth_at * np.float32(depth_tol / 3.0)
        np.fmin(r3, np.float32(3.0), out=r3)
        return r3.astype(np.uint8)


def visibility(
    z_key: np.ndarray, idx: np.ndarray, inside: np.ndarray, key_depth: np.ndarray, depth_tol: float
) -> np.ndarray:
    """(S,) bool: visible in the key, i.e. inside its image and agreeing with its depth ``key_depth`` (H*W,)
    within ``depth_tol`` times that depth (see :func:`residual_step`)."""
    return inside & (residual_step(z_key, key_depth[idx], depth_tol) < 3)


def vote_table(distance: int) -> np.ndarray:
    """(256,) float32 vote weights by ``flags + step`` (see :class:`KeyFrame`; entries from 32 on unused), for a
    key ``distance`` frames away."""
    lut = np.zeros(256, np.float32)
    wt = float(time_weight(distance))
    for flags in range(8):
        edge, filled, unlabelled = flags & 1, flags & 2, flags & 4
        if unlabelled:
            continue
        for step in range(3):
            w = wt * (1.0 - DEPTH_DECAY * step / 2.0)
            w *= EDGE_FACTOR if edge else 1.0
            w *= HOLE_FACTOR if filled else 1.0
            lut[flags * 4 + step] = w
    return lut


def warp_votes(
    z: np.ndarray, u: np.ndarray, v: np.ndarray, camera: PinholeCamera, T_key_target: np.ndarray, key: KeyFrame,
    distance: int, depth_tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """One key's votes for target pixels: (label (S,) uint8, meaningless where the weight is 0; weight (S,)
    float32, 0 = no vote)."""
    zk, idx, inside = project_to_key(z, u, v, camera, T_key_target)
    step = residual_step(zk, key.depth[idx], depth_tol)  # outside: idx 0, but masked just below
    step |= (~inside).view(np.uint8) * np.uint8(3)
    step += key.flags[idx]
    return key.label_flat[idx], cv2.LUT(step, vote_table(distance))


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


def splat_keys(
    keys: Sequence[KeyFrame], target: int, T_world_target: np.ndarray, camera: PinholeCamera, holes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Forward-splat labelled key points into target pixels without depth, with a z-buffer.

    Every labelled key pixel with measured depth is moved into the target camera and rounded to the nearest
    pixel; among the points landing on one of the ``holes`` ((H*W,) bool), the nearest to the target camera
    wins. Returns (label (H*W,) uint8, 255 where nothing landed; confidence (H*W,) float32).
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


_CONFIDENCE_BYTES = np.round(np.arange(CONFIDENCE_LEVELS + 1) * 255.0 / CONFIDENCE_LEVELS).astype(np.uint8)


def confidence_bytes(conf: np.ndarray) -> np.ndarray:
    """Confidence in [0, 1] (any shape, float32) -> uint8 as stored in confidence PNGs (round(255 c)),
    quantised to multiples of 1 / CONFIDENCE_LEVELS."""
    k = np.clip(conf, 0.0, 1.0) * np.float32(CONFIDENCE_LEVELS)
    k += np.float32(0.5)
    return _CONFIDENCE_BYTES[k.astype(np.uint8)]


@dataclass
class FrameResult:
    """A propagated frame: ``label`` (H, W) uint8 (255 = unknown), ``confidence`` (H, W) uint8 (0-255 =
    [0, 1], as stored) and its statistics."""

    label: np.ndarray
    confidence: np.ndarray
    keys: list[int]
    coverage: float
    contested: float
    filled: float
    mean_confidence: float

    def stats(self, frame: int, is_key: bool) -> dict[str, Any]:
        return {
            "frame": int(frame),
            "is_key": bool(is_key),
            "keys": [int(k) for k in self.keys],
            "coverage": round(float(self.coverage), 6),
            "contested": round(float(self.contested), 6),
            "filled": round(float(self.filled), 6),
            "mean_confidence": round(float(self.mean_confidence), 6),
        }


def _frame_stats(label: np.ndarray, conf: np.ndarray, valid: np.ndarray, contested_n: int, filled_n: int,
                 keys: list[int]) -> FrameResult:
    labelled = label != 255
    n_valid = int(np.count_nonzero(valid))
    n_lab = int(np.count_nonzero(labelled))
    cov = np.count_nonzero(labelled & valid) / n_valid if n_valid else 0.0
    mean_conf = float(conf.sum(dtype=np.int64)) / (255.0 * n_lab) if n_lab else 0.0  # unlabelled pixels are 0
    return FrameResult(label, conf, keys, cov, contested_n / n_valid if n_valid else 0.0,
                       filled_n / label.size, mean_conf)


def propagate_frame(
    depth: np.ndarray, T_world_target: np.ndarray, target: int, keys: Sequence[KeyFrame], camera: PinholeCamera,
    params: PropagationParams,
) -> FrameResult:
    """Labels of one target frame from its key frames.

    depth: (H, W) float32 target z-depth (0 = invalid); T_world_target (4, 4); keys: the selected key frames
    (a key frame itself: ``[its KeyFrame]``, returned unchanged; none: everything unknown).
    """
    H, W = camera.height, camera.width
    valid = depth > 0
    if len(keys) == 1 and keys[0].index == target:
        label = keys[0].label
        conf = np.where(label != 255, np.uint8(255), np.uint8(0))
        return _frame_stats(label, conf, valid, 0, 0, [target])
    label = np.full((H, W), 255, np.uint8)
    conf = np.zeros((H, W), np.uint8)
    contested_n = 0
    if keys:
        T_key_target = [np.linalg.inv(k.T_world_camera) @ T_world_target for k in keys]
        u = np.arange(W, dtype=np.float32)[None, :]
        for r0 in range(0, H, _BLOCK_ROWS):
            r1 = min(H, r0 + _BLOCK_ROWS)
            v = np.arange(r0, r1, dtype=np.float32)[:, None]
            z = depth[r0:r1]
            labs, ws = [], []
            for key, T in zip(keys, T_key_target, strict=True):
                lab, w = warp_votes(z, u, v, camera, T, key, target - key.index, params.depth_tol)
                labs.append(lab)
                ws.append(w)
            lab, c, contested = fuse_votes(labs, ws, [key_priority(target - k.index) for k in keys])
            invalid = ~valid[r0:r1]
            lab[invalid] = 255
            c[invalid] = 0.0
            label[r0:r1] = lab
            conf[r0:r1] = confidence_bytes(c)
            contested_n += int(np.count_nonzero(contested)) - int(np.count_nonzero(contested & invalid))
    filled_n = 0
    if params.fill == "splat" and keys:
        s_lab, s_conf = splat_keys(keys, target, T_world_target, camera, ~valid.ravel())
        hit = s_lab != 255
        label.ravel()[hit] = s_lab[hit]
        conf.ravel()[hit] = confidence_bytes(s_conf[hit])
        filled_n = int(np.count_nonzero(hit))
    return _frame_stats(label, conf, valid, contested_n, filled_n, [k.index for k in keys])


# --- trials ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialPlan:
    """Everything a worker needs to propagate a range of frames of one trial (picklable)."""

    trial_id: str
    trial_dir: str
    recording: str
    build_dir: str
    keys: tuple[int, ...]
    poses: np.ndarray  # (N, 4, 4) T_world_camera
    params: PropagationParams
    classes_path: str


def _where(plan: TrialPlan, frame: int) -> str:
    return f"trial {plan.trial_id}, frame {frame}"


def load_key(plan: TrialPlan, rec: Recording, classes: ClassMap, k: int) -> KeyFrame:
    """Read key frame ``k``: its annotation (checked against the frame size and class map) and depth."""
    path = Path(plan.trial_dir) / "annotations" / f"{frame_name(k)}.png"
    try:
        label = read_label(path, rec.shape, classes)
        depth = rec.depth(k)
    except CtemError as e:
        raise CtemError(f"{_where(plan, k)} (key frame): {e}") from None
    if not np.any(depth > 0):
        raise CtemError(f"{_where(plan, k)} (key frame): {rec.path}: /camera/depth[{k}] has no valid pixel "
                        f"(missing depth frame?)")
    return KeyFrame.build(k, label, depth, plan.poses[k])


def _read_target_depth(plan: TrialPlan, rec: Recording, i: int) -> np.ndarray:
    try:
        depth = rec.depth(i)
    except CtemError as e:
        raise CtemError(f"{_where(plan, i)}: {e}") from None
    if not np.any(depth > 0):
        raise CtemError(f"{_where(plan, i)}: {rec.path}: /camera/depth[{i}] has no valid pixel (missing depth frame?)")
    return depth


def propagate_frames(plan: TrialPlan, frames: Sequence[int]) -> list[dict[str, Any]]:
    """Propagate ``frames`` (ascending) of a trial; write their PNGs into the build folder; return their stats.

    Only the key frames the current target needs are kept in memory.
    """
    classes = ClassMap.load(plan.classes_path)
    build = Path(plan.build_dir)
    key_set = set(plan.keys)
    cache: dict[int, KeyFrame] = {}
    out = []
    with Recording(plan.recording) as rec:
        for i in frames:
            chosen = select_keys(i, plan.keys, plan.params.window, plan.params.max_keys)
            for k in list(cache):
                if k not in chosen:
                    del cache[k]
            for k in chosen:
                if k not in cache:
                    cache[k] = load_key(plan, rec, classes, k)
            depth = _read_target_depth(plan, rec, i)
            res = propagate_frame(depth, plan.poses[i], i, [cache[k] for k in chosen], rec.camera, plan.params)
            write_label(build / "labels" / f"{frame_name(i)}.png", res.label)
            write_confidence(build / "confidence" / f"{frame_name(i)}.png", res.confidence, CONFIDENCE_PNG_LEVEL)
            out.append(res.stats(i, i in key_set))
    return out


def _check_annotations(trial: Trial, rec: Recording, classes: ClassMap) -> list[int]:
    keys = trial.frames_in("annotations")
    if not keys:
        raise CtemError(f"trial {trial.id}: no annotations ({trial.folder('annotations')}/<frame>.png): annotate "
                        f"a few key frames first (ctem plan-keyframes proposes which)")
    for k in keys:
        path = trial.frame_path("annotations", k)
        if k >= rec.num_frames:
            raise CtemError(f"trial {trial.id}, frame {k}: {path} names a frame the recording does not have "
                            f"(it has {rec.num_frames} frames)")
        try:
            read_label(path, rec.shape, classes)
        except CtemError as e:
            raise CtemError(f"trial {trial.id}, frame {k} (key frame): {e}") from None
    return keys


def check_pose_smoothing(pose_smoothing: float) -> None:
    if not (np.isfinite(pose_smoothing) and 0.0 <= pose_smoothing <= 1.0):
        raise CtemError(f"--pose-smoothing must lie in [0, 1] s, got {pose_smoothing}")


def trial_poses(trial: Trial, rec: Recording, time_offset: float, pose_smoothing: float) -> np.ndarray:
    """(N, 4, 4) camera poses of every frame (mocap denoised over +-pose_smoothing s); errors name the trial."""
    check_pose_smoothing(pose_smoothing)
    try:
        return smoothed_camera_poses(rec, clock_offset=time_offset, half_window=pose_smoothing)
    except CtemError as e:
        raise CtemError(f"trial {trial.id}: {e}") from None


@contextlib.contextmanager
def swap_outputs(trial_dir: Path, names: Sequence[str], overwrite: bool) -> Iterator[Path]:
    """Yield a build folder inside ``trial_dir``; on success its entries ``names`` replace those of the trial.

    Refuses (before anything is written) when an output exists and ``overwrite`` is false. On error the
    build folder is removed and the trial is left as it was; if a rename fails half way, the old outputs
    are put back.
    """
    for name in names:
        check_overwrite(trial_dir / name, overwrite)
    build = trial_dir / f".propagation.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    build.mkdir()
    try:
        yield build
        olds: list[tuple[Path, Path]] = []
        done: list[Path] = []
        try:
            for name in names:
                final = trial_dir / name
                if final.exists():
                    old = build / f".old-{name}"
                    os.replace(final, old)
                    olds.append((old, final))
            for name in names:
                os.replace(build / name, trial_dir / name)
                done.append(trial_dir / name)
        except BaseException:
            for path in done:
                _remove(path)
            for old, final in olds:
                os.replace(old, final)
            raise
    finally:
        shutil.rmtree(build, ignore_errors=True)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()


def _chunks(n: int, parts: int) -> list[range]:
    parts = max(1, min(parts, n))
    bounds = np.linspace(0, n, parts + 1).round().astype(int)
    return [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawned, not forked: a child forked after the parent's thread pools (OpenMP, OpenCV) have run can hang;
    # recordings are opened inside the workers, never inherited
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _summary(frames: list[dict[str, Any]], keys: list[int]) -> dict[str, Any]:
    targets = [f for f in frames if not f["is_key"]]
    cov = [f["coverage"] for f in targets]
    return {
        "frames": len(frames),
        "key_frames": len(keys),
        "targets": len(targets),
        "targets_without_keys": sum(1 for f in targets if not f["keys"]),
        "mean_coverage": round(float(np.mean(cov)), 6) if cov else 0.0,
        "min_coverage": round(float(np.min(cov)), 6) if cov else 0.0,
        "mean_contested": round(float(np.mean([f["contested"] for f in targets])), 6) if targets else 0.0,
        "mean_confidence": round(float(np.mean([f["mean_confidence"] for f in targets])), 6) if targets else 0.0,
    }


def propagate_collection(
    root: Path | str,
    trials: Sequence[str] | None = None,
    window: int = 20,
    max_keys: int = 2,
    depth_tol: float = 0.03,
    fill: str = "none",
    workers: int = 1,
    overwrite: bool = False,
    time_offset: float | str | None = None,
    pose_smoothing: float = 0.2,
) -> dict[str, Any]:
    """Propagate the key-frame annotations of every (named) trial to all its frames.

    Writes ``trials/<t>/labels/``, ``confidence/`` and ``propagation.json`` per trial. Everything is
    checked before any work starts (annotations readable, of the frame size and in the class map; poses for
    every frame; outputs absent unless ``overwrite``). ``time_offset``: clock offset in seconds overriding
    the recordings' (None: each recording's own). ``pose_smoothing``: half-window (s) of the mocap denoising
    (:mod:`ctem.labels.poses`; 0 = plain interpolation). ``workers``: processes (frames of all trials are split
    into contiguous chunks). Returns ``{"trials": [{"trial", "summary", "seconds", "report"}], "seconds"}``.
    """
    params = PropagationParams(int(window), int(max_keys), float(depth_tol), str(fill))
    params.check()
    check_pose_smoothing(pose_smoothing)
    if workers < 1:
        raise CtemError(f"--workers must be at least 1, got {workers}")
    coll = Collection.open(root)
    classes = coll.classes
    plans: list[tuple[Trial, TrialPlan, dict[str, Any]]] = []
    for trial in coll.trials(list(trials) if trials else None):
        for name in OUTPUTS:
            check_overwrite(trial.dir / name, overwrite)
        with Recording(trial.recording_path) as rec:
            keys = _check_annotations(trial, rec, classes)
            offset, source = resolve_time_offset(rec, time_offset)
            poses = trial_poses(trial, rec, offset, pose_smoothing)
            n = rec.num_frames
        header = {
            "version": 1,
            "trial": trial.id,
            "ctem_version": __version__,
            "parameters": {**asdict(params), "time_offset": offset, "time_offset_source": source,
                           "pose_smoothing": pose_smoothing},
            "key_frames": keys,
            "num_frames": n,
        }
        plans.append((trial, TrialPlan(trial.id, str(trial.dir), str(trial.recording_path), "", tuple(keys), poses,
                                       params, str(coll.classes_path)), header))
    t_all = time.perf_counter()
    results = []
    with contextlib.ExitStack() as stack:
        builds = []
        for trial, plan, _header in plans:
            build = stack.enter_context(swap_outputs(trial.dir, OUTPUTS, overwrite))
            (build / "labels").mkdir()
            (build / "confidence").mkdir()
            builds.append(TrialPlan(**{**plan.__dict__, "build_dir": str(build)}))
        jobs = [(b, ch) for b, (_, _, h) in zip(builds, plans, strict=True)
                for ch in _chunks(h["num_frames"], workers * 2 if workers > 1 else 1)]
        total = sum(len(ch) for _, ch in jobs)
        stats: dict[str, list[dict[str, Any]]] = {b.trial_id: [] for b in builds}
        seconds: dict[str, float] = {b.trial_id: 0.0 for b in builds}
        with contextlib.ExitStack() as pool_stack:
            futures = []
            if workers > 1:
                # every job is submitted (and every worker forked) before the progress bar's thread starts
                pool = pool_stack.enter_context(_pool(workers))
                futures = [pool.submit(propagate_frames, b, list(ch)) for b, ch in jobs]
                pool_stack.callback(lambda: [f.cancel() for f in futures])  # on error: drop the jobs not started
            with make_progress() as progress:
                task = progress.add_task("propagate labels", total=total)
                for j, (b, ch) in enumerate(jobs):
                    t0 = time.perf_counter()
                    stats[b.trial_id] += futures[j].result() if futures else propagate_frames(b, list(ch))
                    seconds[b.trial_id] += time.perf_counter() - t0
                    progress.advance(task, len(ch))
        for b, (trial, _, header) in zip(builds, plans, strict=True):
            frames = sorted(stats[b.trial_id], key=lambda f: f["frame"])
            report = {**header, "summary": _summary(frames, header["key_frames"]), "frames": frames}
            write_json(Path(b.build_dir) / REPORT_NAME, report, SCHEMA)
            results.append({"trial": trial.id, "summary": report["summary"], "report": report})
            if report["summary"]["targets_without_keys"]:
                warn(f"trial {trial.id}: {report['summary']['targets_without_keys']} frame(s) have no key frame "
                     f"within {params.window} frames and stay unlabelled (255)")
    elapsed = time.perf_counter() - t_all
    for r in results:
        r["seconds"] = seconds[r["trial"]]
    return {"trials": results, "seconds": elapsed}


def read_report(trial: Trial) -> dict[str, Any]:
    """A trial's ``propagation.json``, validated."""
    return read_json(trial.dir / REPORT_NAME, SCHEMA)
