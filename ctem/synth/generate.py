"""``ctem synth``: a collection of synthetic trials with exact ground truth."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ctem.console import make_progress
from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.geometry.se3 import make
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap, default_ctem
from ctem.io.labels import write_label
from ctem.io.layout import frame_name
from ctem.io.recording import CameraInfo, RecordingWriter
from ctem.parallel import Task, resolve_cluster, run_tasks
from ctem.synth import sensors
from ctem.synth.params import SynthParams, SynthReport
from ctem.synth.path import RoverPath
from ctem.synth.wheels import simulate_wheels
from ctem.synth.yard import YARD_X, YARD_Y, Yard

# intrinsics of a 540x960 RGB-D camera (about 70 deg horizontal field of view), scaled to the asked size
BASE_CAMERA = PinholeCamera(np.array([[690.0, 0.0, 479.5], [0.0, 690.0, 269.5], [0.0, 0.0, 1.0]]), 960, 540)
MAST_HEIGHT = (0.9, 1.3)  # m
PITCH_DEG = (20.0, 45.0)  # down
CAMERA_FORWARD = 0.15  # m ahead of the body origin
EDGE_ROW = (0.12, 0.35)  # where the yard's far edge shows at the start (fraction of the height, from the top)
MAX_EDGE_AHEAD = 5.0  # m: the start's distance to the edge ahead, at most (the yard is 8 x 6 m)


def mast_transform(height: float, pitch_deg: float, forward: float = CAMERA_FORWARD) -> np.ndarray:
    """``T_body_camera`` of a camera on the mast, ``height`` m up, looking forward ``pitch_deg`` down.

    Camera axes in the body frame (x forward, y left, z up): x_c = -y, z_c = forward tilted down.
    """
    p = np.radians(pitch_deg)
    z_c = np.array([np.cos(p), 0.0, -np.sin(p)])
    x_c = np.array([0.0, -1.0, 0.0])
    y_c = np.cross(z_c, x_c)
    return make(np.stack([x_c, y_c, z_c], axis=1), np.array([forward, 0.0, height]))


@dataclass
class SynthTrial:
    """Everything that defines one synthetic trial (the yard, the path, the rig)."""

    trial_id: str
    yard: Yard
    path: RoverPath
    camera: PinholeCamera
    T_body_camera: np.ndarray
    times: np.ndarray  # true capture times (s)
    clock_offset: float
    classes: ClassMap
    sensor: sensors.RealisticSensor | None = None  # None: the ideal sensor


def trial_id(index: int) -> str:
    """The id of synthetic trial ``index``: ``trial_000``, ``trial_001``, ..."""
    return f"trial_{index:03d}"


def view_footprint(camera: PinholeCamera, T_world_camera: np.ndarray, grid: tuple[int, int] = (8, 12),
                   max_range: float = 6.0) -> np.ndarray:
    """(n, 2) world xy where a ``grid`` of pixels of each view (``T_world_camera`` (m, 4, 4)) meets the ground
    plane z = 0 inside the yard, at most ``max_range`` m from the camera: the ground the camera sees, nearest
    (to its camera) first."""
    rows, cols = grid
    v, u = np.meshgrid((np.arange(rows) + 0.5) * camera.height / rows, (np.arange(cols) + 0.5) * camera.width / cols,
                       indexing="ij")
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 0)
    d_cam = np.linalg.solve(camera.K, pix)  # (3, P)
    out = []
    for T in T_world_camera:
        d = T[:3, :3] @ d_cam
        o = T[:3, 3]
        down = d[2] < -1e-6
        t = np.where(down, -o[2] / np.where(down, d[2], -1.0), np.inf)
        p = o[:, None] + d * t
        dist = np.hypot(p[0] - o[0], p[1] - o[1])
        keep = down & (dist <= max_range) & (p[0] > 0.05) & (p[0] < YARD_X - 0.05) & (p[1] > 0.05) \
            & (p[1] < YARD_Y - 0.05)
        out.append(np.concatenate([p[:2, keep].T, dist[keep, None]], 1))
    if not out:
        return np.zeros((0, 2))
    pts = np.concatenate(out)
    return pts[np.argsort(pts[:, 2], kind="stable"), :2]


def edge_ahead(mast: float, pitch_deg: float, row: float, camera: PinholeCamera = BASE_CAMERA) -> float:
    """How far ahead of the body (m, along the heading, on flat ground) the yard's edge must lie for the camera on a
    ``mast`` m mast pitched ``pitch_deg`` down to see it at ``row`` (fraction of the image height from the top) in
    the middle column; at most ``MAX_EDGE_AHEAD`` (the edge then lies lower in the image)."""
    off = np.degrees(np.arctan((row * camera.height - camera.K[1, 2]) / camera.K[1, 1]))  # below the optical axis
    depression = pitch_deg + off
    ground = mast / np.tan(np.radians(depression)) if depression > 1.0 else np.inf
    return float(min(MAX_EDGE_AHEAD, CAMERA_FORWARD + ground))


def make_trial(
    seed: int, index: int, frames: int, height: int, width: int, classes: ClassMap, clock_offset: float = 0.0,
    sensor: str = "ideal",
) -> SynthTrial:
    """Draw trial ``index`` of a yard seeded with ``seed`` (independent of how many trials are made);
    ``sensor="realistic"`` draws the realistic sensor's errors from a stream of their own (the yard, the path
    and the ideal measurements stay the same).

    Every class shows in every trial, however short: the rover starts facing an edge of the yard obliquely, so far
    from it that the camera sees the hall past it in its upper rows (background; :func:`edge_ahead`), and the yard
    lays one patch of each terrain type (more on longer trials) and a few rocks on the ground the camera sees along
    the path (:func:`view_footprint`)."""
    rng = np.random.default_rng([seed, index])
    times = sensors.camera_times(frames, rng)
    duration = max(float(times[-1]), 1.0)
    mast, pitch = rng.uniform(*MAST_HEIGHT), rng.uniform(*PITCH_DEG)
    T_bc = mast_transform(mast, pitch)
    ahead = edge_ahead(mast, pitch, rng.uniform(*EDGE_ROW))
    path = RoverPath.random(rng, duration, pad=1.0 + abs(clock_offset), edge_ahead=(ahead, ahead))
    # the ground the camera sees (on a flat yard), from up to 40 frames: where the terrain patches of every type
    # and most rocks go
    sel = np.unique(np.linspace(0, frames - 1, min(frames, 40)).round().astype(int))
    footprint = view_footprint(BASE_CAMERA, path.pose(times[sel]) @ T_bc)
    yard = Yard(rng, classes, avoid=path.xy[:: max(1, len(path.xy) // 400)], view_points=footprint)
    path.height_at = yard.height_at
    camera = BASE_CAMERA.scaled(width, height)
    real = (sensors.RealisticSensor.draw(np.random.default_rng([seed, index, 4]), camera.fx)
            if sensor == "realistic" else None)
    return SynthTrial(trial_id(index), yard, path, camera, T_bc, times, clock_offset, classes, real)


def render_frame(trial: SynthTrial, k: int, seed: int, index: int):
    """Render frame k: (color uint8, depth uint16 mm, ground-truth label uint8).

    Sensor noise has its own random stream per frame, so frames can be rendered in any order or process.
    """
    rng = np.random.default_rng([seed, index, 1, k])
    T_wc = trial.path.pose(trial.times[k : k + 1])[0] @ trial.T_body_camera
    r = trial.yard.render(trial.camera, T_wc)
    if trial.sensor is None:
        depth = sensors.measure_depth(r.depth, r.incidence, rng)
        color = sensors.measure_color(r.color, rng)
        return color, depth, r.label
    s = trial.sensor
    # the depth camera: beside the colour camera, exposed exposure_skew later (the rover has moved on)
    T_wd = trial.path.pose(trial.times[k : k + 1] + s.exposure_skew)[0] @ trial.T_body_camera @ s.T_color_depth
    z, incidence = sensors.depth_view(trial.yard, trial.camera, T_wd)
    z, _ = sensors.mix_edges(z, np.random.default_rng([seed, index, 5, k]))
    raw = sensors.measure_depth(z, incidence, rng)
    color = sensors.measure_color(r.color, rng)
    return color, sensors.realistic_holes(sensors.register_depth(raw, trial.camera, s.T_color_depth_believed),
                                          r.color), r.label


def write_trial(trial: SynthTrial, trial_dir: Path, seed: int, index: int, key_every: int, tick=None) -> None:
    """Render and write one trial: recording.h5, ground_truth/ and annotations/ PNGs; ``tick()`` per frame."""
    T_bc = trial.T_body_camera if trial.sensor is None else trial.T_body_camera @ trial.sensor.T_body_camera_error
    info = CameraInfo(K=trial.camera.K, width=trial.camera.width, height=trial.camera.height,
                      depth_scale=sensors.DEPTH_SCALE, T_body_camera=T_bc, clock_offset=0.0)
    t0 = float(trial.times[0]) - 0.5
    t1 = float(trial.times[-1]) + 0.5
    m_stamps, m_poses = sensors.mocap_samples(trial.path.pose, t0, t1, np.random.default_rng([seed, index, 2]))
    meta = {"generator": "ctem synth", "seed": seed, "trial_index": index, "true_clock_offset": trial.clock_offset}
    if trial.sensor is not None:  # the ideal sensor's recordings stay as they were
        s = trial.sensor
        meta.update(sensor="realistic", depth_baseline=round(float(s.T_color_depth[0, 3]), 6),
                    exposure_skew=round(s.exposure_skew, 6), true_T_body_camera=trial.T_body_camera.tolist(),
                    true_depth_registration_deg=s.registration_deg())
    source = json.dumps(meta)
    with RecordingWriter(trial_dir / "recording.h5", trial.trial_id, info, source=source, yard_seed=seed) as w:
        w.set_mocap(m_stamps, m_poses)
        # wheel force/torque/encoder logs at 100 Hz (mocap clock), from the terramechanics forward model
        w.set_wheels(simulate_wheels(trial.yard, trial.path, trial.classes, np.random.default_rng([seed, index, 3]),
                                     t0=t0, t1=t1))
        for k in range(len(trial.times)):
            color, depth, label = render_frame(trial, k, seed, index)
            # the camera clock runs behind the mocap clock by clock_offset: mocap = camera + offset
            w.add_frame(color, depth, float(trial.times[k]) - trial.clock_offset)
            write_label(trial_dir / "ground_truth" / f"{frame_name(k)}.png", label)
            if k % key_every == 0:
                write_label(trial_dir / "annotations" / f"{frame_name(k)}.png", label)
            if tick is not None:
                tick()


def _trial_job(seed: int, index: int, frames: int, height: int, width: int, clock_offset: float, key_every: int,
               trials_dir: str, sensor: str = "ideal") -> str:
    """A task (in a worker process or on a Dask worker): make and write one whole trial into ``trials_dir`` (the
    caller's build folder, on a file system the workers share; everything follows from the seed and the index)."""
    trials = Path(trials_dir)

    def still_wanted() -> None:  # the run failed and removed its build folder meanwhile: write nothing more
        if not trials.is_dir():
            raise CtemError(f"{trials}: the build folder is gone (the run was stopped)")

    still_wanted()
    # a retry (Dask reschedules the task of a worker that died) starts afresh: the dead attempt's files go
    shutil.rmtree(trials / trial_id(index), ignore_errors=True)
    trial = make_trial(seed, index, frames, height, width, default_ctem(), clock_offset, sensor)
    write_trial(trial, trials / trial.trial_id, seed, index, key_every, tick=still_wanted)
    return trial.trial_id


def synth_collection(out: Path | str, *, params: SynthParams | None = None, overwrite: bool = False) -> SynthReport:
    """Write a synthetic collection to ``out`` (atomically: it appears complete or not at all).

    ``params.clock_offset`` (s) shifts the camera clock against mocap (mocap = camera + offset); the recording
    stores offset 0, as a real rig would before calibration, and the true value in its ``source`` attribute.
    Whole trials are the tasks: in this process, in ``params.workers`` local processes or on the Dask cluster
    ``params.cluster`` (:func:`ctem.parallel.run_tasks`); the bytes do not depend on where they ran.
    """
    p = params if params is not None else SynthParams()
    out = Path(out)
    classes = default_ctem()
    workers = p.resolved_workers()
    cluster = resolve_cluster(p.cluster)
    indices = range(p.first_trial, p.first_trial + p.trials)
    trial_ids = [trial_id(i) for i in indices]
    with atomic_dir(out, overwrite) as tmp:
        classes.save(tmp / "classes.json")
        (tmp / "trials").mkdir()
        if cluster is None and workers <= 0:
            with make_progress() as progress:
                task = progress.add_task("synth", total=p.trials * p.frames)
                for i in indices:
                    trial = make_trial(p.seed, i, p.frames, p.height, p.width, classes, p.clock_offset, p.sensor)
                    progress.update(task, description=f"synth {trial.trial_id}")
                    write_trial(trial, tmp / "trials" / trial.trial_id, p.seed, i, p.key_every,
                                tick=lambda: progress.advance(task))
        else:
            tasks = [Task(f"trial {trial_id(i)}, frames 0-{p.frames - 1}",
                          (p.seed, i, p.frames, p.height, p.width, p.clock_offset, p.key_every, str(tmp / "trials"),
                           p.sensor),
                          weight=p.frames) for i in indices]
            for _ in run_tasks(_trial_job, tasks, workers=max(1, workers), cluster=cluster, description="synth",
                               shared=[tmp]):
                pass
    return SynthReport(out, trial_ids, p.frames, p.height, p.width)


__all__ = ["SynthParams", "SynthReport", "SynthTrial", "edge_ahead", "make_trial", "render_frame", "synth_collection",
           "view_footprint", "write_trial"]
