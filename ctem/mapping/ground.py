"""The ground plane of a map: the rotation ``R_map_world`` that turns world "up" into the map's z axis.

Methods (``MapParams.ground``), and when each is used:

* ``world``: world z is up (``R_map_world`` = identity). The synthetic yard's world is z up, and so is any
  motion-capture world calibrated on the floor.
* ``poses``: up is the mean of the body z axis over the trial's mocap poses (ctem's body frame has z up, origin on
  the ground between the driving wheels): gravity as the rover's own attitude gives it, right for a rover on
  gentle ground whatever the world frame's orientation.
* ``fit``: a plane fitted by least squares (SVD) to the depth points of up to :data:`FIT_FRAMES` evenly spaced
  frames (every :data:`FIT_STRIDE`-th pixel), refitted :data:`FIT_ROUNDS` times to the points within
  :data:`FIT_INLIER` m of the last plane; the normal is turned towards the cameras. For recordings whose poses
  say nothing about gravity (a hand-held camera whose "body" is the camera).
* ``auto`` (the default): ``world`` when the poses' mean body z axis lies within :data:`AUTO_TOLERANCE_DEG` of world
  z (the yard, a rover under mocap), else ``fit``.

The map frame has the world's origin; ``R_map_world`` is the smallest rotation taking the found up direction to
z (so on a z-up world the map frame is the world frame exactly). Heights are map z in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.errors import CtemError

AUTO_TOLERANCE_DEG = 10.0
FIT_FRAMES = 8
FIT_STRIDE = 4
FIT_ROUNDS = 3
FIT_INLIER = 0.10


@dataclass(frozen=True)
class Ground:
    """The chosen ground plane: ``method`` (world, poses or fit), ``up`` (3,) world up direction (unit),
    ``R_map_world`` (3, 3), and ``note`` saying why."""

    method: str
    up: np.ndarray
    R_map_world: np.ndarray
    note: str

    @property
    def T_map_world(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_map_world
        return T


def rotation_to_up(up: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking unit vector ``up`` (3,) to +z."""
    up = np.asarray(up, np.float64)
    up = up / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    c = float(up @ z)
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    axis = np.cross(up, z)
    angle = np.arccos(np.clip(c, -1.0, 1.0))
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def poses_up(mocap_poses: np.ndarray) -> np.ndarray:
    """(M, 7) tx ty tz qx qy qz qw body-to-world poses -> (3,) unit mean body z axis in the world."""
    R = Rotation.from_quat(np.asarray(mocap_poses, np.float64)[:, 3:7]).as_matrix()
    up = R[:, :, 2].mean(axis=0)
    n = float(np.linalg.norm(up))
    if not n > 1e-6:
        raise CtemError("the poses' body z axes cancel out: no up direction from the poses")
    return up / n


def fit_plane(points: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """(n, 3) world points -> (3,) unit normal of the least-squares plane, refitted to its inliers, turned towards
    ``toward`` (3,) (the mean camera position)."""
    pts = np.asarray(points, np.float64)
    if len(pts) < 3:
        raise CtemError("too few depth points to fit a ground plane")
    keep = np.ones(len(pts), bool)
    normal = np.array([0.0, 0.0, 1.0])
    for _ in range(FIT_ROUNDS + 1):
        sel = pts[keep]
        if len(sel) < 3:
            break
        centre = sel.mean(axis=0)
        _, _, vt = np.linalg.svd(sel - centre, full_matrices=False)
        normal = vt[2]
        keep = np.abs((pts - centre) @ normal) <= FIT_INLIER
    if float((np.asarray(toward) - pts[keep].mean(axis=0)) @ normal) < 0:
        normal = -normal
    return normal / np.linalg.norm(normal)


def choose_ground(method: str, mocap_poses: np.ndarray, depth_points=None) -> Ground:
    """The ground plane by ``method`` (see the module). ``depth_points`` is a callable returning ((n, 3) world
    points, (3,) mean camera position), called only when a fit is needed."""
    if method in ("world", "auto", "poses"):
        up = poses_up(mocap_poses)
        tilt = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
        if method == "world":
            return Ground("world", np.array([0.0, 0.0, 1.0]), np.eye(3), "world z is up (asked for)")
        if method == "poses":
            return Ground("poses", up, rotation_to_up(up),
                          f"up = the poses' mean body z axis, {tilt:.2f} deg from world z")
        if tilt <= AUTO_TOLERANCE_DEG:
            return Ground("world", np.array([0.0, 0.0, 1.0]), np.eye(3),
                          f"auto: the poses' mean body z axis is {tilt:.2f} deg from world z (within "
                          f"{AUTO_TOLERANCE_DEG:g}): world z is up")
        note = f"auto: the poses' mean body z axis is {tilt:.2f} deg from world z: plane fitted to the depth"
    elif method == "fit":
        note = "plane fitted to the depth points (asked for)"
    else:
        raise CtemError(f"unknown ground method {method!r}")
    if depth_points is None:
        raise CtemError("a ground-plane fit needs depth points")
    pts, toward = depth_points()
    up = fit_plane(pts, toward)
    return Ground("fit", up, rotation_to_up(up), note)


__all__ = ["AUTO_TOLERANCE_DEG", "Ground", "choose_ground", "fit_plane", "poses_up", "rotation_to_up"]
