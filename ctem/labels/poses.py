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

The half-window can be chosen by the data (:func:`choose_half_window`, ``pose_smoothing="auto"``): each
candidate in ``HALF_WINDOWS`` predicts every pose sample from the others (leave-one-out cross-validation:
the local quadratic fit without the sample, or for 0 the interpolation of its two neighbours), and the
smallest half-window whose mean squared prediction error is within ``CV_SLACK`` of the best wins. Jittery
120 Hz mocap of a smoothly driving rover is best predicted by a wide fit (the noise averages out); frame-rate
camera poses from tracking, nearly noise-free but with hand-held motion, by plain interpolation.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.io.recording import Recording

MIN_SAMPLES = 5
HALF_WINDOWS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
"""Half-windows (s) that ``pose_smoothing="auto"`` chooses from."""
CV_SLACK = 0.02
"""The smallest half-window whose cross-validation error is within this share of the best one is chosen."""
LEVER = 2.0
"""Metres that turn a rotation error (rad) into a translation-like error in the cross-validation (a point at
about this distance moves by angle x LEVER: the rover's camera sees the ground 1-3 m away)."""
CV_SAMPLES = 400
"""Pose samples (evenly spread over the frames' time span) that the cross-validation predicts."""
FIT_CHUNK = 2048
"""Frames whose fits are solved together (memory: about 300 bytes per frame and window sample, 45 MB for
2048 frames at 0.3 s of 120 Hz mocap)."""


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
    t = recording.stamps[idx] + offset
    lo = np.searchsorted(stamps, t - half_window, side="left")
    hi = np.searchsorted(stamps, t + half_window, side="right")
    fit = np.flatnonzero(hi - lo >= MIN_SAMPLES)  # else: the plain interpolated pose
    out = plain.copy()
    for c in range(0, fit.size, FIT_CHUNK):
        f = fit[c : c + FIT_CHUNK]
        out[f] = _local_fits(stamps, trans, rots, t[f], lo[f], hi[f], plain[f] @ T_cb) @ T_bc
    return out


def _window_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every (window, sample) pair of the sample windows ``lo[w]:hi[w]`` (none empty), grouped by window:
    (owner, k), each (pairs,) int, the window and the sample index of each pair."""
    counts = hi - lo
    owner = np.repeat(np.arange(len(lo)), counts)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + np.repeat(lo, counts)
    return owner, k


def _fits_at_zero(dt: np.ndarray, Y: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(m, 6) the value at dt = 0 of each group's least-squares quadratic in dt: pairs (dt (pairs,), Y (pairs, 6))
    grouped by fit, each group from ``starts`` on (none empty, at least 3 distinct dt), by its 3x3 normal equations."""
    A = np.stack([np.ones_like(dt), dt, dt * dt], axis=1)  # (pairs, 3)
    AtA = np.add.reduceat(A[:, :, None] * A[:, None, :], starts, axis=0)
    AtY = np.add.reduceat(A[:, :, None] * Y[:, None, :], starts, axis=0)
    return np.linalg.solve(AtA, AtY)[:, 0]


def _local_fits(stamps: np.ndarray, trans: np.ndarray, rots: Rotation, t: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                body: np.ndarray) -> np.ndarray:
    """(n, 4, 4) T_world_body at the stamps ``t`` (n,): each the value at its stamp of the local quadratic fit
    over the samples ``lo[i]:hi[i]`` (at least MIN_SAMPLES), rotation relative to the interpolated ``body``
    (n, 4, 4). All fits at once: the windows' samples as (stamp, sample) pairs, grouped by stamp."""
    counts = hi - lo
    owner, k = _window_pairs(lo, hi)
    R0 = Rotation.from_matrix(body[:, :3, :3])
    Y = np.concatenate([trans[k], (R0[owner].inv() * rots[k]).as_rotvec()], axis=1)  # (pairs, 6), rotations small
    coef = _fits_at_zero(stamps[k] - t[owner], Y, np.r_[0, np.cumsum(counts)[:-1]])  # at each stamp: (n, 6)
    T_wb = np.tile(np.eye(4), (len(t), 1, 1))
    T_wb[:, :3, :3] = (R0 * Rotation.from_rotvec(coef[:, 3:])).as_matrix()
    T_wb[:, :3, 3] = coef[:, :3]
    return T_wb


