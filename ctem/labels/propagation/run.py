"""Propagation of a collection: checks everything first, reads the poses, splits the frames of every trial into
chunks for worker processes, writes ``labels/``, ``confidence/`` and ``propagation.json`` per trial (built in a
folder inside the trial and swapped in at the end: on any error nothing changes) and returns the reports."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ctem import __version__
from ctem.errors import CtemError
from ctem.interrupts import deferred
from ctem.io.atomic import check_overwrite, swap_entries
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, write_confidence, write_label
from ctem.io.layout import Collection, Trial, frame_name
from ctem.io.recording import Recording
from ctem.io.schema import read_json, write_json
from ctem.io.trial_lock import reading_trials
from ctem.labels.clock import estimate_clock_offset
from ctem.labels.poses import choose_half_window, smoothed_camera_poses
from ctem.labels.propagation.frame import FrameResult, propagate_frame
from ctem.labels.propagation.keys import KeyFrame, select_keys
from ctem.labels.propagation.params import AUTO, PropagationParams, time_offset_value
from ctem.parallel import Task, resolve_cluster, run_tasks
from ctem.stage import Report, not_in_json

log = logging.getLogger(__name__)

SCHEMA = "propagation"
REPORT_NAME = "propagation.json"
OUTPUTS = ("labels", "confidence", REPORT_NAME)
BUILD_TAG = "propagation"
"""The build folder inside the trial: ``.propagation.tmp-PID-RANDOM``."""
CONFIDENCE_PNG_LEVEL = 1
"""zlib level of confidence PNGs: level 6 takes twice the time for files a quarter smaller."""


# --- poses -----------------------------------------------------------------------------------------------
def resolve_time_offset(recording: Recording, value: float | str | None) -> tuple[float, str]:
    """The clock offset (s, mocap = camera + offset) to use for ``recording``, and where it came from.

    ``None`` means the recording's own ``clock_offset``; a number (or its text) overrides it; ``"auto"``
    estimates it (:func:`ctem.labels.clock.estimate_clock_offset`, not stored).
    """
    value = time_offset_value("time_offset", value)
    if value is None:
        return float(recording.info.clock_offset), "recording"
    if value == AUTO:
        return estimate_clock_offset(recording).offset, "estimated"
    return float(value), "option"


def resolve_pose_smoothing(rec: Recording, value: float | str, time_offset: float) -> tuple[float, str]:
    """The half-window (s) to denoise ``rec``'s poses with, and where it came from: ``"option"`` (a number) or
    ``"auto"`` (chosen from the pose stream, :func:`ctem.labels.poses.choose_half_window`)."""
    if value == AUTO:
        return choose_half_window(rec, clock_offset=time_offset)[0], "auto"
    return float(value), "option"


def trial_poses(trial: Trial, rec: Recording, time_offset: float, pose_smoothing: float | str) -> np.ndarray:
    """(N, 4, 4) camera poses of every frame (mocap denoised over +-pose_smoothing s, or the half-window chosen
    by the data for ``"auto"``); errors name the trial."""
    try:
        if pose_smoothing == AUTO:
            pose_smoothing = resolve_pose_smoothing(rec, pose_smoothing, time_offset)[0]
        return smoothed_camera_poses(rec, clock_offset=time_offset, half_window=float(pose_smoothing))
    except CtemError as e:
        raise CtemError(f"trial {trial.id}: {e}") from None


# --- the frames of a trial (in a worker) --------------------------------------------------------------------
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
    color = _read_color(plan, rec, k) if plan.params.residual_align else None
    return KeyFrame.build(k, label, depth, plan.poses[k], color=color,
                          depth_tol=plan.params.depth_tol if plan.params.reject_mixed else None,
                          fill_all=plan.params.fill == "flow" and plan.params.residual_align)


def _read_color(plan: TrialPlan, rec: Recording, i: int) -> np.ndarray:
    try:
        return rec.color(i)
    except CtemError as e:
        raise CtemError(f"{_where(plan, i)}: {e}") from None


def _read_target_depth(plan: TrialPlan, rec: Recording, i: int) -> np.ndarray:
    try:
        depth = rec.depth(i)
    except CtemError as e:
        raise CtemError(f"{_where(plan, i)}: {e}") from None
    if not np.any(depth > 0):
        raise CtemError(f"{_where(plan, i)}: {rec.path}: /camera/depth[{i}] has no valid pixel (missing depth frame?)")
    return depth


@contextlib.contextmanager
def _opencv_threads(n: int):
    """OpenCV's own thread pool at ``n`` threads for the block, then as it was."""
    old = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(old)


