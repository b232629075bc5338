"""SE(3) on arrays: 4x4 homogeneous transforms, batched over leading dimensions.

``T_a_b`` maps points expressed in frame *b* into frame *a*: ``p_a = R p_b + t``.
Rotations use :mod:`scipy.spatial.transform`; quaternions are (x, y, z, w) (scipy's scalar-last order).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation and (..., 3) translation -> (..., 4, 4) transform."""
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64)
    T = np.zeros(np.broadcast_shapes(R.shape[:-2], t.shape[:-1]) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms (exact: R^T, -R^T t)."""
    T = np.asarray(T, np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def compose(*Ts: np.ndarray) -> np.ndarray:
    """``compose(A, B, C) = A @ B @ C`` with broadcasting over leading dimensions."""
    out = np.asarray(Ts[0], np.float64)
    for T in Ts[1:]:
        out = out @ np.asarray(T, np.float64)
    return out


def relative(T_world_a: np.ndarray, T_world_b: np.ndarray) -> np.ndarray:
    """``T_b_a = inv(T_world_b) @ T_world_a``: maps points of frame *a* into frame *b*."""
    return invert(T_world_b) @ np.asarray(T_world_a, np.float64)


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (..., 3) points; returns (..., 3)."""
    T = np.asarray(T, np.float64)
    points = np.asarray(points, np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def from_quat_trans(pose7: np.ndarray) -> np.ndarray:
    """(..., 7) = tx ty tz qx qy qz qw -> (..., 4, 4)."""
    pose7 = np.asarray(pose7, np.float64)
    flat = pose7.reshape(-1, 7)
    R = Rotation.from_quat(flat[:, 3:7]).as_matrix()
    return make(R, flat[:, :3]).reshape(pose7.shape[:-1] + (4, 4))


def to_quat_trans(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 7) = tx ty tz qx qy qz qw, unit quaternions with w >= 0 for a single pose.

    For a trajectory use :func:`ctem.geometry.rotation.continuous` to make the signs continuous.
    """
    T = np.asarray(T, np.float64)
    flat = T.reshape(-1, 4, 4)
    q = Rotation.from_matrix(flat[:, :3, :3]).as_quat()
    q[q[:, 3] < 0] *= -1.0
    out = np.concatenate([flat[:, :3, 3], q], axis=1)
    return out.reshape(T.shape[:-2] + (7,))
