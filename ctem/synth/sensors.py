"""Sensor models of the synthetic rover: RGB-D camera noise and holes, motion-capture noise and jitter."""

from __future__ import annotations

import functools

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ctem.geometry.rotation import continuous
from ctem.geometry.se3 import to_quat_trans
from ctem.synth.noise import smooth_noise

DEPTH_SCALE = 1000.0  # depth units per metre: millimetres
MAX_RANGE = 6.0  # m; farther returns are holes
GRAZING_DEG = 75.0  # incidence beyond which the sensor returns nothing
DEPTH_SIGMA_K = 0.0015  # sigma = k z^2, m
MOCAP_POS_SIGMA = 0.0005  # m
MOCAP_ROT_SIGMA_DEG = 0.05
MOCAP_RATE = 120.0  # Hz
MOCAP_JITTER = 0.0003  # s (std of stamp jitter)
CAMERA_RATE = 5.0  # Hz
CAMERA_JITTER = 0.001  # s


def measure_depth(
    depth: np.ndarray, incidence: np.ndarray, rng: np.random.Generator, hole_fraction: float | None = None
) -> np.ndarray:
    """True z-depth (H, W) metres -> measured uint16 millimetres (0 = hole).

    Gaussian noise with sigma = 0.0015 z^2, quantised to millimetres; holes at grazing incidence (> 75 deg),
    beyond 6 m, and in random clusters covering 1-3 % of the pixels.
    """
    H, W = depth.shape
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0) & (z <= MAX_RANGE) & (incidence <= np.radians(GRAZING_DEG))
    z = np.where(valid, z, 0.0)
    noisy = z + rng.standard_normal((H, W)) * DEPTH_SIGMA_K * z**2
    if hole_fraction is None:
        hole_fraction = float(rng.uniform(0.01, 0.03))
    field = smooth_noise(rng, (H, W), 14)
    thresh = np.partition(field.ravel(), int((1 - hole_fraction) * field.size))[int((1 - hole_fraction) * field.size)]
    valid &= field < thresh
    mm = np.where(valid, np.round(noisy * DEPTH_SCALE), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


@functools.lru_cache(maxsize=4)
def _vignette(H: int, W: int) -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    r2 = ((u - W / 2) / (W / 2)) ** 2 + ((v - H / 2) / (H / 2)) ** 2
    return (1.0 - 0.12 * r2)[..., None]


def measure_color(color: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Linear RGB (H, W, 3) in [0, 1] -> uint8 sRGB-like image with vignetting, read and shot noise."""
    H, W, _ = color.shape
    c = np.clip(color * _vignette(H, W), 0, 1) ** np.float32(1 / 2.2)
    sigma = 0.006 + 0.012 * np.sqrt(c)
    c = c + sigma * rng.standard_normal(c.shape, dtype=np.float32)
    c = cv2.GaussianBlur(c, (0, 0), 0.5)  # optics
    return np.clip(np.round(c * 255.0), 0, 255).astype(np.uint8)


def mocap_samples(
    pose_fn, t0: float, t1: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Motion capture at 120 Hz over [t0, t1]: jittered stamps (M,), noisy poses (M, 7) tx ty tz qx qy qz qw.

    ``pose_fn(t) -> (n, 4, 4)`` gives the true body-to-world poses.
    """
    n = int(np.floor((t1 - t0) * MOCAP_RATE)) + 1
    nominal = t0 + np.arange(n) / MOCAP_RATE
    stamps = nominal + np.clip(rng.normal(0, MOCAP_JITTER, n), -0.3 / MOCAP_RATE, 0.3 / MOCAP_RATE)
    T = pose_fn(stamps)
    pose7 = to_quat_trans(T)
    pose7[:, :3] += rng.normal(0, MOCAP_POS_SIGMA, (n, 3))
    rot_noise = Rotation.from_rotvec(rng.normal(0, np.radians(MOCAP_ROT_SIGMA_DEG), (n, 3)))
    q = (rot_noise * Rotation.from_quat(pose7[:, 3:7])).as_quat()
    pose7[:, 3:7] = continuous(q)
    return stamps, pose7


def camera_times(frames: int, rng: np.random.Generator) -> np.ndarray:
    """True capture times (s) of ``frames`` frames at 5 Hz with small jitter, starting at 0."""
    return np.arange(frames) / CAMERA_RATE + rng.normal(0, CAMERA_JITTER, frames)
