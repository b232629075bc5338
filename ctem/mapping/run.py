"""``run_map``: per trial, plan (frames, poses, ground plane, grid; checked before any work), fuse (a task: in
this process, a local pool or on a Dask cluster) into a build folder, then rename every trial's folder into place
once all tasks have finished (a failure leaves nothing written)."""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem import __version__
from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.interrupts import deferred
from ctem.io.atomic import atomic_dir, check_overwrite, prepare_parent
from ctem.io.classes import ClassMap
from ctem.io.layout import Collection, Trial
from ctem.io.recording import Recording
from ctem.io.schema import dumps, validate
from ctem.labels.propagation.residual import mixed_pixels
from ctem.mapping.fuse import Fuser, GridSpec, max_ray_slope
from ctem.mapping.ground import FIT_FRAMES, FIT_STRIDE, Ground, choose_ground
from ctem.mapping.params import MAX_CELLS, MapParams
from ctem.mapping.pictures import draw_pictures
from ctem.mapping.sources import FrameReader, check_predictions_classes, predictions_file, source_frames
from ctem.mapping.write import MAP_FILE, PLY_FILE, PROPERTY_GRIDS, write_map, write_ply
from ctem.parallel import Task, run_tasks
from ctem.properties.assign import frame_poses
from ctem.properties.mixture import mixture
from ctem.properties.table import load_properties
from ctem.stage import ParamError, Report, not_in_json

MIXED_TOLERANCE = 0.03
"""The relative depth tolerance of the mixed-pixel test (propagate-labels' default ``depth_tol``)."""
log = logging.getLogger(__name__)
REPORT_FILE = "map.json"
REPORT_SCHEMA = "map_report"
DEFINITIONS = (
    "per cell: votes_k = sum over the labelled pixels that fell in it of their weight (confidence of propagated "
    "labels, else 1); class_probability = votes / sum(votes); class = arg max (ignore_index without votes); "
    "entropy = -sum p ln p / ln K; height = mean and population std of the map z of every mapped pixel; "
    "frames = frames with a pixel in the cell (observations); N and phi: mean = sum_k p_k mu_k, "
    "variance = sum_k p_k ((mu_k - mean)^2 + sigma_k^2) (eq. 7-9, the law of total variance)"
)


@dataclass(frozen=True)
class TrialPlan:
    """What one trial's task needs, all checked in the calling process (picklable)."""

    trial: Trial
    frames: tuple[int, ...]  #: frames fused, in order
    T_map_camera: np.ndarray  #: (n, 4, 4)
    route: np.ndarray  #: (n, 3) body origins, map frame
    grid: GridSpec
    ground: Ground
    source_frames: int
    without_pose: int
    maps: str | None  #: predictions file


@dataclass
class TrialMapReport(Report):
    """What ``OUT/<trial>/map.json`` holds (schema ``map_report``)."""

    version: int
    trial: str
    collection: str
    source: str
    params: dict[str, Any]
    ground: dict[str, Any]
    grid: dict[str, Any]
    frames: dict[str, int]
    cells: dict[str, int]
    class_cells: dict[str, int]
    height: dict[str, float] | None
    properties: dict[str, Any] | None
    route: dict[str, Any]
    files: list[str]
    path: str = not_in_json("")


@dataclass
class MapReport(Report):
    """The maps written, one per trial, in order, and where."""

    out: str
    source: str
    trials: list[TrialMapReport] = field(default_factory=list)


