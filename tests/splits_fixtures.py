"""Small, fast collections for the build-splits tests (``ctem synth`` costs seconds per trial).

A trial's world is a horizontal strip of class regions with a strong fixed random texture; the camera sees
the window of the strip at its x position (100 pixels per metre), plus a little sensor noise per frame.
So moving the rover shifts the image and standing still repeats it, as a real camera would; labels are the
same window of the strip's label map. Camera poses come from mocap poses (20 Hz) interpolated between the
frames' positions, with ``T_body_camera`` the identity.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ctem.io.classes import default_ctem
from ctem.io.labels import write_label
from ctem.io.layout import frame_name
from ctem.io.recording import CameraInfo, RecordingWriter

PX_PER_M = 100.0
SIZE = (40, 64)  # (H, W)
FRAME_DT = 0.2


def _world(rng: np.random.Generator, length_px: int, h: int, weights: np.ndarray):
    classes = default_ctem()
    k = classes.num_classes
    n_regions = max(2, length_px // 24)
    edges = np.sort(rng.integers(0, length_px, n_regions - 1))
    region_class = rng.choice(k, size=n_regions, p=weights)
    cols = region_class[np.searchsorted(edges, np.arange(length_px), side="right")]
    label = np.repeat(cols[None].astype(np.uint8), h, axis=0)
    # a few blobs of another class so labels are not just vertical bands
    yy, xx = np.mgrid[0:h, 0:length_px]
    for _ in range(max(1, length_px // 40)):
        cy, cx, r = rng.uniform(0, h), rng.uniform(0, length_px), rng.uniform(3, 9)
        label[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = rng.choice(k, p=weights)
    color = classes.colors()[label].astype(np.float64) + rng.normal(0, 40.0, (h, length_px, 3))
    return np.clip(color, 0, 255), label


def write_trial(
    root: Path,
    trial_id: str,
    positions: Sequence[float],
    seed: int,
    yaws_deg: Sequence[float] | None = None,
    folders: Sequence[str] = ("ground_truth",),
    key_every: int = 3,
    partial: bool = False,
    weights: np.ndarray | None = None,
    size: tuple[int, int] = SIZE,
) -> Path:
    """Write ``root/trials/<trial_id>`` with one frame per entry of ``positions`` (x in metres).

    ``folders``: label folders to fill for every frame (``annotations`` gets every ``key_every``-th frame).
    ``partial``: also write ``partial/`` masks (the label's left half, 255 elsewhere) for every frame.
    """
    rng = np.random.default_rng(seed)
    h, w = size
    k = default_ctem().num_classes
    weights = rng.dirichlet(np.ones(k)) if weights is None else np.asarray(weights, np.float64)
    pos = np.asarray(positions, np.float64)
    yaw = np.zeros_like(pos) if yaws_deg is None else np.radians(np.asarray(yaws_deg, np.float64))
    offsets = np.round((pos - pos.min()) * PX_PER_M).astype(int)
    color_w, label_w = _world(rng, int(offsets.max()) + w, h, weights)
    tdir = root / "trials" / trial_id
    K = np.array([[50.0, 0, (w - 1) / 2], [0, 50.0, (h - 1) / 2], [0, 0, 1]])
    stamps = np.arange(len(pos)) * FRAME_DT
    m_stamps = np.arange(-0.5, stamps[-1] + 0.5 + 1e-9, 0.05)
    mx = np.interp(m_stamps, stamps, pos)
    myaw = np.interp(m_stamps, stamps, yaw)
    m_poses = np.zeros((len(m_stamps), 7))
    m_poses[:, 0] = mx
    m_poses[:, 5] = np.sin(myaw / 2)
    m_poses[:, 6] = np.cos(myaw / 2)
    info = CameraInfo(K=K, width=w, height=h)
    with RecordingWriter(tdir / "recording.h5", trial_id, info, source="tests/splits_fixtures.py") as wr:
        wr.set_mocap(m_stamps, m_poses)
        for i, off in enumerate(offsets):
            img = color_w[:, off : off + w] + rng.normal(0, 1.0, (h, w, 3))
            wr.add_frame(np.clip(img, 0, 255).astype(np.uint8), np.full((h, w), 1000, np.uint16), float(stamps[i]))
            label = np.ascontiguousarray(label_w[:, off : off + w])
            for folder in folders:
                if folder == "annotations" and i % key_every:
                    continue
                write_label(tdir / folder / f"{frame_name(i)}.png", label)
            if partial:
                mask = np.full_like(label, 255)
                mask[:, : w // 2] = label[:, : w // 2]
                write_label(tdir / "partial" / f"{frame_name(i)}.png", mask)
    return tdir


def make_collection(
    root: Path,
    frames: Sequence[int] = (8, 8, 8, 8, 8, 8, 8, 8, 8, 8),
    seed: int = 0,
    step: float = 0.1,
    folders: Sequence[str] = ("ground_truth",),
    partial: Sequence[str] = (),
    size: tuple[int, int] = SIZE,
) -> Path:
    """A collection with one trial per entry of ``frames``; the rover moves ``step`` metres per frame.
    Trials named in ``partial`` get ``partial/`` masks."""
    root.mkdir(parents=True, exist_ok=True)
    default_ctem().save(root / "classes.json")
    for i, n in enumerate(frames):
        tid = f"trial_{i:03d}"
        write_trial(root, tid, np.arange(n) * step, seed=seed * 1000 + i, folders=folders, partial=tid in partial,
                    size=size)
    return root
