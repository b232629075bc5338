"""Exact little scenes for the label-propagation tests: a ground plane with spherical rocks, ray-cast.

World frame: x forward, y left, z up; the ground is z = 0. A rover body drives along a path; its camera sits
on a mast (``ctem.synth.generate.mast_transform``). Every pixel's ray is intersected analytically with the
ground and the spheres, giving exact z-depth and labels (ground class by ``ground(x, y)``, rocks ``rock``,
nothing within range: depth 0 and ``background``). Recordings are written with ``RecordingWriter`` and
mocap sampled at 100 Hz from the same analytic path (optionally with a pose error added), so the tests
go through the real reader, pose interpolation and clock offset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.geometry.camera import PinholeCamera
from ctem.geometry.se3 import make, to_quat_trans
from ctem.io.classes import default_ctem
from ctem.io.labels import write_label
from ctem.io.recording import CameraInfo, RecordingWriter
from ctem.synth.generate import mast_transform

SOIL, GRAVEL, ROCK, BACKGROUND = 0, 2, 4, 5
MAX_RANGE = 6.0


@dataclass
class Scene:
    """Spheres (centre (3,), radius) on the ground plane; ground class from ``ground(x, y)``."""

    spheres: list[tuple[np.ndarray, float]] = field(default_factory=list)
    ground: Callable[[np.ndarray, np.ndarray], np.ndarray] = lambda x, y: np.full(np.shape(x), SOIL, np.uint8)

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays ``origin + t dirs`` (dirs (n, 3), any length): (t (n,), label (n,) uint8, hit (n,) bool);
        t is the nearest positive hit (inf if none)."""
        n = len(dirs)
        t = np.full(n, np.inf)
        lab = np.full(n, BACKGROUND, np.uint8)
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = -origin[2] / dirs[:, 2]
        ok = np.isfinite(tg) & (tg > 1e-9)
        t[ok] = tg[ok]
        p = origin + tg[:, None] * dirs
        lab[ok] = self.ground(p[ok, 0], p[ok, 1])
        for c, r in self.spheres:
            oc = origin - c
            a = np.einsum("ij,ij->i", dirs, dirs)
            b = 2.0 * dirs @ oc
            cc = oc @ oc - r * r
            disc = b * b - 4 * a * cc
            with np.errstate(invalid="ignore"):
                ts = (-b - np.sqrt(disc)) / (2 * a)
            hit = (disc > 0) & (ts > 1e-9) & (ts < t)
            t[hit] = ts[hit]
            lab[hit] = ROCK
        return t, lab, np.isfinite(t)

    def render(self, camera: PinholeCamera, T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact (depth (H, W) float64 metres, 0 beyond range; label (H, W) uint8)."""
        rays = camera.rays().reshape(-1, 3)  # z = 1: the ray parameter is the z-depth
        dirs = rays @ T_world_camera[:3, :3].T
        t, lab, hit = self.cast(T_world_camera[:3, 3], dirs)
        depth = np.where(hit & (t <= MAX_RANGE), t, 0.0)
        lab = np.where(hit & (t <= MAX_RANGE), lab, BACKGROUND)
        return depth.reshape(camera.height, camera.width), lab.reshape(camera.height, camera.width).astype(np.uint8)

    def hidden(self, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(n,) bool: the segment from ``origin`` to each point (n, 3) is blocked by a sphere or the ground
        before reaching it (a relative margin of 1e-4 keeps a point from occluding itself)."""
        dirs = points - origin
        t, _, _ = self.cast(origin, dirs)
        return t < 1.0 - 1e-4


def camera(width: int = 160, height: int = 120, f: float = 120.0) -> PinholeCamera:
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return PinholeCamera(K, width, height)


def body_pose(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return make(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


@dataclass
class Path2D:
    """Body path from ``start`` (x, y, yaw) at 0 to ``end`` at ``duration``, linear in time (and on, at the same
    rates, before and after), or with ``accelerate`` quadratic in time (at rest at 0)."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    duration: float
    accelerate: bool = False

    def at(self, t: float) -> np.ndarray:
        a = float(t) / self.duration
        a = a * a if self.accelerate else a
        p = [(1 - a) * s + a * e for s, e in zip(self.start, self.end, strict=True)]
        return body_pose(*p)


def write_trial(
    root: Path,
    trial_id: str,
    scene: Scene,
    path: Path2D,
    stamps: Sequence[float],
    keys: dict[int, np.ndarray | None] | Sequence[int],
    cam: PinholeCamera | None = None,
    mast: tuple[float, float] = (1.0, 35.0),
    pose_error: Callable[[float], np.ndarray] | None = None,
    clock_offset: float = 0.0,
    camera_lag: float = 0.0,
    depth_edit: Callable[[int, np.ndarray], np.ndarray] | None = None,
    mocap_span: tuple[float, float] | None = None,
    mocap_noise: tuple[float, float, int] | None = None,
) -> dict[str, np.ndarray]:
    """Write ``root/trials/<trial_id>/`` (recording.h5, ground_truth/, annotations/); ``root/classes.json``.

    keys: frame -> annotation (None: the exact label) or a list of frames. pose_error(t) -> (3,) added to the
    mocap translation; mocap_noise = (metres, degrees, seed): white noise on every mocap sample's translation
    (per axis) and rotation (per axis, body frame). The camera records frame i at true time ``stamps[i]`` but stamps it
    ``stamps[i] - camera_lag``; the recording stores ``clock_offset``. depth_edit(i, depth_mm) may change
    the stored depth. Returns per frame the stored depth (m), the exact depth, labels and camera poses.
    """
    cam = cam or camera()
    classes = default_ctem()
    if not (root / "classes.json").exists():
        classes.save(root / "classes.json")
    tdir = root / "trials" / trial_id
    T_bc = mast_transform(*mast)
    info = CameraInfo(K=cam.K, width=cam.width, height=cam.height, depth_scale=1000.0, T_body_camera=T_bc,
                      clock_offset=clock_offset)
    t0, t1 = mocap_span or (min(stamps) - 0.5, max(stamps) + 0.5)
    m_stamps = np.arange(t0, t1 + 1e-9, 0.01)
    m_poses = []
    rng = np.random.default_rng(mocap_noise[2] if mocap_noise else 0)
    for t in m_stamps:
        T = path.at(t).copy()
        if pose_error is not None:
            T[:3, 3] += pose_error(t)
        if mocap_noise is not None:
            T[:3, 3] += rng.normal(0.0, mocap_noise[0], 3)
            T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(rng.normal(0.0, np.radians(mocap_noise[1]), 3)).as_matrix()
        m_poses.append(to_quat_trans(T))
    key_map = dict(keys) if isinstance(keys, dict) else {int(k): None for k in keys}
    depths, exact, labels, poses = [], [], [], []
    with RecordingWriter(tdir / "recording.h5", trial_id, info, overwrite=True) as w:
        w.set_mocap(m_stamps, np.array(m_poses))
        for i, t in enumerate(stamps):
            T_wc = path.at(t) @ T_bc
            depth, label = scene.render(cam, T_wc)
            mm = np.round(depth * 1000.0).astype(np.uint16)
            if depth_edit is not None:
                mm = depth_edit(i, mm)
            w.add_frame(np.zeros((cam.height, cam.width, 3), np.uint8), mm, float(t) - camera_lag)
            write_label(tdir / "ground_truth" / f"{i:06d}.png", label)
            if i in key_map:
                ann = label if key_map[i] is None else key_map[i]
                write_label(tdir / "annotations" / f"{i:06d}.png", ann)
            depths.append(mm.astype(np.float64) / 1000.0)
            exact.append(depth)
            labels.append(label)
            poses.append(T_wc)
    return {"depth": np.array(depths), "exact_depth": np.array(exact), "label": np.array(labels),
            "pose": np.array(poses)}


def rock_field() -> Scene:
    """Soil with a few rocks 1-3 m ahead of a rover starting at the origin facing +x."""
    spheres = [
        (np.array([1.9, 0.25, 0.10]), 0.18),
        (np.array([2.4, -0.45, 0.12]), 0.22),
        (np.array([1.5, -0.10, 0.06]), 0.10),
        (np.array([2.9, 0.55, 0.15]), 0.25),
    ]
    return Scene(spheres)


def stripes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Soil and gravel in 0.5 m bands across the path."""
    return np.where(np.floor(np.asarray(x) / 0.5) % 2 == 0, SOIL, GRAVEL).astype(np.uint8)
