"""Small self-made RGB-D sources for the importer tests: frame k is recognisable by its pixel values."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

H, W = 24, 32


def color_of(k: int, h: int = H, w: int = W) -> np.ndarray:
    """(h, w, 3) uint8: channel 0 = 10 k, channel 1 = column, channel 2 = row (so flips and swaps show)."""
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = (10 * k) % 256
    img[..., 1] = np.arange(w)[None, :] % 256
    img[..., 2] = np.arange(h)[:, None] % 256
    return img


def depth_of(k: int, h: int = H, w: int = W, base: int = 1000) -> np.ndarray:
    """(h, w) uint16 = base + k, with a hole (0) at the top-left pixel."""
    d = np.full((h, w), base + k, np.uint16)
    d[0, 0] = 0
    return d


def write_color(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)


def write_depth(path: Path, d: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), d)


def pose_at(t: np.ndarray) -> np.ndarray:
    """(n,) -> (n, 7) tx ty tz qx qy qz qw of a smooth drive with a turn (a known truth)."""
    t = np.atleast_1d(np.asarray(t, np.float64))
    q = Rotation.from_euler("zyx", np.stack([0.3 * t, 0.05 * np.sin(t), 0.02 * t], -1)).as_quat()
    q[q[:, 3] < 0] *= -1
    return np.concatenate([np.stack([0.2 * t, 0.1 * t**2, 0.01 * t], -1), q], 1)
