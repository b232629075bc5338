"""Pinhole camera model.

Pixel convention: the centre of pixel (u, v) = (column, row) is at integer coordinates; the image spans
[-0.5, W - 0.5) x [-0.5, H - 0.5). A camera-frame point (x, y, z), z forward, projects to
``u = fx x / z + cx``, ``v = fy y / z + cy``. Depth is z-depth (metres along the optical axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics ``K`` (3, 3) and image size."""

    K: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CtemError(f"camera: K must be a finite 3x3 matrix with positive focal lengths, got {K.tolist()}")
        if self.width <= 0 or self.height <= 0:
            raise CtemError(f"camera: image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "K", K)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> PinholeCamera:
        """A centred camera with square pixels and horizontal field of view ``hfov_deg``."""
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        K = np.array([[f, 0, (width - 1) / 2.0], [0, f, (height - 1) / 2.0], [0, 0, 1.0]])
        return cls(K, width, height)

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera resampled to ``width`` x ``height`` (pixel-centre convention respected)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return PinholeCamera(K, width, height)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) camera-frame points -> ((..., 2) pixel coordinates (u, v), (...,) depth z).

        Points with z <= 0 get NaN coordinates.
        """
        p = np.asarray(points, np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0, 1.0 / z, np.nan)
        u = self.fx * p[..., 0] * inv + self.cx
        v = self.fy * p[..., 1] * inv + self.cy
        return np.stack([u, v], axis=-1), z

    def backproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(..., 2) pixel coordinates and (...,) z-depth -> (..., 3) camera-frame points."""
        uv = np.asarray(uv, np.float64)
        z = np.asarray(depth, np.float64)
        x = (uv[..., 0] - self.cx) / self.fx * z
        y = (uv[..., 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=-1)

    def pixel_grid(self) -> np.ndarray:
        """(H, W, 2) pixel-centre coordinates (u, v)."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        return np.stack([u, v], axis=-1).astype(np.float64)

    def backproject_depth(self, depth: np.ndarray) -> np.ndarray:
        """(H, W) z-depth in metres -> (H, W, 3) camera-frame points (invalid depth gives z = 0 points)."""
        depth = np.asarray(depth, np.float64)
        if depth.shape != (self.height, self.width):
            raise CtemError(f"camera: depth of shape {depth.shape} does not match {self.height}x{self.width}")
        return self.backproject(self.pixel_grid(), depth)

    def rays(self) -> np.ndarray:
        """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre."""
        return self.backproject(self.pixel_grid(), np.ones((self.height, self.width)))

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...,) bool: the coordinates round to a pixel inside the image."""
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)
