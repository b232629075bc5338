"""The terrain class under each wheel sample, from a trial's label maps.

A wheel sample's contact point (world) is projected into the latest labelled frame, taken at or before the
sample, that sees it: inside the image, in front of the camera, and not hidden (the frame's depth at that
pixel agrees with the point's depth within ``max(depth_tolerance, 2 % of the depth)``). The class is the
label there; an unlabelled pixel (ignore index) sends the search on to the next earlier frame. A sample no
frame sees with a label keeps the ignore index.
"""

from __future__ import annotations

import numpy as np

from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.geometry.trajectory import camera_poses
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label
from ctem.io.layout import LABEL_SOURCES, Trial
from ctem.io.recording import Recording
from ctem.properties.insitu import pose_coverage
from ctem.properties.params import AUTO


def pick_label_source(trial: Trial, requested: str = AUTO) -> str:
    """The label folder to read: ``requested``, or with "auto" the first of
    :data:`ctem.io.layout.LABEL_SOURCES` (propagated labels, annotations, ground truth) that has frames. A trial
    without any is a CtemError."""
    if requested != AUTO:
        if requested not in LABEL_SOURCES:
            raise CtemError(f"unknown label source {requested!r} (one of {AUTO}, {', '.join(LABEL_SOURCES)})")
        if not trial.frames_in(requested):
            raise CtemError(f"{trial.dir}: no label maps in {requested}/")
        return requested
    for kind in LABEL_SOURCES:
        if trial.frames_in(kind):
            return kind
    raise CtemError(f"{trial.dir}: no label maps (none of {', '.join(k + '/' for k in LABEL_SOURCES)})")


def frame_mocap_times(rec: Recording) -> np.ndarray:
    """(N,) mocap-clock time of every camera frame (camera stamp + clock offset)."""
    return rec.stamps + rec.info.clock_offset


def frame_poses(rec: Recording, frames, max_gap: float = 0.1, trajectory=None) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world poses of ``frames`` (n,): (have (n,) bool, T_world_camera (n, 4, 4), identity where
    the frame's stamp has no mocap pose). One trajectory for all frames (building it is the costly part)."""
    frames = np.asarray(frames, int)
    traj = trajectory if trajectory is not None else rec.trajectory(max_gap)
    t = rec.stamps[frames] + rec.info.clock_offset
    have = pose_coverage(traj, t, max_gap)
    T = np.tile(np.eye(4), (frames.size, 1, 1))
    if have.any():
        T[have] = camera_poses(traj, rec.stamps[frames[have]], rec.info.T_body_camera, rec.info.clock_offset)
    return have, T


def visible_pixels(
    rec: Recording, frame: int, T_world_camera: np.ndarray, points: np.ndarray, depth_tolerance: float = 0.05,
    depth: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which world points (n, 3) frame ``frame`` sees: (visible (n,) bool, rows (n,) int, cols (n,) int).

    Rows and columns are the nearest pixel (meaningful where visible).
    """
    pts = np.asarray(points, np.float64)
    T_cw = invert(T_world_camera)
    pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv, z = rec.camera.project(pc)
    inside = rec.camera.in_image(uv) & (z > 0)
    cols = np.zeros(len(pts), int)
    rows = np.zeros(len(pts), int)
    if not inside.any():
        return inside, rows, cols
    cols[inside] = np.floor(uv[inside, 0] + 0.5).astype(int)
    rows[inside] = np.floor(uv[inside, 1] + 0.5).astype(int)
    if depth is None:
        depth = rec.depth(frame)
    d = np.zeros(len(pts))
    d[inside] = depth[rows[inside], cols[inside]]
    tol = np.maximum(depth_tolerance, 0.02 * np.abs(z))
    visible = inside & (d > 0) & (np.abs(d - np.where(inside, z, 0.0)) <= tol)
    return visible, rows, cols


def classes_under_wheels(
    rec: Recording,
    trial: Trial,
    classes: ClassMap,
    stamps: np.ndarray,
    points: dict[str, np.ndarray],
    valid: np.ndarray,
    kind: str,
    depth_tolerance: float = 0.05,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Class under each wheel sample from label folder ``kind`` of ``trial``.

    stamps (M,) mocap clock; points: wheel -> (M, 3) world contact points; valid (M,) samples with a pose.
    Returns (wheel -> (M,) uint8 class ids, ignore index where unknown; wheel -> (M,) frame used, -1 none).
    """
    stamps = np.asarray(stamps, np.float64)
    out = {n: np.full(stamps.size, classes.ignore_index, np.uint8) for n in points}
    used = {n: np.full(stamps.size, -1, np.int64) for n in points}
    frames = trial.frames_in(kind)
    times = frame_mocap_times(rec)
    frames = [k for k in frames if 0 <= k < rec.num_frames]
    if not frames:
        return out, used
    have, poses = frame_poses(rec, frames)
    pose_of = {k: poses[i] for i, k in enumerate(frames) if have[i]}
    for k in sorted(frames, key=lambda f: times[f], reverse=True):
        cand = {n: np.flatnonzero(valid & (out[n] == classes.ignore_index) & (stamps >= times[k])) for n in points}
        if not any(c.size for c in cand.values()):
            continue
        T_wc = pose_of.get(k)
        if T_wc is None:
            continue  # a frame without a camera pose sees nothing
        depth = None
        label = None
        for n, idx in cand.items():
            if idx.size == 0:
                continue
            if depth is None:
                depth = rec.depth(k)
            vis, rows, cols = visible_pixels(rec, k, T_wc, points[n][idx], depth_tolerance, depth)
            if not vis.any():
                continue
            if label is None:
                label = read_label(trial.frame_path(kind, k), rec.shape, classes)
            lab = label[rows[vis], cols[vis]]
            hit = idx[vis][lab != classes.ignore_index]
            out[n][hit] = lab[lab != classes.ignore_index]
            used[n][hit] = k
    return out, used