def propagate_frames(plan: TrialPlan, frames: Sequence[int]) -> list[dict[str, Any]]:
    """Propagate ``frames`` (ascending) of a trial; write their PNGs into the build folder; return their stats.

    ``params.threads`` threads compute that many frames side by side (NumPy and OpenCV work without the
    interpreter lock), one more frame queued for the first of them that finishes, and one I/O thread reads the
    targets ahead (depth and colour) and writes the PNGs of those done: HDF5's decompression and PNG's
    compression run without the lock too. Each frame's result depends on
    its keys alone, so the files and their bytes are those of one thread doing everything in order. Only the key
    frames the frames in progress need are kept in memory. With more than one thread OpenCV's own pool is held at
    one thread for the run (its threads would spin beside ours: 10 % more CPU a target at 960x540; the same bytes).
    """
    classes = ClassMap.load(plan.classes_path)
    build = Path(plan.build_dir)
    key_set = set(plan.keys)
    threads = max(1, int(plan.params.threads))
    cache: dict[int, KeyFrame] = {}
    out = []
    with (Recording(plan.recording) as rec, _opencv_threads(1) if threads > 1 else contextlib.nullcontext(),
          ThreadPoolExecutor(1, thread_name_prefix="ctem-propagation-io") as io,
          ThreadPoolExecutor(threads, thread_name_prefix="ctem-propagation") as pool):

        def read(i: int) -> tuple[np.ndarray, np.ndarray | None]:
            depth = _read_target_depth(plan, rec, i)
            color = _read_color(plan, rec, i) if plan.params.residual_align and i not in key_set else None
            return depth, color

        def write(i: int, res: FrameResult) -> None:
            write_label(build / "labels" / f"{frame_name(i)}.png", res.label)
            write_confidence(build / "confidence" / f"{frame_name(i)}.png", res.confidence, CONFIDENCE_PNG_LEVEL)

        ahead = threads + 1  # one frame queued beyond those in progress: a thread that finishes takes it at once
        reads = deque(io.submit(read, i) for i in frames[:ahead])
        running: deque[tuple[int, Future]] = deque()
        written: Future | None = None

        def finish() -> None:
            nonlocal written
            i, job = running.popleft()
            res = job.result()
            if written is not None:
                written.result()
            written = io.submit(write, i, res)
            out.append(res.stats(i, i in key_set))

        for n, i in enumerate(frames):
            chosen = select_keys(i, plan.keys, plan.params.window, plan.params.max_keys)
            for k in list(cache):  # a frame in progress holds its own references to its keys
                if k not in chosen:
                    del cache[k]
            for k in chosen:
                if k not in cache:
                    cache[k] = load_key(plan, rec, classes, k)
            depth, color = reads.popleft().result()
            if n + ahead < len(frames):
                reads.append(io.submit(read, frames[n + ahead]))
            if not build.is_dir():  # the run failed elsewhere and removed its build folder: write nothing more
                raise CtemError(f"{_where(plan, i)}: {build}: the build folder is gone (the run was stopped)")
            running.append((i, pool.submit(propagate_frame, depth, plan.poses[i], i, [cache[k] for k in chosen],
                                           rec.camera, plan.params, target_color=color)))
            if len(running) >= ahead:
                finish()
        while running:
            finish()
        if written is not None:
            written.result()
    return out


# --- reports ---------------------------------------------------------------------------------------------
@dataclass
class TrialPropagationReport(Report):
    """What ``trials/<t>/propagation.json`` holds (schema ``propagation``), and the seconds it took."""

    version: int
    trial: str
    ctem_version: str
    parameters: dict[str, Any]
    key_frames: list[int]
    num_frames: int
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)
    frames: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    seconds: float = not_in_json(0.0)


