"""Key-frame planning (``ctem plan-keyframes``): the fewest frames to annotate so that label propagation
would label at least a given share of every frame's valid-depth pixels.

Geometry only, no labels: for every pair of frames (t, k) within the propagation window, the pixels of t
(on a regular sample grid) that are *visible* in k are predicted exactly as :mod:`ctem.labels.propagate`
decides it (same projection, same relative depth test against k's depth with its small holes filled). A
set of key frames S then gives frame t the coverage ``|union of its visible samples over the keys that
propagation would pick for t (select_keys)| / |valid samples of t|``, 1 for a key frame itself (a key is
assumed annotated in full). The plan is a greedy set cover: repeatedly add the frame that most increases
``sum_t min(coverage_t, goal)`` until every frame reaches the goal, then drop keys that have become
redundant (latest first). The same model scores the usual alternative, a key every N frames, for comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem import __version__
from ctem.console import track
from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.io.atomic import check_overwrite
from ctem.io.layout import Collection, Trial
from ctem.io.recording import Recording
from ctem.io.schema import read_json, write_json
from ctem.labels.propagate import (
    HOLE_RADIUS,
    PropagationParams,
    check_pose_smoothing,
    fill_holes,
    project_to_key,
    residual_step,
    resolve_time_offset,
    select_keys,
    trial_poses,
)

SCHEMA = "keyframe_plan"
PLAN_NAME = "keyframe_plan.json"
SAMPLES = 8000
"""Default number of sample pixels per frame (the grid stride follows from the image size)."""


def sample_stride(height: int, width: int, samples: int = SAMPLES) -> int:
    """Grid stride giving about ``samples`` sample pixels in a ``height`` x ``width`` frame (at least 1)."""
    return max(1, int(round(np.sqrt(height * width / samples))))


def sample_camera(camera: PinholeCamera, stride: int) -> tuple[PinholeCamera, int]:
    """The camera of the sample grid (pixel (j, i) = full pixel (o + stride j, o + stride i)) and offset o."""
    o = stride // 2
    K = camera.K.copy()
    K[0, 0] /= stride
    K[1, 1] /= stride
    K[0, 2] = (K[0, 2] - o) / stride
    K[1, 2] = (K[1, 2] - o) / stride
    w = len(range(o, camera.width, stride))
    h = len(range(o, camera.height, stride))
    return PinholeCamera(K, w, h), o


@dataclass
class VisibilityModel:
    """Predicted visibility of every frame's valid samples in every frame within ``window``.

    ``valid[t]``: number of valid samples of frame t; ``bits[(t, k)]``: packed bool (valid samples of t
    visible in k).
    """

    num_frames: int
    window: int
    max_keys: int
    valid: np.ndarray
    bits: dict[tuple[int, int], np.ndarray]

    def coverage(self, t: int, keys: Sequence[int]) -> float:
        """Predicted coverage of frame t when ``keys`` (sorted) are annotated."""
        chosen = select_keys(t, keys, self.window, self.max_keys)
        if chosen == [t] or self.valid[t] == 0:
            return 1.0
        if not chosen:
            return 0.0
        acc = self.bits[(t, chosen[0])]
        for k in chosen[1:]:
            acc = acc | self.bits[(t, k)]
        return int(np.bitwise_count(acc).sum()) / int(self.valid[t])

    def coverages(self, keys: Sequence[int]) -> np.ndarray:
        """(N,) predicted coverage of every frame."""
        keys = sorted(keys)
        return np.array([self.coverage(t, keys) for t in range(self.num_frames)])


def build_model(
    rec: Recording, poses: np.ndarray, params: PropagationParams, stride: int, description: str = "visibility"
) -> VisibilityModel:
    """Predict pairwise visibility for a recording with camera poses (N, 4, 4)."""
    n = rec.num_frames
    cam, o = sample_camera(rec.camera, stride)
    radius = max(1, int(round(HOLE_RADIUS * rec.camera.width)))
    depth, key_depth = [], []
    for i in track(range(n), f"{description}: depth"):
        d = rec.depth(i)
        depth.append(d[o::stride, o::stride].copy())
        key_depth.append(fill_holes(d, radius)[o::stride, o::stride].ravel().copy())
    jj, ii = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
    samples = []
    for i in range(n):
        ok = depth[i] > 0
        samples.append((depth[i][ok], jj[ok], ii[ok]))
    valid = np.array([len(s[0]) for s in samples], np.int64)
    bits: dict[tuple[int, int], np.ndarray] = {}
    inv = np.linalg.inv(poses)
    for t in track(range(n), f"{description}: pairs"):
        z, u, v = samples[t]
        for k in range(max(0, t - params.window), min(n, t + params.window + 1)):
            if k == t:
                continue
            zk, idx, inside = project_to_key(z, u, v, cam, inv[k] @ poses[t])
            vis = inside & (residual_step(zk, key_depth[k][idx], params.depth_tol) < 3)
            bits[(t, k)] = np.packbits(vis)
    return VisibilityModel(n, params.window, params.max_keys, valid, bits)


def greedy_plan(model: VisibilityModel, goal: float) -> list[int]:
    """The fewest keys (greedily) that give every frame at least ``goal`` predicted coverage."""
    n = model.num_frames
    keys: list[int] = []
    cov = np.zeros(n)
    for t in range(n):
        cov[t] = model.coverage(t, keys)
    while np.any(cov < goal):
        best, best_gain, best_cov = None, -np.inf, None
        unmet = np.flatnonzero(cov < goal)
        cands = sorted({c for t in unmet for c in range(max(0, t - model.window), min(n, t + model.window + 1))}
                       - set(keys))
        for c in cands:
            trial_keys = sorted(keys + [c])
            lo, hi = max(0, c - model.window), min(n, c + model.window + 1)
            new = np.array([model.coverage(t, trial_keys) for t in range(lo, hi)])
            gain = float(np.minimum(new, goal).sum() - np.minimum(cov[lo:hi], goal).sum())
            if gain > best_gain + 1e-12:
                best, best_gain, best_cov = c, gain, (lo, hi, new)
        if best is None:  # cannot happen: a frame as its own key has coverage 1
            raise CtemError("key-frame planning found no frame that raises the coverage")
        keys = sorted(keys + [best])
        lo, hi, new = best_cov
        cov[lo:hi] = new
    for c in sorted(keys, reverse=True):  # drop keys the others have made redundant
        rest = [k for k in keys if k != c]
        if rest and np.all(model.coverages(rest) >= goal):
            keys = rest
    return keys


def every_nth(num_frames: int, every: int) -> list[int]:
    """Key frames 0, N, 2N, ... (the layout of ``ctem synth --key-every``)."""
    return list(range(0, num_frames, every))


def _plan_trial(trial: Trial, goal: float, params: PropagationParams, stride: int | None, compare_every: int,
                time_offset: float | str | None, pose_smoothing: float) -> dict[str, Any]:
    with Recording(trial.recording_path) as rec:
        offset, source = resolve_time_offset(rec, time_offset)
        poses = trial_poses(trial, rec, offset, pose_smoothing)
        H, W = rec.shape
        s = sample_stride(H, W) if stride is None else int(stride)
        try:
            model = build_model(rec, poses, params, s, f"plan {trial.id}")
        except CtemError as e:
            raise CtemError(f"trial {trial.id}: {e}") from None
    keys = greedy_plan(model, goal)
    cov = model.coverages(keys)
    base_keys = every_nth(model.num_frames, compare_every)
    base = model.coverages(base_keys)
    return {
        "version": 1,
        "trial": trial.id,
        "ctem_version": __version__,
        "parameters": {"coverage": goal, "window": params.window, "max_keys": params.max_keys,
                       "depth_tol": params.depth_tol, "stride": s, "time_offset": offset,
                       "time_offset_source": source, "pose_smoothing": pose_smoothing},
        "num_frames": model.num_frames,
        "key_frames": keys,
        "predicted": {"min_coverage": round(float(cov.min()), 6), "mean_coverage": round(float(cov.mean()), 6)},
        "frames": [{"frame": t, "is_key": t in keys, "coverage": round(float(c), 6)} for t, c in enumerate(cov)],
        "baseline": {
            "every": compare_every,
            "key_frames": base_keys,
            "min_coverage": round(float(base.min()), 6),
            "mean_coverage": round(float(base.mean()), 6),
            "frames_below_goal": int(np.count_nonzero(base < goal)),
        },
    }


def plan_keyframes(
    root: Path | str,
    trials: Sequence[str] | None = None,
    coverage: float = 0.95,
    window: int = 20,
    max_keys: int = 2,
    depth_tol: float = 0.03,
    stride: int | None = None,
    compare_every: int = 10,
    time_offset: float | str | None = None,
    pose_smoothing: float = 0.2,
    write: bool = True,
    overwrite: bool = False,
) -> list[dict[str, Any]]:
    """Plan key frames for every (named) trial; write ``trials/<t>/keyframe_plan.json`` unless ``write`` is
    false. Returns the plans (see the ``keyframe_plan`` schema)."""
    if not 0.0 < coverage <= 1.0:
        raise CtemError(f"--coverage must lie in (0, 1], got {coverage}")
    if compare_every < 1:
        raise CtemError(f"--compare-every must be at least 1, got {compare_every}")
    if stride is not None and stride < 1:
        raise CtemError(f"--stride must be at least 1, got {stride}")
    params = PropagationParams(int(window), int(max_keys), float(depth_tol))
    params.check()
    check_pose_smoothing(pose_smoothing)
    coll = Collection.open(root)
    chosen = coll.trials(list(trials) if trials else None)
    if write:
        for trial in chosen:
            check_overwrite(trial.dir / PLAN_NAME, overwrite)
    plans = []
    for trial in chosen:
        plan = _plan_trial(trial, float(coverage), params, stride, int(compare_every), time_offset,
                           float(pose_smoothing))
        if write:
            write_json(trial.dir / PLAN_NAME, plan, SCHEMA)
        plans.append(plan)
    return plans


def read_plan(trial: Trial) -> dict[str, Any]:
    """A trial's ``keyframe_plan.json``, validated."""
    return read_json(trial.dir / PLAN_NAME, SCHEMA)