def window_pairs_rotvecs(stamps: np.ndarray, rots: Rotation, sel: np.ndarray,
                         half_window: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (sample, neighbour) pairs of :func:`loo_errors` for the samples ``sel`` within ``half_window`` s, the
    sample itself left out, grouped by sample: (owner (pairs,) index into ``sel``, j (pairs,) the neighbour's
    index, (pairs, 3) rotation vector of ``R_sel^-1 R_j``). Made once for the largest half-window: a smaller one
    takes its subset, the same pairs with the same values (the rotations are most of the cost)."""
    sel = np.asarray(sel, np.int64)
    lo = np.searchsorted(stamps, stamps[sel] - half_window, side="left")
    hi = np.searchsorted(stamps, stamps[sel] + half_window, side="right")
    owner, j = _window_pairs(lo, hi)
    keep = j != sel[owner]
    owner, j = owner[keep], j[keep]
    return owner, j, (rots[sel[owner]].inv() * rots[j]).as_rotvec()


def loo_errors(stamps: np.ndarray, trans: np.ndarray, rots: Rotation, sel: np.ndarray, half_window: float,
               pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> float:
    """Mean squared leave-one-out error (m^2, rotation as LEVER x angle) of predicting the samples ``sel`` from
    their neighbours by the half-window's estimator (see :func:`choose_half_window`).

    All samples at once: every (sample, neighbour) pair's relative rotation vector in one batch (``pairs``: those
    of :func:`window_pairs_rotvecs` for this or a larger half-window, made once for several), and each sample's
    quadratic least-squares fit by its 3x3 normal equations (the same fit as ``lstsq``: the windows hold at least
    ``MIN_SAMPLES`` distinct stamps)."""
    n = len(stamps)
    sel = np.asarray(sel, np.int64)
    if half_window > 0:
        lo = np.searchsorted(stamps, stamps[sel] - half_window, side="left")
        hi = np.searchsorted(stamps, stamps[sel] + half_window, side="right")
    else:
        lo, hi = sel, sel + 1
    fit = (hi - lo - 1) >= MIN_SAMPLES  # else: the plain interpolation of the two neighbours
    inner = ~fit & (sel > 0) & (sel < n - 1)
    sq = np.zeros(len(sel))
    if inner.any():
        i = sel[inner]
        a = (stamps[i] - stamps[i - 1]) / (stamps[i + 1] - stamps[i - 1])
        pt = (1 - a)[:, None] * trans[i - 1] + a[:, None] * trans[i + 1]
        inv = rots[i].inv()
        pr = (1 - a)[:, None] * (inv * rots[i - 1]).as_rotvec() + a[:, None] * (inv * rots[i + 1]).as_rotvec()
        sq[inner] = np.sum((pt - trans[i]) ** 2, axis=1) + LEVER**2 * np.sum(pr**2, axis=1)
    if fit.any():
        owner, j, rv = pairs if pairs is not None else window_pairs_rotvecs(stamps, rots, sel, half_window)
        t = stamps[sel[owner]]
        use = fit[owner] & (stamps[j] >= t - half_window) & (stamps[j] <= t + half_window)  # the window's pairs
        owner, j, rv, t = owner[use], j[use], rv[use], t[use]
        Y = np.concatenate([trans[j], rv], axis=1)  # (pairs, 6)
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])  # pairs are grouped by sample, none empty
        coef = _fits_at_zero(stamps[j] - t, Y, starts)  # the fit's value at the sample's stamp
        i = sel[fit]
        sq[fit] = np.sum((coef[:, :3] - trans[i]) ** 2, axis=1) + LEVER**2 * np.sum(coef[:, 3:] ** 2, axis=1)
    counted = fit | inner
    return float(sq[counted].sum()) / max(1, len(sel))


def choose_half_window(recording: Recording, clock_offset: float | None = None) -> tuple[float, dict[str, float]]:
    """The half-window (s) that best predicts the recording's pose stream (leave-one-out over the samples in
    the frames' time span, see the module doc), and the cross-validation RMS error (mm) of each candidate."""
    offset = recording.info.clock_offset if clock_offset is None else float(clock_offset)
    stamps = np.asarray(recording.mocap_stamps, np.float64)
    trans = recording.mocap_poses[:, :3].astype(np.float64)
    rots = Rotation.from_quat(recording.mocap_poses[:, 3:7])
    t_frames = recording.stamps + offset
    span = np.flatnonzero((stamps >= t_frames.min()) & (stamps <= t_frames.max()))
    if len(span) < 3:
        span = np.arange(len(stamps))
    sel = span[np.unique(np.linspace(0, len(span) - 1, min(CV_SAMPLES, len(span))).round().astype(int))]
    pairs = window_pairs_rotvecs(stamps, rots, sel, max(HALF_WINDOWS))  # every window's pairs: a subset
    errors = {h: loo_errors(stamps, trans, rots, sel, h, pairs) for h in HALF_WINDOWS}
    best = min(errors.values())
    chosen = min(h for h, e in errors.items() if e <= best * (1 + CV_SLACK))
    return float(chosen), {f"{h:g}": round(float(np.sqrt(e)) * 1000.0, 4) for h, e in errors.items()}