@dataclass
class PropagationReport(Report):
    """The trials propagated (in order) and the seconds of the whole run."""

    trials: list[TrialPropagationReport]
    seconds: float


def summarise(frames: list[dict[str, Any]], keys: list[int]) -> dict[str, Any]:
    """The ``summary`` of a trial's report from its frames' entries (means over the targets)."""
    targets = [f for f in frames if not f["is_key"]]
    cov = [f["coverage"] for f in targets]
    cov_valid = [f["coverage_valid_depth"] for f in targets]
    return {
        "frames": len(frames),
        "key_frames": len(keys),
        "targets": len(targets),
        "targets_without_keys": sum(1 for f in targets if not f["keys"]),
        "mean_coverage": round(float(np.mean(cov)), 6) if cov else 0.0,
        "min_coverage": round(float(np.min(cov)), 6) if cov else 0.0,
        "mean_coverage_valid_depth": round(float(np.mean(cov_valid)), 6) if cov_valid else 0.0,
        "min_coverage_valid_depth": round(float(np.min(cov_valid)), 6) if cov_valid else 0.0,
        "mean_filled": round(float(np.mean([f["filled"] for f in targets])), 6) if targets else 0.0,
        "mean_contested": round(float(np.mean([f["contested"] for f in targets])), 6) if targets else 0.0,
        "mean_confidence": round(float(np.mean([f["mean_confidence"] for f in targets])), 6) if targets else 0.0,
    }


def read_report(trial: Trial) -> dict[str, Any]:
    """A trial's ``propagation.json``, validated."""
    return read_json(trial.dir / REPORT_NAME, SCHEMA)


# --- a collection ----------------------------------------------------------------------------------------
def check_annotations(trial: Trial, rec: Recording, classes: ClassMap) -> list[int]:
    """The trial's key frames (sorted), every annotation checked (a frame of the recording, its size, the
    class map)."""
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


