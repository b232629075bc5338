"""Pose interpolation at arbitrary stamps and the camera pose chain.

Translation is interpolated linearly, rotation by SLERP (scipy). A stamp outside the mocap coverage, or in
a gap between mocap samples longer than ``max_gap`` seconds, is a clear error naming the stamp.

Camera chain: ``T_world_camera(t) = T_world_body(t + clock_offset) @ T_body_camera``, where ``t`` is the
camera's clock and ``t + clock_offset`` the mocap clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ctem.errors import CtemError
from ctem.geometry.rotation import continuous
from ctem.geometry.se3 import make


@dataclass
class PoseTrajectory:
    """Timed poses: ``stamps`` (M,) strictly increasing seconds, ``poses`` (M, 7) tx ty tz qx qy qz qw."""

    stamps: np.ndarray
    poses: np.ndarray
    max_gap: float = 0.1
    name: str = "mocap"

    def __post_init__(self) -> None:
        self.stamps = np.asarray(self.stamps, np.float64)
        self.poses = np.asarray(self.poses, np.float64)
        if self.stamps.ndim != 1 or self.poses.shape != (len(self.stamps), 7):
            raise CtemError(f"{self.name}: stamps (M,) and poses (M, 7) expected, got {self.stamps.shape} "
                            f"and {self.poses.shape}")
        if len(self.stamps) < 2:
            raise CtemError(f"{self.name}: at least two poses are needed to interpolate")
        if not np.all(np.diff(self.stamps) > 0):
            i = int(np.argmin(np.diff(self.stamps) > 0)) + 1
            raise CtemError(f"{self.name}: stamps must be strictly increasing (index {i})")
        q = continuous(self.poses[:, 3:7])
        self._slerp = Slerp(self.stamps, Rotation.from_quat(q))

    @property
    def start(self) -> float:
        return float(self.stamps[0])

    @property
    def end(self) -> float:
        return float(self.stamps[-1])

    def check(self, t: np.ndarray) -> None:
        """Raise CtemError if any stamp is outside the coverage or inside a gap longer than max_gap."""
        t = np.atleast_1d(np.asarray(t, np.float64))
        outside = (t < self.start) | (t > self.end) | ~np.isfinite(t)
        if np.any(outside):
            bad = float(t[np.argmax(outside)])
            raise CtemError(f"{self.name}: stamp {bad:.6f} s is outside the pose coverage "
                            f"[{self.start:.6f}, {self.end:.6f}] s")
        i = np.clip(np.searchsorted(self.stamps, t, side="right"), 1, len(self.stamps) - 1)
        gap = self.stamps[i] - self.stamps[i - 1]
        exact = (t == self.stamps[i - 1]) | (t == self.stamps[i])
        in_gap = (gap > self.max_gap) & ~exact
        if np.any(in_gap):
            k = int(np.argmax(in_gap))
            raise CtemError(f"{self.name}: stamp {t[k]:.6f} s falls in a pose gap of {gap[k]:.3f} s "
                            f"({self.stamps[i[k] - 1]:.6f} to {self.stamps[i[k]]:.6f}), longer than "
                            f"max_gap {self.max_gap:.3f} s")

    def interpolate(self, t: np.ndarray) -> np.ndarray:
        """(n,) stamps -> (n, 4, 4) poses (a scalar stamp gives (4, 4))."""
        scalar = np.ndim(t) == 0
        t = np.atleast_1d(np.asarray(t, np.float64))
        self.check(t)
        R = self._slerp(t).as_matrix()
        trans = np.stack([np.interp(t, self.stamps, self.poses[:, k]) for k in range(3)], axis=-1)
        T = make(R, trans)
        return T[0] if scalar else T


def camera_poses(
    trajectory: PoseTrajectory, stamps: np.ndarray, T_body_camera: np.ndarray, clock_offset: float = 0.0
) -> np.ndarray:
    """``T_world_camera`` (n, 4, 4) at camera stamps (n,): ``T_world_body(t + clock_offset) @ T_body_camera``."""
    T_wb = trajectory.interpolate(np.atleast_1d(np.asarray(stamps, np.float64)) + clock_offset)
    return T_wb @ np.asarray(T_body_camera, np.float64)
