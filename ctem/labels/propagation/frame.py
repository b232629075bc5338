"""One target frame labelled from its key frames: votes of every key, block by block of rows, fused, and
(``fill="splat"``) pixels without depth filled; with the frame's statistics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ctem.geometry.camera import PinholeCamera
from ctem.labels.propagation.bias import depth_bias
from ctem.labels.propagation.complete import COMPLETED_CONFIDENCE, complete_labels
from ctem.labels.propagation.fuse import confidence_bytes, fuse_votes, key_priority
from ctem.labels.propagation.keys import KeyFrame
from ctem.labels.propagation.params import PropagationParams
from ctem.labels.propagation.residual import (
    CONFIRMED_TOL_FACTOR,
    HOLE_TOL_FACTOR,
    HOLE_VOTE_FACTOR,
    POSE_FIT_BELOW,
    fill_depth,
    mixed_pixels,
    pose_agreement,
    refine_correspondence,
    refine_pose,
    to_gray,
)
from ctem.labels.propagation.splat import splat_depth, splat_keys
from ctem.labels.propagation.warp import key_coordinates, votes_at, warp_votes

BLOCK_ROWS = 48
"""Rows of a target processed at once: keeps the working arrays in cache."""
TESTED_MIN = 0.5
"""A label whose pixel has depth of its own (depth-tested in the key) has a confidence of at least this (stored
as byte 128 or more)."""
FILLED_MIN, FILLED_MAX = 0.05, 0.45
"""A label of a pixel without depth (``fill="flow"`` or ``"splat"``) has a confidence in this range (stored bytes
13-115): below every depth-tested label's, and below the partial labels' default threshold."""
COMPLETE_FROM_KEY = True
"""``fill="flow"``: a target's holes are completed from the key's measured points (moved into the target, the
nearest per pixel) before the rest is filled from the surroundings."""
DEBIAS = True
"""With residual alignment, the warp's smooth depth bias is estimated and taken out before the depth test
(:func:`~ctem.labels.propagation.bias.depth_bias`, where the measurements are)."""
HOLE_TEST = "key-measured"
"""How a pixel without depth is tested: "key-measured" (its completed depth against the key's, ``HOLE_TOL_FACTOR``
tolerances, where the key measured depth; untested where the key has none either: both depths would be fills) or
"depth" (against the key's depth, measured or filled, everywhere). DTTD at 5 / 10 / 20 frames, agreement (coverage
of the frame): key-measured 0.939 (0.90) / 0.917 (0.87) / 0.873 (0.75), depth 0.939 (0.88) / 0.925 (0.83) / 0.882
(0.72); a third rule, the key's point at the correspondence moved back into the target within 3 px of the pixel,
0.946 (0.78) / 0.935 (0.60) / 0.859 (0.47), was dropped."""


@dataclass
class FrameResult:
    """A propagated frame: ``label`` (H, W) uint8 (255 = unknown), ``confidence`` (H, W) uint8 (0-255 =
    [0, 1], as stored) and its statistics."""

    label: np.ndarray
    confidence: np.ndarray
    keys: list[int]
    coverage: float
    coverage_valid_depth: float
    contested: float
    filled: float
    mean_confidence: float
    completed: float = 0.0

    @classmethod
    def measure(cls, label: np.ndarray, conf: np.ndarray, valid: np.ndarray, contested_n: int,
                keys: list[int]) -> FrameResult:
        """The result with its statistics: coverage = labelled share of all pixels of the frame (what a person
        sees), coverage_valid_depth = labelled share of the pixels with valid depth, contested = ``contested_n``
        of the valid-depth pixels, filled = labelled share of all pixels that have no valid depth (labelled by
        a fill), mean confidence of the labelled pixels."""
        labelled = label != 255
        n_valid = int(np.count_nonzero(valid))
        n_lab = int(np.count_nonzero(labelled))
        n_lab_valid = int(np.count_nonzero(labelled & valid))
        cov_valid = n_lab_valid / n_valid if n_valid else 0.0
        mean_conf = float(conf.sum(dtype=np.int64)) / (255.0 * n_lab) if n_lab else 0.0  # unlabelled pixels are 0
        return cls(label, conf, keys, n_lab / label.size, cov_valid, contested_n / n_valid if n_valid else 0.0,
                   (n_lab - n_lab_valid) / label.size, mean_conf)

    def stats(self, frame: int, is_key: bool) -> dict[str, Any]:
        """The frame's entry of ``propagation.json``."""
        return {
            "frame": int(frame),
            "is_key": bool(is_key),
            "keys": [int(k) for k in self.keys],
            "coverage": round(float(self.coverage), 6),
            "coverage_valid_depth": round(float(self.coverage_valid_depth), 6),
            "contested": round(float(self.contested), 6),
            "filled": round(float(self.filled), 6),
            "mean_confidence": round(float(self.mean_confidence), 6),
            "completed": round(float(self.completed), 6),
        }


