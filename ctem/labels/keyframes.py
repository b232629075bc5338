"""Key-frame planning (``ctem plan-keyframes``): the fewest frames to annotate so that label propagation
would label at least a given share of every frame's valid-depth pixels.

Geometry only, no labels: for every pair of frames (t, k) within the propagation window, the pixels of t
(on a regular sample grid) that are *visible* in k are predicted exactly as :mod:`ctem.labels.propagation`
decides it (same projection, same relative depth test against k's depth with its small holes filled). A
set of key frames S then gives frame t the coverage ``|union of its visible samples over the keys that
propagation would pick for t (select_keys)| / |valid samples of t|``, 1 for a key frame itself (a key is
assumed annotated in full). Two plans are made: the exact fewest keys for fusing the nearest key before and
after each frame (:func:`ctem.labels.keyplan.plan_pairs`, a shortest path through pairs of consecutive keys),
and a greedy set cover (repeatedly add the frame that most increases ``sum_t min(coverage_t, goal)`` until
every frame reaches the goal, then drop keys that have become redundant, latest first); the one with fewer
keys is the plan. The same model scores the usual alternative, a key every N frames, for comparison;
where that alternative (its redundant keys dropped) reaches the goal with fewer keys, it is the plan.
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
from ctem.io.atomic import check_overwrite, check_overwrite_appeared
from ctem.io.layout import Collection, Trial
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.labels.keyplan import plan_pairs
from ctem.labels.propagation.keys import fill_holes, hole_radius, select_keys
from ctem.labels.propagation.params import PropagationParams, pose_smoothing_value, time_offset_value
from ctem.labels.propagation.run import resolve_pose_smoothing, resolve_time_offset, trial_poses
from ctem.labels.propagation.warp import project_to_key, visibility
from ctem.parallel import Task, run_tasks
from ctem.stage import Params, Report, param, same_as

SCHEMA = "keyframe_plan"
PLAN_NAME = "keyframe_plan.json"
SAMPLES = 8000
"""Default number of sample pixels per frame (the grid stride follows from the image size)."""


@dataclass(frozen=True)
class KeyframePlanParams(Params):
    """How ``ctem plan-keyframes`` plans; the propagation parameters are those of ``propagate-labels``."""

    coverage: float = param(0.95, "Goal: least predicted labelled share of every frame's valid pixels.", gt=0, le=1)
    window: int = same_as(PropagationParams, "window")
    max_keys: int = same_as(PropagationParams, "max_keys")
    depth_tol: float = same_as(PropagationParams, "depth_tol")
    stride: int | None = param(None, f"Sample grid stride in pixels; default: about {SAMPLES} samples per frame.",
                               ge=1, optional=True)
    compare_every: int = param(10, "Compare with a key every N frames.", ge=1)
    time_offset: float | str | None = same_as(PropagationParams, "time_offset")
    pose_smoothing: float | str = same_as(PropagationParams, "pose_smoothing")
    workers: int = param(1, "Processes (one trial each).", ge=1, record=False)
    cluster: str | None = same_as(PropagationParams, "cluster")

    def cross_check(self) -> None:
        object.__setattr__(self, "time_offset", time_offset_value("time_offset", self.time_offset))
        object.__setattr__(self, "pose_smoothing", pose_smoothing_value("pose_smoothing", self.pose_smoothing))

    def propagation(self) -> PropagationParams:
        """The propagation whose coverage the plan predicts."""
        return PropagationParams(window=self.window, max_keys=self.max_keys, depth_tol=self.depth_tol,
                                 time_offset=self.time_offset, pose_smoothing=self.pose_smoothing)


@dataclass
class KeyframePlan(Report):
    """What ``trials/<t>/keyframe_plan.json`` holds (schema ``keyframe_plan``)."""

    version: int
    trial: str
    ctem_version: str
    parameters: dict[str, Any]
    num_frames: int
    key_frames: list[int]
    predicted: dict[str, float]
    frames: list[dict[str, Any]]
    baseline: dict[str, Any]


@dataclass
class KeyframePlanReport(Report):
    """The plans of the trials, in order."""

    plans: list[KeyframePlan]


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
    rec: Recording, poses: np.ndarray, params: PropagationParams, stride: int, description: str = "visibility",
    progress: bool = True,
) -> VisibilityModel:
    """Predict pairwise visibility for a recording with camera poses (N, 4, 4) (``progress``: with bars).

    The depth test reads the other frame's depth on the same sample grid, coarser than propagation's. That
    under-predicts sloped ground a little, which leaves a margin for the pixels that the prediction does not
    count (the target's depth holes; a plan's goal is the whole frame's in ``tools/bench_effort.py``): tested at
    full resolution, the realistic yard's 6 x 200 frames were planned with 62 keys instead of 64, and the loop
    then drew 75 frames in all instead of 72."""
    n = rec.num_frames
    cam, o = sample_camera(rec.camera, stride)
    radius = hole_radius(rec.camera.width)
    depth, key_depth = [], []
    for i in track(range(n), f"{description}: depth", show=progress):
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
    for t in track(range(n), f"{description}: pairs", show=progress):
        z, u, v = samples[t]
        for k in range(max(0, t - params.window), min(n, t + params.window + 1)):
            if k == t:
                continue
            zk, idx, inside = project_to_key(z, u, v, cam, inv[k] @ poses[t])
            bits[(t, k)] = np.packbits(visibility(zk, idx, inside, key_depth[k], params.depth_tol))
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
    return drop_redundant(model, keys, goal)


def drop_redundant(model: VisibilityModel, keys: Sequence[int], goal: float) -> list[int]:
    """``keys`` without those the others have made redundant (latest first) for ``goal``."""
    keys = sorted(keys)
    for c in sorted(keys, reverse=True):
        rest = [k for k in keys if k != c]
        if rest and np.all(model.coverages(rest) >= goal):
            keys = rest
    return keys


def best_plan(model: VisibilityModel, goal: float, alternatives: Sequence[Sequence[int]] = ()) -> list[int]:
    """The plan with the fewest keys (then the highest least coverage) among the greedy plan, the exact plan for
    two keys per frame (:func:`ctem.labels.keyplan.plan_pairs`) and the alternatives (redundant keys dropped)
    that reach ``goal``: greedy set cover is not optimal (on the realistic yard of ``tools/bench_effort.py`` it
    planned 78 keys for 6 trials of 200 frames where the exact plan needs 64), and the plan should never need
    more keys than a key every N frames where that already suffices."""
    plans = [greedy_plan(model, goal), plan_pairs(model, goal)]
    for alt in alternatives:  # coverages are reported to 6 decimals: a goal given so is met when they round to it
        if alt and np.all(np.round(model.coverages(alt), 6) >= goal):
            plans.append(drop_redundant(model, alt, goal))

    def rank(keys: list[int]) -> tuple[int, float, float]:
        cov = model.coverages(keys)
        return len(keys), -float(cov.min()), -float(cov.mean())

    return min(plans, key=rank)


def every_nth(num_frames: int, every: int) -> list[int]:
    """Key frames 0, N, 2N, ... (the layout of ``ctem synth --key-every``)."""
    return list(range(0, num_frames, every))


def _plan_trial(trial: Trial, params: KeyframePlanParams, progress: bool = True) -> KeyframePlan:
    with Recording(trial.recording_path) as rec:
        offset, source = resolve_time_offset(rec, params.time_offset)
        smoothing = resolve_pose_smoothing(rec, params.pose_smoothing, offset)[0]
        poses = trial_poses(trial, rec, offset, smoothing)
        H, W = rec.shape
        s = sample_stride(H, W) if params.stride is None else int(params.stride)
        try:
            model = build_model(rec, poses, params.propagation(), s, f"plan {trial.id}", progress)
        except CtemError as e:
            raise CtemError(f"trial {trial.id}: {e}") from None
    goal = float(params.coverage)
    base_keys = every_nth(model.num_frames, params.compare_every)
    keys = best_plan(model, goal, [base_keys])
    cov = model.coverages(keys)
    base = model.coverages(base_keys)
    return KeyframePlan(
        version=1,
        trial=trial.id,
        ctem_version=__version__,
        parameters={"coverage": goal, "window": params.window, "max_keys": params.max_keys,
                    "depth_tol": params.depth_tol, "stride": s, "time_offset": offset,
                    "time_offset_source": source, "pose_smoothing": float(smoothing)},
        num_frames=model.num_frames,
        key_frames=keys,
        predicted={"min_coverage": round(float(cov.min()), 6), "mean_coverage": round(float(cov.mean()), 6)},
        frames=[{"frame": t, "is_key": t in keys, "coverage": round(float(c), 6)} for t, c in enumerate(cov)],
        baseline={
            "every": params.compare_every,
            "key_frames": base_keys,
            "min_coverage": round(float(base.min()), 6),
            "mean_coverage": round(float(base.mean()), 6),
            "frames_below_goal": int(np.count_nonzero(base < goal)),
        },
    )


def _last_frame(trial: Trial) -> int:
    with Recording(trial.recording_path) as rec:
        return rec.num_frames - 1


def _plan_task(trial: Trial, params: KeyframePlanParams) -> KeyframePlan:
    """A task: the plan of one trial, without progress bars (the caller shows one for all trials)."""
    return _plan_trial(trial, params, progress=False)


def plan_keyframes(
    root: Path | str,
    *,
    params: KeyframePlanParams | None = None,
    trials: Sequence[str] | None = None,
    write: bool = True,
    overwrite: bool = False,
) -> KeyframePlanReport:
    """Plan key frames for every (named) trial (``params``: default :class:`KeyframePlanParams`); write
    ``trials/<t>/keyframe_plan.json`` unless ``write`` is false."""
    params = params or KeyframePlanParams()
    coll = Collection.open(root)
    chosen = coll.recorded_trials(list(trials) if trials else None, stage="plan-keyframes")
    if write:
        for trial in chosen:
            check_overwrite(trial.dir / PLAN_NAME, overwrite)
    # every trial is planned (in this process, local processes or on a Dask cluster) before any plan is written
    tasks = [Task(f"trial {t.id}, frames 0-{_last_frame(t)}", (t, params)) for t in chosen]
    plans = list(run_tasks(_plan_task, tasks, workers=params.workers, cluster=params.cluster,
                           description="plan key frames", shared=[coll.root] if chosen else ()))
    if write:
        if not overwrite:  # a plan written meanwhile by another command is not replaced
            for trial in chosen:
                check_overwrite_appeared(trial.dir / PLAN_NAME)
        for plan, trial in zip(plans, chosen, strict=True):
            write_json(trial.dir / PLAN_NAME, plan.to_json(), SCHEMA)
    return KeyframePlanReport(plans)


__all__ = ["KeyframePlan", "KeyframePlanParams", "KeyframePlanReport", "VisibilityModel", "best_plan", "build_model",
           "drop_redundant", "every_nth", "greedy_plan", "plan_keyframes", "sample_camera", "sample_stride"]
