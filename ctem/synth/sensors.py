"""Sensor models of the synthetic rover: RGB-D camera noise and holes, motion-capture noise and jitter; and the
realistic RGB-D sensor (``--sensor realistic``): a depth camera beside the colour camera, registered with a small
calibration error, mixed pixels on occluding edges, exposure skew, a body-to-camera calibration error."""

from __future__ import annotations

import functools
from dataclasses import dataclass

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


# --- the realistic RGB-D sensor (``ctem synth --sensor realistic``) ----------------------------------------
SENSORS = ("realistic", "ideal")
DEPTH_BASELINE = (0.015, 0.050)
"""m: the depth camera sits this far (drawn per trial) beside the colour camera along its x axis; structured-light
and active-stereo RGB-D cameras place their depth origin about 15 mm (Intel RealSense D435: the left imager) to
50 mm (Microsoft Kinect v1: about 25 mm between its IR and RGB cameras) from the colour camera."""
REGISTRATION_ERROR_PX = 1.0
"""px: the sensor registers depth to colour with extrinsics off by a rotation worth this many pixels (random
axis, per trial); factory calibrations of consumer RGB-D cameras are reported to leave about one pixel of
depth-to-colour misregistration."""
MIXED_JUMP = 0.1
"""Relative depth jump (3x3 range / depth) from which a depth pixel lies on an occluding edge."""
MIXED_SHARE = 0.5
"""Share of the depth pixels on an occluding edge that return a mixed ("flying") depth, a random blend of the
near and the far surface: time-of-flight and structured-light sensors are reported to produce such pixels in a
band of about one to two pixels along depth discontinuities."""
EXPOSURE_SKEW = (0.002, 0.005)
"""s: the depth frame is exposed this long (drawn per trial) after the colour frame; without hardware sync the
streams of consumer RGB-D cameras are reported a few milliseconds apart (a fraction of their 33 ms period)."""
CALIBRATION_ERROR = ((0.002, 0.005), (0.1, 0.3))
"""(m, deg) ranges of the body-to-camera calibration error (drawn per trial): the recording stores the camera
mount off by this translation and rotation, which makes the camera poses' error vary slowly as the rover turns;
hand-eye calibrations of mocap-tracked cameras are reported to millimetres and a few tenths of a degree."""


@dataclass(frozen=True)
class RealisticSensor:
    """One trial's realistic-sensor draw: where the depth camera is, how the sensor registers it, the exposure
    skew and the calibration error of the body-to-camera transform."""

    T_color_depth: np.ndarray  # (4, 4) the depth camera in the colour camera frame (true)
    T_color_depth_believed: np.ndarray  # what the sensor uses to register depth into colour
    exposure_skew: float  # s, depth after colour
    T_body_camera_error: np.ndarray  # (4, 4): stored T_body_camera = true @ this

    @classmethod
    def draw(cls, rng: np.random.Generator, focal_px: float) -> RealisticSensor:
        baseline = float(rng.uniform(*DEPTH_BASELINE))
        T_cd = np.eye(4)
        T_cd[0, 3] = baseline
        axis = rng.normal(size=3)
        axis[2] = 0.0  # about x or y: a shift of the image (a roll about the optical axis shifts less)
        axis /= np.linalg.norm(axis)
        R_err = Rotation.from_rotvec(axis * REGISTRATION_ERROR_PX / focal_px).as_matrix()
        T_bel = T_cd.copy()
        T_bel[:3, :3] = R_err
        skew = float(rng.uniform(*EXPOSURE_SKEW))
        d = rng.normal(size=3)
        d *= rng.uniform(*CALIBRATION_ERROR[0]) / np.linalg.norm(d)
        a = rng.normal(size=3)
        a *= np.radians(rng.uniform(*CALIBRATION_ERROR[1])) / np.linalg.norm(a)
        E = np.eye(4)
        E[:3, :3] = Rotation.from_rotvec(a).as_matrix()
        E[:3, 3] = d
        return cls(T_cd, T_bel, skew, E)

    def registration_deg(self) -> list[float]:
        """The registration error as ``ctem calibrate`` estimates it: the rotation Q (about the colour camera's x
        and y, deg; rounded to 1e-6) with colour-frame point = Q @ point of the registered depth map. The sensor
        registers p' = R (p - t) + t for a true colour-frame point p, R the believed rotation, t the baseline:
        Q = R^T (the (I - R^T) t left over is below 0.1 mm)."""
        rv = np.degrees(Rotation.from_matrix(self.T_color_depth_believed[:3, :3].T).as_rotvec())
        return [round(float(rv[0]), 6), round(float(rv[1]), 6)]


