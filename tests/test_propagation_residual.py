"""Residual alignment, mixed pixels, filling pixels without depth, and the data-chosen pose smoothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import real_data
from scipy.spatial.transform import Rotation

from ctem.geometry.camera import PinholeCamera
from ctem.labels.poses import loo_errors
from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame
from ctem.labels.propagation.residual import (
    MAX_RESIDUAL,
    fill_depth,
    mixed_pixels,
    neighbour_search,
    refine_correspondence,
    to_gray,
)
from ctem.labels.propagation.warp import key_coordinates

NEW_METHOD = PropagationParams(residual_align=True, fill="flow", reject_mixed=True)
"""Issue 16's propagation (the defaults): residual alignment, flow fill, mixed pixels rejected."""
CAM = PinholeCamera(np.array([[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]]), 160, 120)


def _texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.5)
    g = (g - g.min()) / (g.max() - g.min())
    return np.repeat((g * 255).astype(np.uint8)[..., None], 3, axis=2)


def test_residual_alignment_recovers_a_planted_2px_registration_shift():
    H, W = CAM.height, CAM.width
    big = _texture(H + 20, W + 20)
    key_color = big[10 : 10 + H, 10 : 10 + W]
    target_color = big[10 : 10 + H, 12 : 12 + W]  # target(p) = key(p + (2, 0)): colour registered 2 px off
    depth = np.full((H, W), 2.0, np.float32)
    _, gx, gy = key_coordinates(depth, CAM, np.eye(4))
    key_depth = depth.ravel()
    x, y, moved = refine_correspondence(target_color, key_color, gx, gy, key_depth, 0.03)
    inner = np.zeros((H, W), bool)
    inner[15:-15, 15:-15] = True
    assert moved[inner].mean() > 0.9
    assert np.median(x[inner & moved] - gx[inner & moved]) == pytest.approx(2.0, abs=0.25)
    assert np.median(np.abs(y[inner & moved] - gy[inner & moved])) < 0.25
    assert np.all(x[~moved] == gx[~moved])  # where not moved: the geometric correspondence itself
    for resolution in ("full", "half"):  # both resolutions find it
        x2, _, m2 = refine_correspondence(target_color, key_color, gx, gy, key_depth, 0.03, resolution)
        assert np.median(x2[inner & m2] - gx[inner & m2]) == pytest.approx(2.0, abs=0.3)
    # the labels follow: stripes of labels on the key, the target sees them 2 px shifted
    label = ((np.arange(W)[None, :] // 8) % 6).astype(np.uint8).repeat(H, 0)
    truth = ((np.arange(W)[None, :] + 2) // 8 % 6).astype(np.uint8).repeat(H, 0)
    key = KeyFrame.build(0, label, depth, np.eye(4), color=key_color, depth_tol=0.03)
    plain = propagate_frame(depth, np.eye(4), 1, [key], CAM, replace(NEW_METHOD, residual_align=False))
    aligned = propagate_frame(depth, np.eye(4), 1, [key], CAM, NEW_METHOD, target_color=target_color)
    m = inner & (aligned.label != 255)
    assert np.mean(aligned.label[m] == truth[m]) > 0.97
    assert np.mean(plain.label[inner] == truth[inner]) < 0.8


def test_neighbour_search_takes_the_neighbour_position_that_matches_and_keeps_its_own_on_ties():
    H, W = CAM.height, CAM.width
    big = to_gray(_texture(H + 4, W + 4, 2))
    key = np.ascontiguousarray(big[2 : 2 + H, 2 : 2 + W])
    target = np.ascontiguousarray(big[2 : 2 + H, 3 : 3 + W])  # target(p) = key(p + (1, 0))
    u = np.broadcast_to(np.arange(W, dtype=np.float32)[None, :], (H, W)).copy()
    v = np.broadcast_to(np.arange(H, dtype=np.float32)[:, None], (H, W)).copy()
    x, y, err = neighbour_search(target, key, u, v)  # a flow of zero: one pixel short everywhere
    inner = (slice(3, -3), slice(3, -3))
    assert np.mean(x[inner] == u[inner] + 1) > 0.99  # the right-hand neighbour's position, exactly
    assert np.all(y[inner] == v[inner])
    assert np.median(err[inner]) == 0
    x0, y0, err0 = neighbour_search(key, key, u, v)  # already right: every pixel keeps its own (ties too)
    assert np.array_equal(x0, u) and np.array_equal(y0, v) and not err0.any()


def test_residual_correction_never_crosses_an_occluding_edge_nor_exceeds_its_bound():
    H, W = CAM.height, CAM.width
    big = _texture(H + 40, W + 80, 4)
    key_color = big[20 : 20 + H, 20 : 20 + W]
    # the target sees the key's texture shifted by 6 px: the images ask for a correction of 6 px everywhere
    target_color = big[20 : 20 + H, 26 : 26 + W]
    key_depth = np.full((H, W), 3.0, np.float32)
    key_depth[:, 80:] = 1.0  # the key sees a near surface from column 80 on
    _, gx, gy = key_coordinates(np.full((H, W), 3.0, np.float32), CAM, np.eye(4))
    x, y, moved = refine_correspondence(target_color, key_color, gx, gy, key_depth.ravel(), 0.03)
    assert moved[30:-30, 10:60].mean() > 0.9  # on the far surface, far from the edge: corrected
    crossing = moved & (gx < 80) & (x >= 79.5)  # a far-surface correspondence moved onto the near one
    assert not crossing.any()
    assert np.all(np.hypot(x - gx, y - gy)[moved] <= MAX_RESIDUAL)
    # a planted correction beyond the bound is refused
    far = big[20 : 20 + H, 20 + int(MAX_RESIDUAL) + 8 : 20 + int(MAX_RESIDUAL) + 8 + W]
    flat = np.full((H, W), 3.0, np.float32).ravel()
    x3, _, m3 = refine_correspondence(np.ascontiguousarray(far), key_color, gx, gy, flat, 0.03)
    assert np.all(np.hypot(x3 - gx, 0)[m3] <= MAX_RESIDUAL)


def _edge_scene():
    """A fronto-parallel step: left half at 1 m (class 1), right half at 3 m (class 2), with a 2-pixel band of
    mixed depths between, seen by key and target from the same place."""
    H, W = CAM.height, CAM.width
    depth = np.full((H, W), 3.0, np.float32)
    depth[:, : W // 2] = 1.0
    rng = np.random.default_rng(3)
    band = slice(W // 2 - 1, W // 2 + 1)
    depth[:, band] = rng.uniform(1.3, 2.6, (H, 2)).astype(np.float32)
    label = np.full((H, W), 2, np.uint8)
    label[:, : W // 2] = 1
    return depth, label


def test_mixed_pixels_never_carry_a_label_across_an_occluding_edge():
    depth, label = _edge_scene()
    H, W = depth.shape
    assert mixed_pixels(depth, 0.03)[:, W // 2 - 1 : W // 2 + 1].all()
    color = _texture(H, W, 1)
    key = KeyFrame.build(0, label, depth, np.eye(4), color=color, depth_tol=0.03)
    T = np.eye(4)
    T[0, 3] = 0.004  # the target moved 4 mm sideways: near and far surfaces shift by different amounts
    for params in (NEW_METHOD, replace(NEW_METHOD, residual_align=False), replace(NEW_METHOD, fill="none")):
        res = propagate_frame(depth, T, 1, [key], CAM, params, target_color=color)
        near, far = depth <= 1.0, depth >= 3.0
        assert not np.any(res.label[near] == 2) and not np.any(res.label[far] == 1)
        band = ~near & ~far
        assert np.all(res.label[band] == 255)  # mixed pixels get no label


def test_pixels_without_depth_get_labels_at_lower_confidence():
    H, W = CAM.height, CAM.width
    depth = np.full((H, W), 2.0, np.float32)
    label = ((np.arange(W)[None, :] // 10) % 6).astype(np.uint8).repeat(H, 0)
    color = _texture(H, W, 2)
    key = KeyFrame.build(0, label, depth, np.eye(4), color=color, depth_tol=0.03)
    holed = depth.copy()
    holed[40:70, 50:90] = 0.0
    assert np.allclose(fill_depth(holed), 2.0, rtol=1e-5)
    res = propagate_frame(holed, np.eye(4), 1, [key], CAM, NEW_METHOD, target_color=color)
    hole = holed == 0
    assert np.all(res.label[hole] == label[hole])
    assert res.confidence[hole].max() < res.confidence[~hole].min()
    none = propagate_frame(holed, np.eye(4), 1, [key], CAM, replace(NEW_METHOD, fill="none"), target_color=color)
    assert np.all(none.label[hole] == 255)


def test_a_hole_is_completed_from_the_keys_measured_depth():
    """A hole's depth is completed from the key's measured points first (issue 28), the rest filled from its
    surroundings (2.0 m here): from the key's own viewpoint the target sees what the key sees, the recess 6 %
    farther and the box 20 % nearer, so both get the key's label. (A box the key sees in front of a surface the
    target sees from elsewhere is rejected: tests/test_propagation_holes.py.)"""
    H, W = CAM.height, CAM.width
    key_depth = np.full((H, W), 2.0, np.float32)
    key_depth[30:60, 20:60] = 2.12  # a recess: the fill of the target's hole will say 2.0
    key_depth[30:60, 100:140] = 1.6  # a box in front
    label = np.zeros((H, W), np.uint8)
    label[30:60, 20:60] = 3
    label[30:60, 100:140] = 5
    color = _texture(H, W, 3)
    key = KeyFrame.build(0, label, key_depth, np.eye(4), color=color, depth_tol=0.03)
    holed = key_depth.copy()
    holed[25:65, 15:65] = 0.0  # no depth over the recess and over the box (and a margin of ground around each)
    holed[25:65, 95:145] = 0.0
    assert np.allclose(fill_depth(holed)[30:60, 20:60], 2.0, rtol=0.01)
    res = propagate_frame(holed, np.eye(4), 1, [key], CAM, NEW_METHOD, target_color=color)
    assert np.all(res.label[32:58, 22:58] == 3)
    assert np.all(res.label[32:58, 102:138] == 5)


# --- pose smoothing chosen by the data ----------------------------------------------------------------
class _Rec:
    """Just what :func:`choose_half_window` reads from a recording."""

    def __init__(self, stamps, trans, quats, frame_stamps):
        from ctem.io.recording import CameraInfo

        self.mocap_stamps = stamps
        self.mocap_poses = np.concatenate([trans, quats], 1)
        self.stamps = frame_stamps
        self.info = CameraInfo(K=CAM.K, width=CAM.width, height=CAM.height, depth_scale=1000.0,
                               T_body_camera=np.eye(4), clock_offset=0.0)


def _choose(stamps, trans, rotvec):
    from ctem.labels.poses import choose_half_window

    q = Rotation.from_rotvec(rotvec).as_quat()
    return choose_half_window(_Rec(stamps, trans, q, stamps[5:-5:3]))[0]


def test_pose_smoother_auto_smooths_jittery_mocap_and_leaves_frame_rate_poses_alone():
    rng = np.random.default_rng(0)
    t = np.arange(0, 6, 1 / 120)
    smooth = np.stack([0.3 * t, 0.05 * t**2, 0.01 * t], 1)  # a rover driving on, accelerating
    rv = np.stack([0 * t, 0 * t, 0.05 * t], 1)
    # exact on smooth motion: a quadratic is predicted without error by every fit
    assert loo_errors(t, smooth, Rotation.from_rotvec(rv), np.arange(100, 600, 50), 0.2) < 1e-20
    jitter = smooth + rng.normal(0, 0.0005, smooth.shape)
    h = _choose(t, jitter, rv + rng.normal(0, np.radians(0.05), rv.shape))
    assert h >= 0.15  # 120 Hz jitter: a wide fit, as the former fixed 0.2 s
    # frame-rate camera poses from tracking: hand-held motion, sub-millimetre noise -> plain interpolation
    tf = np.arange(0, 3, 1 / 30)
    hand = np.stack([0.1 * np.sin(2 * np.pi * 1.3 * tf), 0.05 * np.sin(2 * np.pi * 2.1 * tf + 1), 0.2 * tf], 1)
    rvh = np.stack([0.1 * np.sin(2 * np.pi * 1.7 * tf), 0.05 * np.cos(2 * np.pi * 0.9 * tf), 0 * tf], 1)
    noisy = hand + rng.normal(0, 0.0001, hand.shape)
    h = _choose(tf, noisy, rvh)
    assert h <= 0.1
    dev = 0.0  # the fit at that half-window moves each frame-rate pose by less than 1 mm from the samples
    for i in range(10, len(tf) - 10):
        sel = np.abs(tf - tf[i]) <= h + 1e-9
        if sel.sum() < 5:
            continue
        dt = tf[sel] - tf[i]
        A = np.stack([np.ones_like(dt), dt, dt * dt], 1)
        dev = max(dev, float(np.linalg.norm(np.linalg.lstsq(A, noisy[sel], rcond=None)[0][0] - noisy[i])))
    assert dev < 0.001



def test_loo_errors_from_the_largest_window_s_pairs_are_the_same_numbers():
    """choose_half_window makes the (sample, neighbour) rotations once, for its largest half-window; each smaller
    one takes its subset and must give exactly what it gives alone, and agree with an independent least-squares
    leave-one-out fit (numpy's lstsq, sample by sample)."""
    from ctem.labels.poses import HALF_WINDOWS, LEVER, window_pairs_rotvecs

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.006, 0.011, 500))  # an uneven 120 Hz stream
    trans = np.stack([0.3 * t, 0.05 * t**2, 0.01 * t], 1) + rng.normal(0, 0.0005, (500, 3))
    rots = Rotation.from_rotvec(np.stack([0 * t, 0.01 * t, 0.05 * t], 1) + rng.normal(0, 0.001, (500, 3)))
    sel = np.arange(40, 460, 7)
    pairs = window_pairs_rotvecs(t, rots, sel, max(HALF_WINDOWS))
    for h in HALF_WINDOWS:
        assert loo_errors(t, trans, rots, sel, h, pairs) == loo_errors(t, trans, rots, sel, h)
    h = 0.1
    sq = []
    for i in sel:
        near = np.flatnonzero((np.abs(t - t[i]) <= h) & (np.arange(500) != i))
        dt = t[near] - t[i]
        A = np.stack([np.ones_like(dt), dt, dt * dt], 1)
        Y = np.concatenate([trans[near], (rots[int(i)].inv() * rots[near]).as_rotvec()], 1)
        c = np.linalg.lstsq(A, Y, rcond=None)[0][0]
        sq.append(np.sum((c[:3] - trans[i]) ** 2) + LEVER**2 * np.sum(c[3:] ** 2))
    assert loo_errors(t, trans, rots, sel, h, pairs) == pytest.approx(np.mean(sq), rel=1e-9)


def test_pose_smoothing_divides_jitter():
    from ctem.labels.poses import smoothed_camera_poses  # noqa: F401  (the fit itself: test_labels_propagate)

    rng = np.random.default_rng(1)
    t = np.arange(0, 4, 1 / 120)
    truth = np.stack([0.3 * t, 0.05 * t**2, 0 * t], 1)
    noisy = truth + rng.normal(0, 0.0005, truth.shape)
    err = []
    for h in (0.0, 0.2):
        e = []
        for i in range(100, 380, 10):
            sel = (t >= t[i] - h) & (t <= t[i] + h) if h else np.zeros(t.size, bool)
            if h:
                dt = t[sel] - t[i]
                A = np.stack([np.ones_like(dt), dt, dt * dt], 1)
                pred = np.linalg.lstsq(A, noisy[sel], rcond=None)[0][0]
            else:
                pred = noisy[i]
            e.append(np.linalg.norm(pred - truth[i]))
        err.append(np.mean(e))
    assert err[1] < err[0] / 3


def test_sevenscenes_auto_smoothing_stays_within_1mm_and_005deg_of_interpolation(tmp_path):
    from ctem.io.importers import import_rgbd
    from ctem.io.importers.params import ImportRgbdParams
    from ctem.io.recording import Recording
    from ctem.labels.poses import choose_half_window, smoothed_camera_poses

    data = real_data("7scenes-redkitchen")
    out = import_rgbd(data, tmp_path / "coll", "redkitchen", params=ImportRgbdParams(format="7scenes")).path
    with Recording(out / "recording.h5") as rec:
        h, _ = choose_half_window(rec)
        plain = rec.camera_poses()
        auto = smoothed_camera_poses(rec, half_window=h)
    for a, b in zip(auto, plain, strict=True):
        assert np.linalg.norm(a[:3, 3] - b[:3, 3]) < 0.001
        c = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)
        assert np.degrees(np.arccos(c)) < 0.05


def test_the_key_depth_at_the_correspondence_is_the_lookup_that_votes_and_the_bias_would_make():
    from ctem.labels.propagation.bias import depth_bias
    from ctem.labels.propagation.warp import votes_at

    H, W = CAM.height, CAM.width
    big = _texture(H + 20, W + 20, seed=4)
    key_color, target_color = big[10 : 10 + H, 10 : 10 + W], big[10 : 10 + H, 13 : 13 + W]
    rng = np.random.default_rng(1)
    key_depth = np.full((H, W), 2.0, np.float32) + rng.normal(0, 0.01, (H, W)).astype(np.float32)
    key_depth[:, :20] = 0.0  # a hole in the key
    target_depth = np.full((H, W), 2.0, np.float32)
    T = np.eye(4)
    T[0, 3] = 0.02  # 2 px of shift at 2 m: correspondences leave the key at its left edge
    z_key, gx, gy = key_coordinates(target_depth, CAM, T)
    gx[:5, :5] = np.nan  # no geometry
    key = KeyFrame.build(0, (np.arange(W)[None, :] // 8 % 6).astype(np.uint8).repeat(H, 0), key_depth, np.eye(4),
                         color=key_color, depth_tol=0.03)
    key_depth = key.depth.reshape(H, W)  # as the key frame keeps it (its mixed pixels dropped)
    x, y, moved, d_at = refine_correspondence(target_color, key_color, gx, gy, key.depth, 0.03, with_depth=True)
    assert moved.any() and (~moved).any()
    # the independent lookup: the nearest key pixel of (x, y), 0 outside the key or without a position
    xi, yi = np.round(np.nan_to_num(x, nan=-1e6)), np.round(np.nan_to_num(y, nan=-1e6))
    inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
    want = np.where(inside, key_depth[np.clip(yi, 0, H - 1).astype(int), np.clip(xi, 0, W - 1).astype(int)], 0.0)
    assert np.array_equal(d_at, want.astype(np.float32))
    measured = target_depth > 0
    assert np.array_equal(depth_bias(z_key, x, y, key_depth, measured, 0.03),
                          depth_bias(z_key, x, y, key_depth, measured, 0.03, key_depth_at=d_at))
    for a, b in zip(votes_at(z_key, x, y, key, 3, 0.03), votes_at(z_key, x, y, key, 3, 0.03, key_depth_at=d_at),
                    strict=True):
        assert np.array_equal(a, b)