def _chunks(n: int, parts: int) -> list[range]:
    parts = max(1, min(parts, n))
    bounds = np.linspace(0, n, parts + 1).round().astype(int)
    return [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


CLUSTER_CHUNK_FRAMES = 40
"""Frames per task on a Dask cluster (whose size this process does not know): enough to amortise loading the
key frames, small enough to spread a trial over many workers."""


def _chunk_count(num_frames: int, workers: int, cluster: Any) -> int:
    """How many chunks a trial's frames are split into (the bytes do not depend on it)."""
    if cluster is not None:
        return max(1, -(-num_frames // CLUSTER_CHUNK_FRAMES))
    return workers * 2 if workers > 1 else 1


def _prepare(trial: Trial, params: PropagationParams, classes: ClassMap,
             classes_path: str) -> tuple[TrialPlan, TrialPropagationReport]:
    """The worker plan of a trial and its report without frames (annotations checked, poses of every frame)."""
    with Recording(trial.recording_path) as rec:
        keys = check_annotations(trial, rec, classes)
        offset, source = resolve_time_offset(rec, params.time_offset)
        smoothing, smoothing_source = resolve_pose_smoothing(rec, params.pose_smoothing, offset)
        poses = trial_poses(trial, rec, offset, smoothing)
        n = rec.num_frames
    parameters = {"window": params.window, "max_keys": params.max_keys, "depth_tol": params.depth_tol,
                  "fill": params.fill, "time_offset": offset, "time_offset_source": source,
                  "pose_smoothing": smoothing, "pose_smoothing_source": smoothing_source,
                  "residual_align": params.residual_align, "residual_resolution": params.residual_resolution,
                  "pose_refine": params.pose_refine,
                  "reject_mixed": params.reject_mixed, "complete": params.complete}
    report = TrialPropagationReport(1, trial.id, __version__, parameters, keys, n)
    plan = TrialPlan(trial.id, str(trial.dir), str(trial.recording_path), "", tuple(keys), poses, params, classes_path)
    return plan, report


def propagate_collection(
    root: Path | str,
    *,
    params: PropagationParams | None = None,
    trials: Sequence[str] | None = None,
    overwrite: bool = False,
) -> PropagationReport:
    """Propagate the key-frame annotations of every (named) trial to all its frames.

    Writes ``trials/<t>/labels/``, ``confidence/`` and ``propagation.json`` per trial. Everything is
    checked before any work starts (annotations readable, of the frame size and in the class map; poses for
    every frame; outputs absent unless ``overwrite``). ``params`` (default :class:`PropagationParams`) says how;
    its ``workers`` processes share the frames of all trials, split into contiguous chunks.
    """
    params = params or PropagationParams()
    workers = params.workers
    coll = Collection.open(root)
    classes = coll.classes
    selected = coll.recorded_trials(list(trials) if trials else None, stage="propagate-labels")
    with reading_trials((t.dir for t in selected), "propagate-labels"):
        prepared: list[tuple[Trial, TrialPlan, TrialPropagationReport]] = []
        for trial in selected:
            for name in OUTPUTS:
                check_overwrite(trial.dir / name, overwrite)
            prepared.append((trial, *_prepare(trial, params, classes, str(coll.classes_path))))
        t_all = time.perf_counter()
        with contextlib.ExitStack() as stack:
            builds = []
            with deferred():  # a signal between a build folder's mkdir and the stack's hold on it would leave it
                for trial, plan, _report in prepared:
                    build = stack.enter_context(swap_entries(trial.dir, OUTPUTS, overwrite, BUILD_TAG))
                    (build / "labels").mkdir()
                    (build / "confidence").mkdir()
                    builds.append(dataclasses.replace(plan, build_dir=str(build)))
            cluster = resolve_cluster(params.cluster)
            jobs = [(b, ch) for b, (_, _, r) in zip(builds, prepared, strict=True)
                    for ch in _chunks(r.num_frames, _chunk_count(r.num_frames, workers, cluster))]
            stats: dict[str, list[dict[str, Any]]] = {b.trial_id: [] for b in builds}
            seconds: dict[str, float] = {b.trial_id: 0.0 for b in builds}
            # spawned local processes or Dask workers (never forked: see ctem.parallel); recordings are opened
            # inside the tasks, never inherited; the tasks write into the build folders, renamed at the end
            tasks = [Task(f"trial {b.trial_id}, frames {ch.start}-{ch.stop - 1}", (b, list(ch)), weight=len(ch))
                     for b, ch in jobs]
            t0 = time.perf_counter()
            for (b, _ch), result in zip(jobs, run_tasks(propagate_frames, tasks, workers=workers, cluster=cluster,
                                                        description="propagate labels",
                                                        shared=[b.build_dir for b in builds]), strict=True):
                stats[b.trial_id] += result
                t1 = time.perf_counter()
                seconds[b.trial_id] += t1 - t0
                t0 = t1
            for b in builds:  # temporaries of attempts that died (a worker killed; Dask ran the chunk again)
                for folder in ("labels", "confidence"):
                    for stale in Path(b.build_dir, folder).glob(".*"):
                        stale.unlink(missing_ok=True)
            reports = []
            for b, (trial, _, report) in zip(builds, prepared, strict=True):
                report.frames = sorted(stats[b.trial_id], key=lambda f: f["frame"])
                report.summary = summarise(report.frames, report.key_frames)
                write_json(Path(b.build_dir) / REPORT_NAME, report.to_json(), SCHEMA)
                reports.append(report)
                if report.summary["targets_without_keys"]:
                    log.warning(f"trial {trial.id}: {report.summary['targets_without_keys']} frame(s) have no key "
                                f"frame within {params.window} frames and stay unlabelled (255)")
        elapsed = time.perf_counter() - t_all
        for r in reports:
            r.seconds = seconds[r.trial]
        return PropagationReport(reports, elapsed)


__all__ = ["CONFIDENCE_PNG_LEVEL", "OUTPUTS", "REPORT_NAME", "SCHEMA", "PropagationReport", "TrialPlan",
           "TrialPropagationReport", "check_annotations", "load_key", "propagate_collection", "propagate_frames",
           "read_report", "resolve_pose_smoothing", "resolve_time_offset", "summarise", "trial_poses"]
