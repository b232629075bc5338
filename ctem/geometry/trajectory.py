"""Pose interpolation at arbitrary stamps and the camera pose chain.

Translation is interpolated linearly, rotation by SLERP (scipy). A stamp outside the mocap coverage, or in
a gap between mocap samples longer than ``max_gap`` seconds, is a clear error naming the stamp.

The pose-gap rule (:func:`pose_gap_limit`): unless given, ``max_gap`` follows the stream, ``POSE_GAP_FACTOR``
(3) times its median sample interval, at least ``MIN_POSE_GAP`` (0.1 s). A 120-360 Hz motion-capture stream
may then skip samples for 0.1 s; poses that come one per camera frame (10-12 Hz) may be three intervals apart
(0.3 s at 10 Hz, 0.25 s at 12 Hz), so that one late or lost sample does not cost frames.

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

POSE_GAP_FACTOR = 3.0
"""The allowed pose gap: this many times the stream's median sample interval (:func:`pose_gap_limit`)."""
MIN_POSE_GAP = 0.1
"""s: the allowed pose gap is never below this (:func:`pose_gap_limit`)."""


def pose_gap_limit(stamps: np.ndarray) -> float:
    """The pose-gap rule: ``max(MIN_POSE_GAP, POSE_GAP_FACTOR * median interval)`` of (M,) sorted stamps, s."""
    d = np.diff(np.asarray(stamps, np.float64))
    d = d[np.isfinite(d) & (d > 0)]
    return max(MIN_POSE_GAP, POSE_GAP_FACTOR * float(np.median(d))) if d.size else MIN_POSE_GAP


def gap_rule_text(stamps: np.ndarray) -> str:
    """How :func:`pose_gap_limit` came to its value, for messages."""
    d = np.diff(np.asarray(stamps, np.float64))
    med = float(np.median(d)) if d.size else float("nan")
    return (f"{pose_gap_limit(stamps):.3f} s, the rule: {POSE_GAP_FACTOR:g} x the median pose interval "
            f"{med:.4f} s, at least {MIN_POSE_GAP:g} s")


@dataclass
class PoseTrajectory:
    """Timed poses: ``stamps`` (M,) strictly increasing seconds, ``poses`` (M, 7) tx ty tz qx qy qz qw;
    ``max_gap`` None: the pose-gap rule of the stream (:func:`pose_gap_limit`)."""

    stamps: np.ndarray
    poses: np.ndarray
    max_gap: float | None = None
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
        self.gap_rule = f"max_gap {self.max_gap:.3f} s" if self.max_gap is not None else \
            f"max_gap {gap_rule_text(self.stamps)}"
        if self.max_gap is None:
            self.max_gap = pose_gap_limit(self.stamps)
        elif not self.max_gap > 0:
            raise CtemError(f"{self.name}: max_gap must be a positive number of seconds, got {self.max_gap}")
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
                            f"{self.gap_rule}")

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