def _depth_sample(rec: Recording, plan_frames: list[int], T_wc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points of every FIT_STRIDE-th pixel of up to FIT_FRAMES evenly spaced frames, and the mean camera."""
    pick = np.unique(np.linspace(0, len(plan_frames) - 1, min(FIT_FRAMES, len(plan_frames))).round().astype(int))
    rays = rec.camera.rays()[::FIT_STRIDE, ::FIT_STRIDE].reshape(-1, 3)
    pts = []
    for j in pick:
        d = rec.depth(plan_frames[j])[::FIT_STRIDE, ::FIT_STRIDE].ravel().astype(np.float64)
        ok = d > 0
        pc = rays[ok] * d[ok, None]
        pts.append(pc @ T_wc[j, :3, :3].T + T_wc[j, :3, 3])
    return np.concatenate(pts), T_wc[pick, :3, 3].mean(axis=0)


def plan_trial(trial: Trial, classes: ClassMap, params: MapParams, maps: Path | None) -> TrialPlan:
    """Frames, camera poses, ground plane and grid of one trial; a grid over :data:`MAX_CELLS` is a ParamError
    of ``cell``."""
    with Recording(trial.recording_path) as rec:
        frames = source_frames(trial, params.source, rec.shape, rec.num_frames, maps)[:: params.every]
        have, T_wc = frame_poses(rec, frames)
        if not have.any():
            raise CtemError(f"trial {trial.id}: none of its {len(frames)} frames of {params.source} has a mocap pose")
        used = [f for f, h in zip(frames, have, strict=True) if h]
        T_wc = T_wc[have]
        ground = choose_ground(params.ground, rec.mocap_poses, lambda: _depth_sample(rec, used, T_wc))
        T_mc = ground.T_map_world @ T_wc
        T_bc = rec.info.T_body_camera
        route = (T_mc @ invert(T_bc))[:, :3, 3]
        reach = params.max_range * max_ray_slope(rec.camera)
    grid = GridSpec.around(T_mc[:, :2, 3], reach, params.cell)
    if grid.cells > MAX_CELLS:
        raise ParamError("cell", f"of {params.cell:g} m makes a grid of {grid.cells:,} cells for trial {trial.id} "
                                 f"({grid.cols} x {grid.rows} over {grid.cols * params.cell:.1f} x "
                                 f"{grid.rows * params.cell:.1f} m; at most {MAX_CELLS:,})")
    return TrialPlan(trial, tuple(used), T_mc, route, grid, ground, len(frames), int((~have).sum()),
                     None if maps is None else str(maps))


def _dist(v: np.ndarray) -> dict[str, float] | None:
    v = np.asarray(v, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return {"min": round(float(v.min()), 6), "mean": round(float(v.mean()), 6), "max": round(float(v.max()), 6)}


def finish_grids(fused: dict[str, np.ndarray], grid: GridSpec, classes: ClassMap,
                 arrays: dict[str, np.ndarray] | None) -> tuple[GridSpec, dict[str, np.ndarray]]:
    """Crop the fused grids to the observed cells and derive class, probabilities, entropy and properties."""
    seen = fused["points"] > 0
    if not seen.any():
        raise CtemError("no pixel with depth within max_range in any frame")
    rs, cs = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
    r0, r1, c0, c1 = int(rs[0]), int(rs[-1]) + 1, int(cs[0]), int(cs[-1]) + 1
    g = {k: v[r0:r1, c0:c1] for k, v in fused.items()}
    votes = g.pop("votes")
    total = votes.sum(axis=-1)
    voted = total > 0
    k = votes.shape[-1]
    prob = np.zeros_like(votes)
    prob[voted] = votes[voted] / total[voted, None]
    ids = np.asarray(classes.ids, np.uint8)
    cls = np.full(total.shape, classes.ignore_index, np.uint8)
    cls[voted] = ids[prob[voted].argmax(axis=-1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        ent = -np.where(prob > 0, prob * np.log(prob), 0.0).sum(axis=-1) / (np.log(k) if k > 1 else 1.0)
    out = {"class": cls, "class_probability": prob, "vote_weight": total, "entropy": np.where(voted, ent, np.nan),
           **g}
    if arrays is not None:
        for prop in ("N", "phi"):
            mean = np.full(total.shape, np.nan)
            std = np.full(total.shape, np.nan)
            if voted.any():
                mean[voted], std[voted] = mixture(prob[voted], arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"])
            out[f"{prop}_mean"], out[f"{prop}_std"] = mean, std
    return grid.crop(r0, r1, c0, c1), out


def _report_params(params: MapParams) -> dict[str, Any]:
    p = params.to_json()
    return {k: (None if v is None else v) for k, v in p.items()}


def map_trial(plan: TrialPlan, classes: ClassMap, params: MapParams, arrays: dict[str, np.ndarray] | None,
              build: str) -> dict[str, Any]:
    """A task: fuse the planned frames of one trial and write its map into the build folder ``build``; returns
    the report (JSON data of ``map.json``)."""
    trial = plan.trial
    folder = Path(build)
    for p in folder.iterdir():  # a retry (a rescheduled Dask task) starts afresh
        p.unlink()
    try:
        with Recording(trial.recording_path) as rec, \
                FrameReader(trial, params.source, classes, rec.shape, None if plan.maps is None else Path(plan.maps)) \
                as reader:
            fuser = Fuser(plan.grid, rec.camera, classes.num_classes, params.max_range)
            pixels = 0
            for j, frame in enumerate(plan.frames):
                channel, weight = reader.read(frame)
                depth = rec.depth(frame)
                if params.reject_mixed:
                    depth[mixed_pixels(depth, MIXED_TOLERANCE)] = 0.0
                pixels += fuser.add(depth, plan.T_map_camera[j], channel, weight)
        grid, grids = finish_grids(fuser.grids(), plan.grid, classes, arrays)
    except CtemError as e:
        msg = str(e)
        raise CtemError(msg if msg.startswith(f"trial {trial.id}") else f"trial {trial.id}: {msg}") from None
    grids["route"] = plan.route
    grids["route_frames"] = np.asarray(plan.frames, np.int64)
    attrs = {
        "format": "ctem-map", "format_version": 1, "trial": trial.id, "ctem_version": __version__, "frame": "map",
        "cell": grid.cell, "origin": [grid.x0, grid.y0], "shape": [grid.rows, grid.cols],
        "T_map_world": plan.ground.T_map_world.tolist(), "ground": plan.ground.method,
        "ground_up": [float(v) for v in plan.ground.up], "ground_note": plan.ground.note, "source": params.source,
        "classes": classes.names, "class_ids": [int(i) for i in classes.ids],
        "class_colors": [list(map(int, c.color)) for c in classes.classes], "ignore_index": int(classes.ignore_index),
        "properties": "" if params.properties is None else str(params.properties), "max_range": params.max_range,
        "frames_used": len(plan.frames), "definitions": DEFINITIONS,
    }
    attrs = json.loads(json.dumps(attrs))
    write_map(folder / MAP_FILE, attrs, grids)
    labelled = grids["vote_weight"] > 0
    xs, ys = grid.cell_centres()
    colors = classes.colors()
    write_ply(folder / PLY_FILE, np.stack([xs[labelled], ys[labelled], grids["height_mean"][labelled]], axis=1),
              colors[grids["class"][labelled]],
              f"ctem map {trial.id}: labelled cells (centre x y, mean height; map frame, m), class colours")
    pictures = draw_pictures(folder, trial.id, attrs, grids) if params.pictures else []
    steps = np.linalg.norm(np.diff(plan.route[:, :2], axis=0), axis=1) if len(plan.route) > 1 else np.zeros(0)
    props = None
    if arrays is not None:
        props = {"file": str(params.properties), **{k: _dist(grids[k][labelled]) for k in PROPERTY_GRIDS}}
    report = TrialMapReport(
        1, trial.id, str(trial.collection.root), params.source, _report_params(params),
        {"method": plan.ground.method, "up": [round(float(v), 9) for v in plan.ground.up], "note": plan.ground.note},
        {"frame": "map", "cell": grid.cell, "origin": [grid.x0, grid.y0], "shape": [grid.rows, grid.cols]},
        {"source": plan.source_frames, "used": len(plan.frames), "without_pose": plan.without_pose, "pixels": pixels},
        {"observed": int((grids["frames"] > 0).sum()), "observed_3": int((grids["frames"] >= 3).sum()),
         "labelled": int(labelled.sum())},
        {c.name: int((grids["class"] == c.id).sum()) for c in classes.classes},
        _dist(grids["height_mean"]), props,
        {"frames": len(plan.frames), "length_m": round(float(steps.sum()), 6)},
        sorted([MAP_FILE, PLY_FILE, REPORT_FILE, *pictures]),
    )
    obj = json.loads(dumps(report.to_json()))
    validate(obj, REPORT_SCHEMA, str(folder / REPORT_FILE))
    (folder / REPORT_FILE).write_text(dumps(obj))
    return obj


def _abort(stack: contextlib.ExitStack, reason: str) -> None:
    try:
        raise CtemError(reason)
    except CtemError as e:
        stack.__exit__(type(e), e, e.__traceback__)


def run_map(collection: Path | str, out: Path | str, *, params: MapParams | None = None,
            trials: Sequence[str] | None = None, overwrite: bool = False) -> MapReport:
    """Write ``OUT/<trial>/`` (``map.h5``, ``map.json``, pictures, ``terrain.ply``) for the named trials (default:
    every trial with a recording; image-only trials are skipped with a notice, naming one is an error). Every
    trial is planned and checked before any is fused; the trials' folders appear together once all are done, and
    nothing is written when one fails."""
    params = params or MapParams()
    coll = Collection.open(collection)
    classes = coll.classes
    out = Path(out)
    chosen = coll.recorded_trials(list(dict.fromkeys(trials)) if trials else None, stage="map")
    arrays = None
    if params.properties is not None:
        arrays = load_properties(params.properties, classes).arrays(classes, str(params.properties))
    maps = None
    if params.source == "predictions":
        maps = predictions_file(params.predictions)
        check_predictions_classes(maps, classes)
    for t in chosen:
        check_overwrite(out / t.id, overwrite)
    plans = [plan_trial(t, classes, params, maps) for t in chosen]
    created = not out.exists()
    prepare_parent(out / "x")
    stacks: list[contextlib.ExitStack] = []
    try:
        builds = []
        with deferred():  # a signal between a build folder's mkdir and its stack's listing would leave it behind
            for p in plans:
                stack = contextlib.ExitStack()
                stacks.append(stack)
                builds.append(stack.enter_context(atomic_dir(out / p.trial.id, overwrite)))
        tasks = [Task(f"trial {p.trial.id}, frames {p.frames[0]}-{p.frames[-1]}", (p, classes, params, arrays, str(b)),
                      weight=len(p.frames)) for p, b in zip(plans, builds, strict=True)]
        results = list(run_tasks(map_trial, tasks, workers=params.workers, cluster=params.cluster,
                                 description="map", shared=[out]))
        for stack in stacks:
            stack.close()
    except BaseException as e:
        for stack in stacks:
            _abort(stack, str(e))
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    report = MapReport(str(out), params.source)
    for p, obj in zip(plans, results, strict=True):
        fields = {k: obj[k] for k in TrialMapReport.__dataclass_fields__ if k != "path"}
        report.trials.append(TrialMapReport(**fields, path=str(out / p.trial.id)))
        log.info(f"trial {p.trial.id}: map of {obj['cells']['observed']} cells ({obj['cells']['labelled']} labelled) "
             f"from {obj['frames']['used']} frames -> {out / p.trial.id}")
    return report


__all__ = ["DEFINITIONS", "REPORT_FILE", "MapReport", "TrialMapReport", "TrialPlan", "finish_grids", "map_trial",
           "plan_trial", "run_map"]
