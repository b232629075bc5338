"""Camera poses for label propagation: the recording's mocap at the frame stamps, denoised.

Motion capture jitters from sample to sample (a few hundredths of a degree, a fraction of a millimetre);
interpolating between the two samples around a frame stamp passes that jitter on, and 0.1 degree is more
than a pixel at 540x960. Here the pose at a camera stamp ``t`` is instead the value at ``t`` of a local
quadratic least-squares fit over the mocap samples within ``half_window`` seconds: translation directly,
rotation as rotation vectors relative to the interpolated pose (small angles). A quadratic follows a rover's
smooth accelerations; over 49 samples (0.2 s at 120 Hz either side) it divides white jitter by about 4
(on the synthetic yard at 540x960: boundary errors 0.42 % with plain interpolation, 0.20 % at 0.1 s, 0.15 % at
0.2 s, 0.12 % with the true poses).
``half_window = 0`` (or fewer than 5 samples in the window) gives the plain interpolated pose.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.io.recording import Recording

MIN_SAMPLES = 5


def smoothed_camera_poses(
    recording: Recording, clock_offset: float | None = None, half_window: float = 0.2, frames: np.ndarray | None = None
) -> np.ndarray:
    """(n, 4, 4) ``T_world_camera`` of ``frames`` (all by default) with denoised mocap (see the module doc).

    Frames outside the mocap coverage raise the same error as :meth:`Recording.camera_poses`.
    """
    idx = np.arange(recording.num_frames) if frames is None else np.atleast_1d(np.asarray(frames, int))
    plain = recording.camera_poses(idx, clock_offset=clock_offset)  # checks coverage, gives the reference
    if half_window <= 0:
        return plain
    offset = recording.info.clock_offset if clock_offset is None else float(clock_offset)
    T_bc = recording.info.T_body_camera
    T_cb = np.linalg.inv(T_bc)
    stamps = recording.mocap_stamps
    trans = recording.mocap_poses[:, :3]
    rots = Rotation.from_quat(recording.mocap_poses[:, 3:7])
    out = plain.copy()
    for j, t in enumerate(recording.stamps[idx] + offset):
        lo = int(np.searchsorted(stamps, t - half_window, side="left"))
        hi = int(np.searchsorted(stamps, t + half_window, side="right"))
        if hi - lo < MIN_SAMPLES:
            continue
        dt = stamps[lo:hi] - t
        A = np.stack([np.ones_like(dt), dt, dt * dt], axis=1)
        body = plain[j] @ T_cb  # T_world_body at t, interpolated
        R0 = Rotation.from_matrix(body[:3, :3])
        delta = (R0.inv() * rots[lo:hi]).as_rotvec()  # (m, 3), small
        coef, *_ = np.linalg.lstsq(A, np.concatenate([trans[lo:hi], delta], axis=1), rcond=None)
        T_wb = np.eye(4)
        T_wb[:3, :3] = (R0 * Rotation.from_rotvec(coef[0, 3:])).as_matrix()
        T_wb[:3, 3] = coef[0, :3]
        out[j] = T_wb @ T_bc
    return out
