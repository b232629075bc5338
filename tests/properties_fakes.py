"""Small fakes of the synthetic yard and path interfaces (``class_at``, ``patch_at``, ``pose``) for the
terrain-property tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ctem.geometry.se3 import make


class CheckerYard:
    """Square patches of ``cell`` metres; patch (i, j) has class ``pattern[(i * 3 + j * 5) % len(pattern)]``."""

    def __init__(self, cell: float = 0.4, pattern=(0, 1, 2, 0, 3, 1, 2), bad_x: float | None = None,
                 bad_class: int = 5):
        self.cell = cell
        self.pattern = np.asarray(pattern)
        self.bad_x = bad_x
        self.bad_class = bad_class

    def _ij(self, xy):
        xy = np.asarray(xy, np.float64)
        return np.floor(xy[:, 0] / self.cell).astype(int), np.floor(xy[:, 1] / self.cell).astype(int)

    def patch_at(self, xy):
        i, j = self._ij(xy)
        return (i + 1000) * 2000 + (j + 1000)

    def class_at(self, xy):
        i, j = self._ij(xy)
        c = self.pattern[(i * 3 + j * 5) % len(self.pattern)]
        if self.bad_x is not None:
            c = np.where(np.asarray(xy)[:, 0] > self.bad_x, self.bad_class, c)
        return c.astype(np.uint8)

    def height_at(self, xy):
        return np.zeros(len(xy))


class WavyPath:
    """Drive along x at ``speed`` m/s weaving in y; flat ground."""

    def __init__(self, duration: float = 20.0, speed: float = 0.15, y0: float = 1.0, weave: float = 0.4,
                 period: float = 20.0, start_ramp: float = 0.0):
        self.t_start, self.t_end = 0.0, duration
        self.speed, self.y0, self.weave, self.period, self.ramp = speed, y0, weave, period, start_ramp

    def _x(self, t):
        if self.ramp <= 0:
            return self.speed * t
        # accelerate from rest over ``ramp`` seconds, then cruise
        r = self.ramp
        return np.where(t < r, 0.5 * self.speed * t**2 / r, self.speed * (t - r / 2))

    def pose(self, t):
        t = np.atleast_1d(np.asarray(t, np.float64))
        x = self._x(t)
        w = 2 * np.pi / self.period
        y = self.y0 + self.weave * np.sin(w * t)
        dx = np.gradient(x, t) if t.size > 1 else np.full(1, self.speed)
        dx = np.where(dx > 1e-6, dx, self.speed)
        yaw = np.arctan2(self.weave * w * np.cos(w * t), dx)
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.zeros((t.size, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        return make(R, np.stack([x, y, np.zeros_like(x)], -1))

    def velocity(self, t, h=1e-3):
        t = np.atleast_1d(np.asarray(t, np.float64))
        return (self.pose(t + h)[:, :3, 3] - self.pose(t - h)[:, :3, 3]) / (2 * h)


# --- a tiny collection: flat checkerboard yard, analytic rendering, mocap, wheel logs --------------------
PALETTE = np.array([[200, 170, 110], [150, 100, 60], [120, 120, 140], [90, 60, 120], [220, 40, 40], [40, 160, 200]])


def render_flat(yard, camera, T_world_camera, rng):
    """(color uint8 (H, W, 3), depth uint16 mm (H, W), label uint8 (H, W)) of the ground plane z = 0."""
    rays = camera.rays().reshape(-1, 3)
    d = rays @ T_world_camera[:3, :3].T
    o = T_world_camera[:3, 3]
    hit = d[:, 2] < -1e-6
    t = np.where(hit, -o[2] / np.where(hit, d[:, 2], -1.0), 0.0)  # ray has z = 1 in the camera: t is z-depth
    hit &= t < 8.0
    xy = o[:2] + t[:, None] * d[:, :2]
    label = np.full(len(rays), 5, np.uint8)
    label[hit] = yard.class_at(xy[hit])
    depth = np.where(hit, np.round(t * 1000.0), 0).astype(np.uint16)
    color = PALETTE[label] + rng.normal(0, 6, (len(rays), 3))
    H, W = camera.height, camera.width
    return (np.clip(color, 0, 255).astype(np.uint8).reshape(H, W, 3), depth.reshape(H, W), label.reshape(H, W))


def mast(height: float, pitch_deg: float, forward: float = 0.15) -> np.ndarray:
    """T_body_camera of a mast camera looking forward and ``pitch_deg`` down (x_c = -y_body)."""
    p = np.radians(pitch_deg)
    z_c = np.array([np.cos(p), 0.0, -np.sin(p)])
    x_c = np.array([0.0, -1.0, 0.0])
    return make(np.stack([x_c, np.cross(z_c, x_c), z_c], axis=1), np.array([forward, 0.0, height]))


def make_collection(root, duration: float = 40.0, size=(48, 64), seed: int = 0, key_every: int = 5,
                    wheels: bool = True, trial_id: str = "trial_000", yard=None, path=None):
    """Write a one-trial collection at ``root``; returns (yard, path, T_body_camera)."""
    from ctem.geometry.camera import PinholeCamera
    from ctem.io.classes import default_ctem
    from ctem.io.labels import write_label
    from ctem.io.layout import frame_name
    from ctem.io.recording import CameraInfo, RecordingWriter
    from ctem.synth.sensors import mocap_samples
    from ctem.synth.wheels import simulate_wheels

    root = Path(root)
    classes = default_ctem()
    if not (root / "classes.json").exists():
        root.mkdir(parents=True, exist_ok=True)
        classes.save(root / "classes.json")
    tdir = root / "trials" / trial_id
    tdir.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    yard = yard or CheckerYard()
    path = path or WavyPath(duration=duration)
    cam = PinholeCamera.from_fov(size[1], size[0], 70.0)
    T_bc = mast(1.0, 35.0)
    info = CameraInfo(K=cam.K, width=cam.width, height=cam.height, T_body_camera=T_bc)
    m_st, m_pose = mocap_samples(path.pose, 0.0, duration, rng)
    frames = np.arange(0.4, duration - 0.4, 0.2)
    with RecordingWriter(tdir / "recording.h5", trial_id, info, source="test") as w:
        w.set_mocap(m_st, m_pose)
        for k, tk in enumerate(frames):
            T_wc = path.pose(np.array([tk]))[0] @ T_bc
            color, depth, label = render_flat(yard, cam, T_wc, rng)
            w.add_frame(color, depth, float(tk))
            write_label(tdir / "ground_truth" / f"{frame_name(k)}.png", label)
            if k % key_every == 0:
                write_label(tdir / "annotations" / f"{frame_name(k)}.png", label)
        if wheels:
            w.set_wheels(simulate_wheels(yard, path, classes, rng, t0=0.05, t1=duration - 0.05))
    return yard, path, T_bc


def make_checkpoint(path, classes, size=(48, 64), seed: int = 0):
    """A ctem segmentation checkpoint of an untrained DABNet-Lite (random weights) for ``classes``."""
    import torch

    from ctem.seg.models import build
    from ctem.seg.train import CHECKPOINT_FORMAT

    torch.manual_seed(seed)
    model = build("dabnet-lite", classes.num_classes)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "version": 1,
        "model": "dabnet-lite",
        "options": {},
        "num_classes": classes.num_classes,
        "class_names": classes.names,
        "size": list(size),
        "epoch": 0,
        "config": {"model": "dabnet-lite", "options": {}},
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    torch.save(ckpt, path)
    return path
