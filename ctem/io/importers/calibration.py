"""The calibration file of an RGB-D rig (schema ``calibration``): K, depth scale, T_body_camera, clock offset.

::

    {"version": 1, "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "width": 640, "height": 480,
     "depth_scale": 1000.0, "T_body_camera": [[1, 0, 0, 0], ...], "clock_offset": 0.0}

``width``/``height`` are optional (checked against the images when present), ``T_body_camera`` defaults to
the identity (poses are camera poses), ``clock_offset`` to 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.io.recording import CameraInfo
from ctem.io.schema import read_json, write_json

SCHEMA = "calibration"


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray
    depth_scale: float
    width: int | None = None
    height: int | None = None
    T_body_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    clock_offset: float = 0.0
    where: str = "calibration"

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
        return CameraInfo(K=np.asarray(self.K, np.float64), width=width, height=height,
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
        return out

    def save(self, path: Path | str) -> None:
        write_json(path, self.to_json(), SCHEMA)


def read_calibration(path: Path | str) -> Calibration:
    """Read and check a calibration file."""
    obj = read_json(path, SCHEMA)
    K = np.asarray(obj["K"], np.float64)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise CtemError(f"{path}: field K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with positive fx, fy")
    T = np.asarray(obj.get("T_body_camera", np.eye(4)), np.float64)
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or abs(np.linalg.det(R) - 1) > 1e-6 or \
            not np.allclose(T[3], [0, 0, 0, 1]):
        raise CtemError(f"{path}: field T_body_camera is not a rigid transform (rotation not orthonormal or "
                        "last row not 0 0 0 1)")
    return Calibration(K=K, depth_scale=float(obj["depth_scale"]), width=obj.get("width"), height=obj.get("height"),
                       T_body_camera=T, clock_offset=float(obj.get("clock_offset", 0.0)), where=str(path))
