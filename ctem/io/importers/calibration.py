"""The calibration file of an RGB-D rig (schema ``calibration``): K, depth scale, T_body_camera, clock offset.

::

    {"version": 1, "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "width": 640, "height": 480,
     "depth_scale": 1000.0, "T_body_camera": [[1, 0, 0, 0], ...], "clock_offset": 0.0}

``width``/``height`` are optional (checked against the images when present), ``T_body_camera`` defaults to
the identity (poses are camera poses), ``clock_offset`` to 0.

``distortion`` (optional): OpenCV's lens model, ``{"k1": .., "k2": .., "p1": .., "p2": .., "k3": .., "k4": ..,
"k5": .., "k6": ..}`` (absent coefficients are 0; k4-k6 are the rational model's denominator). A calibration with
distortion makes the import undistort every frame (:class:`Undistortion`): colour bilinear, depth nearest
neighbour (depths are never blended), both onto the pinhole camera ``cv2.getOptimalNewCameraMatrix`` gives with
alpha 0 (every output pixel sees the scene, none is an empty border); that K, not the file's, is the recording's.
Coefficients that are not finite, or a radial model that folds the frame (r_d(r) not increasing up to the
frame's corner radius, checked numerically), are an error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.io.atomic import check_overwrite
from ctem.io.csvfile import is_number
from ctem.io.recording import CameraInfo
from ctem.io.schema import dumps, read_json, validate, write_json

SCHEMA = "calibration"
MAX_DEPTH_SCALE = 1e6
"""Largest depth_scale (depth units per metre) accepted: micrometres (uint16 depth then spans 6.5 cm)."""
DISTORTION_KEYS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
"""OpenCV's order of the distortion coefficients (``cv2.undistort``'s ``distCoeffs``)."""


def radial_fold(coeffs: np.ndarray, r_corner: float) -> float | None:
    """Where the radial model of (8,) OpenCV ``coeffs`` folds: the smallest undistorted normalised radius at
    which r_d(r) = r (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6) stops increasing (or its
    denominator reaches 0), if that happens before the frame is covered: before r reaches ``r_corner`` or
    before r_d does; None when the model is monotonic over the frame. Sampled on 20 001 radii up to
    4 x ``r_corner`` (tangential terms, small by construction, are left out of the check)."""
    k1, k2, _, _, k3, k4, k5, k6 = (float(c) for c in coeffs)
    r = np.linspace(0.0, 4.0 * r_corner, 20001)
    r2 = r * r
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    with np.errstate(divide="ignore", invalid="ignore"):
        rd = r * num / den
    bad = (den <= 0) | ~np.isfinite(rd)
    bad[1:] |= np.diff(rd) <= 0
    if not np.any(bad):
        return None
    k = int(np.argmax(bad))
    if r[k] <= r_corner or float(np.max(rd[:k], initial=0.0)) < r_corner:
        return float(r[k])
    return None


@dataclass(frozen=True)
class Undistortion:
    """Resampling of distorted frames onto the pinhole camera ``K`` (3, 3): ``map_x``, ``map_y`` (H, W) float32
    source pixel of every output pixel (``cv2.initUndistortRectifyMap``)."""

    K: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray

    def color(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8, bilinear."""
        return cv2.remap(image, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def nearest(self, image: np.ndarray) -> np.ndarray:
        """Depth or labels (H, W): nearest neighbour (no value is blended), 0 outside the source."""
        return cv2.remap(image, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray
    depth_scale: float
    width: int | None = None
    height: int | None = None
    T_body_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    clock_offset: float = 0.0
    where: str = "calibration"
    distortion: np.ndarray | None = None  # (8,) in DISTORTION_KEYS order; None: an undistorted camera

    def undistortion(self, width: int, height: int, where: str = "") -> Undistortion | None:
        """The undistortion of ``width`` x ``height`` frames (None without distortion); a model that folds the
        frame is a CtemError naming ``where`` (the frame) and the field."""
        if self.distortion is None or not np.any(self.distortion):
            return None
        D = np.asarray(self.distortion, np.float64)
        K = np.asarray(self.K, np.float64)
        u = np.array([-0.5, width - 0.5]) - K[0, 2]
        v = np.array([-0.5, height - 0.5]) - K[1, 2]
        r_corner = float(np.max(np.hypot(u[:, None] / K[0, 0], v[None, :] / K[1, 1])))
        fold = radial_fold(D, r_corner)
        if fold is not None:
            raise CtemError(f"{where or self.where}: {self.where}: field distortion folds the image: the radial "
                            f"model r_d(r) stops increasing at r = {fold:.3f}, inside the frame (corner radius "
                            f"{r_corner:.3f} in normalised coordinates); check the coefficients and their order "
                            f"({', '.join(DISTORTION_KEYS)})")
        newK, _ = cv2.getOptimalNewCameraMatrix(K, D, (width, height), 0.0, (width, height))
        if not (np.all(np.isfinite(newK)) and newK[0, 0] > 0 and newK[1, 1] > 0):
            raise CtemError(f"{where or self.where}: {self.where}: field distortion: no pinhole camera covers the "
                            "undistorted frame (the model is degenerate)")
        mx, my = cv2.initUndistortRectifyMap(K, D, None, newK, (width, height), cv2.CV_32FC1)
        return Undistortion(np.asarray(newK, np.float64), mx, my)

    def camera_info(self, width: int, height: int, where: str = "") -> CameraInfo:
        """The recording's camera attributes for images of ``width`` x ``height`` (checked if the file says)."""
        if (self.width is not None and self.width != width) or (self.height is not None and self.height != height):
            raise CtemError(f"{where or self.where}: images are {width}x{height} (WxH) but {self.where} says "
                            f"{self.width}x{self.height}")
        PinholeCamera(self.K, width, height)  # validates K
        T = np.asarray(self.T_body_camera, np.float64)
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise CtemError(f"{self.where}: field T_body_camera is not a rigid transform")
        und = self.undistortion(width, height, where)
        K = und.K if und is not None else np.asarray(self.K, np.float64)
        return CameraInfo(K=K, width=width, height=height,
                          depth_scale=float(self.depth_scale), T_body_camera=T, clock_offset=float(self.clock_offset))

    def to_json(self) -> dict:
        out = {"version": 1, "K": np.asarray(self.K).tolist()}
        if self.width is not None:
            out["width"] = int(self.width)
        if self.height is not None:
            out["height"] = int(self.height)
        out["depth_scale"] = float(self.depth_scale)
        out["T_body_camera"] = np.asarray(self.T_body_camera).tolist()
        out["clock_offset"] = float(self.clock_offset)
        if self.distortion is not None:
            out["distortion"] = {k: float(v) for k, v in zip(DISTORTION_KEYS, self.distortion, strict=True)}
        return out

    def save(self, path: Path | str) -> None:
        write_json(path, self.to_json(), SCHEMA)


def read_calibration(path: Path | str) -> Calibration:
    """Read and check a calibration file."""
    obj = read_json(path, SCHEMA)  # a regular file; NaN, Infinity and 1e400 refused there, naming the field
    with np.errstate(over="ignore", invalid="ignore"):  # finite but absurd (1e308): refused below, no warning
        return calibration_from_json(obj, path)


def calibration_from_json(obj: dict, path: Path | str) -> Calibration:
    """Check a calibration object (valid against the schema) read from ``path``."""
    K = np.asarray(obj["K"], np.float64)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise CtemError(f"{path}: field K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with positive fx, fy")
    T = np.asarray(obj.get("T_body_camera", np.eye(4)), np.float64)
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or abs(np.linalg.det(R) - 1) > 1e-6 or \
            not np.allclose(T[3], [0, 0, 0, 1]):
        raise CtemError(f"{path}: field T_body_camera is not a rigid transform (rotation not orthonormal or "
                        "last row not 0 0 0 1)")
    numbers = {"K": K, "depth_scale": obj["depth_scale"], "T_body_camera": T,
               "clock_offset": obj.get("clock_offset", 0)}
    dist = obj.get("distortion")
    D = None if dist is None else np.array([dist.get(k, 0.0) for k in DISTORTION_KEYS], np.float64)
    if D is not None:
        numbers.update({f"distortion/{k}": v for k, v in zip(DISTORTION_KEYS, D, strict=True)})
    for name, value in numbers.items():
        if not np.all(np.isfinite(np.asarray(value, np.float64))):
            raise CtemError(f"{path}: field {name} is not finite")
    if not 0 < float(obj["depth_scale"]) <= MAX_DEPTH_SCALE:  # beyond it every depth pixel would read ~0 m
        raise CtemError(f"{path}: field depth_scale {obj['depth_scale']} is out of range (0, {MAX_DEPTH_SCALE:g}] "
                        "units per metre")
    return Calibration(K=K, depth_scale=float(obj["depth_scale"]), width=obj.get("width"), height=obj.get("height"),
                       T_body_camera=T, clock_offset=float(obj.get("clock_offset", 0.0)), where=str(path),
                       distortion=D)


def _text_matrix(path: Path, shape: tuple[int, ...] | None, what: str) -> np.ndarray:
    """Numbers of a whitespace- or comma-separated text file (checked finite, and of ``shape`` when given)."""

    if not path.is_file():
        raise CtemError(f"{path}: file not found")
    if path.stat().st_size > 1 << 16:
        raise CtemError(f"{path}: {what} file is {path.stat().st_size} bytes, too large for a few numbers")
    rows = [line.replace(",", " ").split() for line in path.read_text(errors="replace").splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("#")]
    for n, r in enumerate(rows, 1):
        bad = [x for x in r if not is_number(x)]
        if bad:
            raise CtemError(f"{path}: {what}: {bad[0]!r} is not a number (row {n})")
    a = np.array([float(x) for r in rows for x in r])
    if shape is not None:
        if a.size != int(np.prod(shape)):
            raise CtemError(f"{path}: {what} must hold {int(np.prod(shape))} numbers ({'x'.join(map(str, shape))}), "
                            f"found {a.size}")
        a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        raise CtemError(f"{path}: {what} is not finite")
    return a


def calibration_from_text(K: Path | str, depth_scale: float, distortion: Path | str | None = None,
                          T_body_camera: Path | str | None = None, invert_T: bool = False, clock_offset: float = 0.0,
                          width: int | None = None, height: int | None = None) -> Calibration:
    """A calibration from the text files a dataset ships: a 3x3 ``K``, OpenCV ``distortion`` coefficients (4, 5 or 8
    numbers, OpenCV's order k1 k2 p1 p2 [k3 [k4 k5 k6]]), a 4x4 ``T_body_camera`` (camera-to-body; ``invert_T``
    when the file holds body-to-camera). The result is checked as :func:`read_calibration` checks a file."""
    Km = _text_matrix(Path(K), (3, 3), "K")
    D = None
    if distortion is not None:
        d = _text_matrix(Path(distortion), None, "distortion").ravel()
        if d.size not in (4, 5, 8):
            raise CtemError(f"{distortion}: distortion must hold 4, 5 or 8 numbers (OpenCV's order "
                            f"{' '.join(DISTORTION_KEYS)}), found {d.size}")
        D = np.zeros(8)
        D[:d.size] = d
    T = np.eye(4) if T_body_camera is None else _text_matrix(Path(T_body_camera), (4, 4), "T_body_camera")
    if invert_T:
        T = np.linalg.inv(T)
    calib = Calibration(K=Km, depth_scale=float(depth_scale), width=width, height=height, T_body_camera=T,
                        clock_offset=float(clock_offset), where=str(K), distortion=D)
    obj = json.loads(dumps(calib.to_json()))
    validate(obj, SCHEMA, str(K))
    return calibration_from_json(obj, K)


def write_calibration_from_text(out: Path | str, *, params, overwrite: bool = False) -> Calibration:
    """Write ``out`` (schema calibration) from the text files that ``params`` (a
    :class:`ctem.io.importers.params.MakeCalibrationParams`) names; refuse to replace ``out`` unless ``overwrite``."""
    check_overwrite(Path(out), overwrite)
    calib = calibration_from_text(params.K, params.depth_scale, params.distortion, params.T_body_camera,
                                  params.invert_T, params.clock_offset)
    calib.save(out)
    return calib