def propagate_frame(
    depth: np.ndarray, T_world_target: np.ndarray, target: int, keys: Sequence[KeyFrame], camera: PinholeCamera,
    params: PropagationParams, target_color: np.ndarray | None = None,
) -> FrameResult:
    """Labels of one target frame from its key frames.

    depth: (H, W) float32 target z-depth (0 = invalid); T_world_target (4, 4); keys: the selected key frames
    (a key frame itself: ``[its KeyFrame]``, returned unchanged; none: everything unknown). ``target_color``
    (H, W, 3) RGB and keys built with their colour: residual alignment (``params.residual_align``,
    :mod:`ctem.labels.propagation.residual`). With ``params.reject_mixed``, mixed pixels of the target (a local
    depth range beyond ``MIXED_RANGE`` times the tolerance) get no label; ``fill="flow"`` labels pixels without
    depth.
    """
    H, W = camera.height, camera.width
    valid = depth > 0
    if len(keys) == 1 and keys[0].index == target:
        label = keys[0].label
        conf = np.where(label != 255, np.uint8(255), np.uint8(0))
        return FrameResult.measure(label, conf, valid, 0, [target])
    label = np.full((H, W), 255, np.uint8)
    conf = np.zeros((H, W), np.uint8)
    contested_n = 0
    mixed = mixed_pixels(depth, params.depth_tol) if params.reject_mixed else np.zeros_like(valid)
    usable = valid & ~mixed
    residual = (params.residual_align and target_color is not None and bool(keys)
                and all(k.color is not None for k in keys))
    flow_fill = params.fill == "flow" and residual  # needs the images
    if keys and not residual and not flow_fill:  # the geometric warp alone, block by block (in cache)
        T_key_target = [np.linalg.inv(k.T_world_camera) @ T_world_target for k in keys]
        u = np.arange(W, dtype=np.float32)[None, :]
        for r0 in range(0, H, BLOCK_ROWS):
            r1 = min(H, r0 + BLOCK_ROWS)
            v = np.arange(r0, r1, dtype=np.float32)[:, None]
            z = depth[r0:r1]
            labs, ws = [], []
            for key, T in zip(keys, T_key_target, strict=True):
                lab, w = warp_votes(z, u, v, camera, T, key, target - key.index, params.depth_tol)
                labs.append(lab)
                ws.append(w)
            lab, c, contested = fuse_votes(labs, ws, [key_priority(target - k.index) for k in keys])
            invalid = ~usable[r0:r1]
            lab[invalid] = 255
            c[invalid] = 0.0
            label[r0:r1] = lab
            conf[r0:r1] = confidence_bytes(np.where(lab != 255, np.maximum(c, np.float32(TESTED_MIN)), c))
            contested_n += int(np.count_nonzero(contested)) - int(np.count_nonzero(contested & invalid))
    elif keys:
        lab, c, contested = _aligned_votes(depth, usable, mixed, T_world_target, target, keys, camera, params,
                                           target_color if residual else None)
        label[:] = lab
        conf[:] = confidence_bytes(banded_confidence(lab, c, usable))
        contested_n = int(np.count_nonzero(contested & usable))
    if params.fill == "splat" and keys:
        s_lab, s_conf = splat_keys(keys, target, T_world_target, camera, ~valid.ravel())
        hit = s_lab != 255
        label.ravel()[hit] = s_lab[hit]
        conf.ravel()[hit] = confidence_bytes(np.clip(s_conf[hit], FILLED_MIN, FILLED_MAX))
    done = None
    if params.complete and residual:  # from the image where no key labels (a frame without colour: none)
        done = complete_labels(label, target_color, params.complete)
        conf[done] = confidence_bytes(np.float32(COMPLETED_CONFIDENCE))
    result = FrameResult.measure(label, conf, valid, contested_n, [k.index for k in keys])
    if done is not None:
        result.completed = float(np.count_nonzero(done)) / label.size
    return result


def banded_confidence(label: np.ndarray, conf: np.ndarray, tested: np.ndarray) -> np.ndarray:
    """Confidence that says how a label was obtained: where the target has depth of its own (``tested``) the
    fused confidence, at least ``TESTED_MIN``; elsewhere (a filled depth) within [``FILLED_MIN``, ``FILLED_MAX``];
    0 where unlabelled."""
    lab = label != 255
    out = np.where(tested, np.maximum(conf, np.float32(TESTED_MIN)),
                   np.clip(conf, np.float32(FILLED_MIN), np.float32(FILLED_MAX)))
    return np.where(lab, out, np.float32(0.0)).astype(np.float32)


