"""Geometry: pinhole cameras, SE(3) transforms, quaternions and pose interpolation (pure functions).

Conventions: ``T_a_b`` is a (4, 4) (or (..., 4, 4)) homogeneous transform mapping points in frame *b* to
frame *a*. Quaternions are (x, y, z, w), unit norm. Camera frame: x right, y down, z forward. Pixel centres
at integer coordinates. Depth is z-depth in metres.
"""

from ctem.geometry.camera import PinholeCamera
from ctem.geometry.se3 import apply, compose, from_quat_trans, invert, make, relative, to_quat_trans
from ctem.geometry.trajectory import PoseTrajectory, camera_poses

__all__ = [
    "PinholeCamera",
    "PoseTrajectory",
    "apply",
    "camera_poses",
    "compose",
    "from_quat_trans",
    "invert",
    "make",
    "relative",
    "to_quat_trans",
]