def depth_view(yard, camera, T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometry only (no shading): (z-depth (H, W) float32 m, inf where nothing; incidence (H, W) radians)."""
    H, W = camera.height, camera.width
    R = T_world_camera[:3, :3].astype(np.float32)
    t = T_world_camera[:3, 3].astype(np.float32)
    d_cam, d_norm = yard._rays(camera)
    d_world = d_cam @ R.T
    hit = yard.raycast(np.broadcast_to(t, d_world.shape), d_world)
    z = hit["t_hit"]
    cosang = np.abs(np.sum(hit["primitive_normals"] * d_world, axis=1)) / d_norm
    inc = np.arccos(np.clip(cosang, 0.0, 1.0)).astype(np.float32)
    return z.reshape(H, W).astype(np.float32), inc.reshape(H, W)


def mix_edges(z: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Mixed pixels: on occluding edges (3x3 depth range above ``MIXED_JUMP`` of the depth) a share
    ``MIXED_SHARE`` of the pixels return a random blend of the nearest and farthest depth around them.
    Returns (depth, mixed mask)."""
    finite = np.isfinite(z) & (z > 0)
    zf = np.where(finite, z, 0.0).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(zf, k)
    lo = cv2.erode(np.where(finite, zf, np.float32(np.inf)), k)
    edge = finite & np.isfinite(lo) & (hi - lo > MIXED_JUMP * zf)
    mixed = edge & (rng.random(z.shape) < MIXED_SHARE)
    a = rng.random(z.shape).astype(np.float32)
    out = np.where(mixed, a * lo + (1 - a) * hi, z).astype(np.float32)
    return out, mixed


def register_depth(mm: np.ndarray, camera, T_color_depth: np.ndarray) -> np.ndarray:
    """The sensor's registration: depth-camera depth (uint16 mm) -> colour-camera depth (uint16 mm) by moving
    every point with ``T_color_depth`` and splatting it to the nearest colour pixel (nearest point wins);
    one-pixel cracks between two close valid neighbours are closed (as the sensors' firmware does)."""
    H, W = mm.shape
    v, u = np.nonzero(mm > 0)
    z = mm[v, u].astype(np.float64) / DEPTH_SCALE
    K = camera.K
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    p = np.stack([x, y, z], 1) @ T_color_depth[:3, :3].T + T_color_depth[:3, 3]
    ok = p[:, 2] > 1e-3
    p = p[ok]
    uc = np.floor(K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2] + 0.5).astype(np.int64)
    vc = np.floor(K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2] + 0.5).astype(np.int64)
    inside = (uc >= 0) & (uc < W) & (vc >= 0) & (vc < H)
    idx = vc[inside] * W + uc[inside]
    zc = np.round(p[inside, 2] * DEPTH_SCALE)
    out = np.full(H * W, np.inf)
    np.minimum.at(out, idx, zc)
    out = np.where(np.isfinite(out), out, 0.0).reshape(H, W)
    for axis in (1, 0):  # close one-pixel cracks between close neighbours
        a = np.roll(out, 1, axis)
        b = np.roll(out, -1, axis)
        crack = (out == 0) & (a > 0) & (b > 0) & (np.abs(a - b) < 0.02 * np.maximum(a, b))
        out[crack] = np.round((a[crack] + b[crack]) / 2)
    return np.clip(out, 0, 65535).astype(np.uint16)


REALISTIC_RANGE = 5.0
"""m: the realistic sensor's returns end here (active-stereo and time-of-flight RGB-D cameras are specified to
3-6 m; the far field of the yard beyond it is a hole)."""
DARK_ALBEDO = 0.06
"""Linear luminance of the colour image below which the realistic sensor returns nothing: dark surfaces absorb the
projector's infrared (dark rock, shadowed gaps between stones)."""
FOOTPRINT_CORNER = 1.6
"""The realistic depth footprint is a hexagon-like shape inside the colour frame: with the frame's normalised
coordinates x, y in [-1, 1], pixels where |x| + |y| exceeds this have no depth (the four corners, 4 x 0.08 = 8 %
of the frame; an Azure Kinect's narrow-field depth is a hexagon that leaves the colour frame's corners empty)."""


def realistic_holes(mm: np.ndarray, color_linear: np.ndarray) -> np.ndarray:
    """The realistic sensor's holes of a real kind on registered depth (uint16 mm, colour frame): the far field
    beyond ``REALISTIC_RANGE``, dark surfaces (``DARK_ALBEDO`` of the rendered linear colour (H, W, 3)) and the
    footprint's corners (``FOOTPRINT_CORNER``). Returns a copy."""
    H, W = mm.shape
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    x = (x + 0.5) / (W / 2) - 1.0
    y = (y + 0.5) / (H / 2) - 1.0
    lost = np.abs(x) + np.abs(y) > FOOTPRINT_CORNER
    lost |= mm > REALISTIC_RANGE * DEPTH_SCALE
    lost |= np.asarray(color_linear, np.float32).mean(axis=2) < DARK_ALBEDO
    return np.where(lost, np.uint16(0), mm)