def _aligned_votes(
    depth: np.ndarray, usable: np.ndarray, mixed: np.ndarray, T_world_target: np.ndarray, target: int,
    keys: Sequence[KeyFrame], camera: PinholeCamera, params: PropagationParams, target_color: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whole-frame votes of every key, warped with the target's depth (holes filled where ``fill="flow"``,
    tested with ``HOLE_TOL_FACTOR`` times the tolerance), each moved by its residual alignment (``target_color``
    given), then fused. Mixed pixels get none."""
    H, W = camera.height, camera.width
    flow_fill = params.fill == "flow" and target_color is not None
    clean = np.where(usable, depth, np.float32(0.0)).astype(np.float32)
    complete = flow_fill and COMPLETE_FROM_KEY  # per key, below
    warp_depth = fill_depth(clean) if flow_fill and not complete else clean
    hole = ~usable & ~mixed & (warp_depth > 0)  # pixels voting with a filled depth
    labs, ws = [], []
    target_gray = None if target_color is None else to_gray(target_color)  # once for every key
    for key in keys:
        T = np.linalg.inv(key.T_world_camera) @ T_world_target
        if complete:
            warp_depth, hole = _completed(clean, usable, mixed, key, T, camera)
        if target_color is None:  # the geometric warp alone, block by block (in cache)
            u = np.arange(W, dtype=np.float32)[None, :]
            lab = np.empty((H, W), np.uint8)
            w = np.empty((H, W), np.float32)
            for r0 in range(0, H, BLOCK_ROWS):
                r1 = min(H, r0 + BLOCK_ROWS)
                v = np.arange(r0, r1, dtype=np.float32)[:, None]
                lab[r0:r1], w[r0:r1] = warp_votes(warp_depth[r0:r1], u, v, camera, T, key, target - key.index,
                                                  params.depth_tol)
        else:
            z_key, gx, gy = key_coordinates(warp_depth, camera, T)
            x, y, moved, rx, ry, d_at = refine_correspondence(target_gray, key.gray, gx, gy, key.depth,
                                                              params.depth_tol, params.residual_resolution, raw=True,
                                                              with_depth=True)
            # the images disagree with the pose: correct it (refine_pose), and warp again with the corrected one
            if params.pose_refine and pose_agreement(clean, gx, gy, rx, ry) < POSE_FIT_BELOW:
                T_fit = refine_pose(target_gray, key.gray, clean, camera, T)[0]
                if T_fit is not T:
                    T = T_fit
                    if complete:
                        warp_depth, hole = _completed(clean, usable, mixed, key, T, camera)
                    z_key, gx, gy = key_coordinates(warp_depth, camera, T)
                    x, y, moved, d_at = refine_correspondence(target_gray, key.gray, gx, gy, key.depth,
                                                              params.depth_tol, params.residual_resolution,
                                                              with_depth=True)
            if DEBIAS:  # the warp's smooth depth bias out of the test (ctem.labels.propagation.bias)
                z_key = z_key * (np.float32(1.0) + depth_bias(z_key, x, y, key.depth.reshape(H, W), usable,
                                                              params.depth_tol, key_depth_at=d_at))
            tol = np.where(moved, np.float32(CONFIRMED_TOL_FACTOR * params.depth_tol), np.float32(params.depth_tol))
            tol[hole] = np.float32(max(HOLE_TOL_FACTOR, CONFIRMED_TOL_FACTOR) * params.depth_tol)  # a filled depth
            # no measured depth on either side: nothing to test
            untested = hole if HOLE_TEST == "key-measured" and hole.any() else None
            lab, w = votes_at(z_key, x, y, key, target - key.index, tol, untested, key_depth_at=d_at)
        w = np.where(usable, w, np.where(hole, w * np.float32(HOLE_VOTE_FACTOR), np.float32(0.0)))
        labs.append(lab)
        ws.append(w.astype(np.float32))
    return fuse_votes(labs, ws, [key_priority(target - k.index) for k in keys])


def _completed(clean: np.ndarray, usable: np.ndarray, mixed: np.ndarray, key: KeyFrame, T_key_target: np.ndarray,
               camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """The target's depth for warping into ``key``: its own usable depth, its holes completed from the key's
    measured points (:func:`~ctem.labels.propagation.splat.splat_depth`), the rest filled from the surroundings;
    and the pixels that vote with a depth not their own."""
    holes = ~usable & ~mixed
    warp_depth = fill_depth(clean + splat_depth(key, np.linalg.inv(T_key_target), camera, holes))
    return warp_depth, holes & (warp_depth > 0)


__all__ = ["BLOCK_ROWS", "DEBIAS", "FILLED_MAX", "FILLED_MIN", "HOLE_TEST", "TESTED_MIN", "FrameResult",
           "banded_confidence", "propagate_frame"]
