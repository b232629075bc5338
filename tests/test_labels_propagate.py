"""Label propagation on exact ray-cast scenes: identity, occlusion, pose error, multi-key fusion, splat fill,
clock offset, bad input and the command line."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import propagate_fixtures as F
import pytest

from ctem.cli import main
from ctem.errors import CtemError
from ctem.geometry.se3 import apply, invert
from ctem.io.labels import read_confidence, read_label, write_label
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.labels.poses import smoothed_camera_poses
from ctem.labels.propagation import (
    CONTEST_MARGIN,
    KeyFrame,
    PropagationParams,
    fuse_votes,
    propagate_collection,
    propagate_frame,
    select_keys,
)
from ctem.labels.propagation.residual import mixed_pixels
from ctem.stage import ParamError

STATIC = F.Path2D((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0)


def _out(root: Path, trial: str, frame: int) -> tuple[np.ndarray, np.ndarray]:
    t = root / "trials" / trial
    return read_label(t / "labels" / f"{frame:06d}.png"), read_confidence(t / "confidence" / f"{frame:06d}.png")


def _world_points(truth: dict, i: int, cam) -> np.ndarray:
    return apply(truth["pose"][i], F.camera().backproject_depth(truth["exact_depth"][i])).reshape(-1, 3)


# --- key selection and fusion ------------------------------------------------------------------------
def test_select_keys_takes_the_nearest_on_each_side_within_the_window():
    keys = [0, 10, 20, 30]
    assert select_keys(12, keys, 20, 2) == [10, 20]
    assert select_keys(10, keys, 20, 2) == [10]  # a key frame labels itself
    assert select_keys(12, keys, 20, 1) == [10]
    assert select_keys(17, keys, 20, 1) == [20]
    assert select_keys(15, keys, 20, 1) == [10]  # tie: the earlier
    assert select_keys(12, keys, 20, 3) == [0, 10, 20]  # 0 (12 away) beats 30 (18 away)
    assert select_keys(12, keys, 5, 2) == [10]  # 20 is 8 frames away, outside the window
    assert select_keys(40, keys, 9, 2) == []
    assert select_keys(35, [0, 10, 20, 30], 20, 2) == [20, 30]  # all on one side


def test_fusion_weighs_votes_and_leaves_a_tie_unresolved():
    lab0 = np.array([1, 1, 1, 255], np.uint8)
    lab1 = np.array([1, 2, 2, 3], np.uint8)
    q0 = np.array([0.9, 0.9, 0.5, 0.0], np.float32)
    q1 = np.array([0.8, 0.3, 0.5, 0.7], np.float32)
    lab, conf, contested = fuse_votes([lab0, lab1], [q0, q1])
    assert lab.tolist() == [1, 1, 255, 3]
    assert contested.tolist() == [False, True, True, False]
    assert conf[0] == pytest.approx(0.9)  # agreement: the best vote
    assert conf[1] == pytest.approx(0.9 * 0.9 / 1.2)  # contested: agreement 0.75 times the best vote
    assert conf[2] == 0.0 and conf[3] == pytest.approx(0.7)
    assert CONTEST_MARGIN > 0
    # three keys: two weak votes for class 2 outweigh one strong vote for class 1
    lab, conf, _ = fuse_votes([np.array([1], np.uint8), np.array([2], np.uint8), np.array([2], np.uint8)],
                              [np.array([0.9], np.float32), np.array([0.6], np.float32), np.array([0.6], np.float32)])
    assert lab.tolist() == [2]
    assert conf[0] == pytest.approx(1.2 / 2.1 * 0.6)


# --- identity ----------------------------------------------------------------------------------------
def test_a_vote_comes_from_the_nearest_key_pixel_and_none_from_outside_or_without_a_position():
    from ctem.labels.propagation.warp import STEP_HIDDEN, residual_step, vote_table, votes_at

    rng = np.random.default_rng(3)
    H, W = 30, 40
    label = rng.integers(0, 5, (H, W)).astype(np.uint8)
    label[0, :6] = 255  # unlabelled key pixels give no vote
    depth = rng.uniform(1.0, 3.0, (H, W)).astype(np.float32)
    key = KeyFrame.build(0, label, depth, np.eye(4))
    x = rng.uniform(-3, W + 2, (H, W)).astype(np.float32)
    y = rng.uniform(-3, H + 2, (H, W)).astype(np.float32)
    x[2, :4] = np.nan  # no position (no depth, behind the key)
    y[2, :4] = np.nan
    # the reference: pixel centres at integers, nearest = floor(x + 0.5), inside [-0.5, size - 0.5)
    with np.errstate(invalid="ignore"):
        inside = (x >= -0.5) & (x < W - 0.5) & (y >= -0.5) & (y < H - 0.5)
    ui = np.clip(np.floor(np.nan_to_num(x) + 0.5).astype(int), 0, W - 1)
    vi = np.clip(np.floor(np.nan_to_num(y) + 0.5).astype(int), 0, H - 1)
    kd = key.depth.reshape(H, W)[vi, ui]
    z = (kd * rng.uniform(0.95, 1.05, (H, W))).astype(np.float32)  # some within the tolerance, some not
    lab, w = votes_at(z, x, y, key, 4, 0.03)
    step = np.minimum(residual_step(z, kd, 0.03), STEP_HIDDEN)
    step[~inside] = STEP_HIDDEN
    want = vote_table(4)[step + key.flags.reshape(H, W)[vi, ui]]
    assert np.array_equal(w, want)
    assert np.array_equal(lab[w > 0], label[vi, ui][w > 0])
    assert not w[~inside].any() and not w[2, :4].any() and (w > 0).sum() > 200


def test_identity_a_key_propagated_onto_itself_is_unchanged(tmp_path):
    scene = F.Scene(F.rock_field().spheres, F.stripes)
    truth = F.write_trial(tmp_path, "t0", scene, STATIC, [0.0, 0.2], [0])
    cam = F.camera()
    depth = truth["depth"][0].astype(np.float32)
    keep_mixed = PropagationParams(reject_mixed=False)
    key = KeyFrame.build(0, truth["label"][0], depth, truth["pose"][0])
    # the key frame as a target of itself under another index: every pixel with depth keeps its label
    res = propagate_frame(depth, truth["pose"][0], 1, [key], cam, keep_mixed)
    valid = truth["depth"][0] > 0
    assert np.array_equal(res.label[valid], truth["label"][0][valid])
    assert np.all(res.label[~valid] == 255)
    # by default mixed pixels (between a rock's rim and the ground behind) get no label, and only they change
    mixed = mixed_pixels(depth, PropagationParams().depth_tol)
    assert mixed.any()
    dflt = propagate_frame(depth, truth["pose"][0], 1, [KeyFrame.build(0, truth["label"][0], depth, truth["pose"][0],
                                                                         depth_tol=0.03)], cam, PropagationParams())
    assert np.all(dflt.label[mixed] == 255)
    assert np.array_equal(dflt.label[valid & ~mixed], truth["label"][0][valid & ~mixed])
    # through the whole pipeline: frame 1 of a static camera gets the key's labels; the key keeps its bytes
    propagate_collection(tmp_path, params=keep_mixed)
    lab, conf = _out(tmp_path, "t0", 1)
    assert np.array_equal(lab[valid], truth["label"][0][valid])
    assert conf[valid].min() > 0.5
    lab0, conf0 = _out(tmp_path, "t0", 0)
    assert np.array_equal(lab0, truth["label"][0]) and np.all(conf0 == 1.0)


def test_key_frames_keep_their_annotation_including_unlabelled_pixels(tmp_path):
    scene = F.Scene(F.rock_field().spheres, F.stripes)
    path = F.Path2D((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), 0.4)
    exact = scene.render(F.camera(), path.at(0.0) @ F.mast_transform(1.0, 35.0))[1]
    ann = exact.copy()
    ann[:30, :50] = 255  # the annotator left a corner out
    F.write_trial(tmp_path, "t0", scene, path, [0.0, 0.2, 0.4], {0: ann, 2: None})
    propagate_collection(tmp_path)
    lab0, conf0 = _out(tmp_path, "t0", 0)
    assert np.array_equal(lab0, ann)
    assert np.all(conf0[ann == 255] == 0.0) and np.all(conf0[ann != 255] == 1.0)


# --- occlusion ---------------------------------------------------------------------------------------
def test_ground_hidden_by_a_rock_in_the_key_comes_out_unknown_not_rock(tmp_path):
    scene = F.rock_field()
    path = F.Path2D((0.0, 0.0, 0.0), (0.4, 0.3, 0.15), 0.2)  # the target looks behind the rocks
    truth = F.write_trial(tmp_path, "t0", scene, path, [0.0, 0.2], [0])
    propagate_collection(tmp_path)
    lab, _ = _out(tmp_path, "t0", 1)
    cam = F.camera()
    pts = _world_points(truth, 1, cam)
    uv, z = cam.project(apply(invert(truth["pose"][0]), pts))
    in_key_view = (cam.in_image(uv) & (z > 0)).reshape(lab.shape)
    hidden = scene.hidden(truth["pose"][0][:3, 3], pts).reshape(lab.shape) & in_key_view
    ground_hidden = hidden & (truth["label"][1] == F.SOIL)
    assert ground_hidden.sum() > 200  # the case exists
    assert np.count_nonzero(lab[ground_hidden] == F.ROCK) == 0
    assert np.mean(lab[ground_hidden] == 255) > 0.9  # the rest lie on the silhouette, labelled soil
    assert np.all(lab[ground_hidden & (lab != 255)] == F.SOIL)
    labelled = lab != 255
    assert np.mean(lab[labelled] == truth["label"][1][labelled]) > 0.995


# --- pose error --------------------------------------------------------------------------------------
def _naive_wrong_rate(truth: dict, poses: np.ndarray) -> float:
    """Nearest-pixel warp with the same poses and no visibility test (the independent reference)."""
    cam = F.camera()
    z = truth["depth"][1]
    pts = apply(poses[1], cam.backproject_depth(z))
    uv, zz = cam.project(apply(invert(poses[0]), pts))
    ok = cam.in_image(uv) & (zz > 0) & (z > 0)
    ui = np.clip(np.floor(uv[..., 0] + 0.5), 0, cam.width - 1).astype(int)
    vi = np.clip(np.floor(uv[..., 1] + 0.5), 0, cam.height - 1).astype(int)
    warped = truth["label"][0][vi, ui]
    return float(np.mean(warped[ok] != truth["label"][1][ok]))


@pytest.mark.parametrize("axis", [1, 2])
def test_a_2cm_pose_error_lowers_coverage_rather_than_labelling_wrong(tmp_path, axis):
    """The key's pose 2 cm off (along y: across the view; along z: mostly a depth offset, which the depth bias
    correction takes out): few wrong labels, far fewer than a plain warp; across the view, coverage drops."""
    scene = F.rock_field()
    path = F.Path2D((0.0, 0.0, 0.0), (0.3, 0.05, 0.05), 0.2)
    runs = {}
    for name, err in (("exact", None), ("error", lambda t: 0.02 * np.eye(3)[axis] * (1.0 - t / 0.2))):
        root = tmp_path / name
        truth = F.write_trial(root, "t0", scene, path, [0.0, 0.2], [0], pose_error=err)
        propagate_collection(root)
        lab, _ = _out(root, "t0", 1)
        with Recording(root / "trials/t0/recording.h5") as rec:
            poses = smoothed_camera_poses(rec)
        # the key's pose really is 2 cm off, the target's is not (the error ramps linearly: smoothing keeps it)
        assert np.linalg.norm(poses[0][:3, 3] - truth["pose"][0][:3, 3]) == pytest.approx(0.02 if err else 0.0,
                                                                                          abs=1e-6)
        assert np.linalg.norm(poses[1][:3, 3] - truth["pose"][1][:3, 3]) < 1e-6
        valid = truth["depth"][1] > 0
        gt = truth["label"][1]
        runs[name] = {
            "unknown": int(np.count_nonzero(valid & (lab == 255))),
            "wrong": int(np.count_nonzero(valid & (lab != 255) & (lab != gt))),
            "labelled": int(np.count_nonzero(valid & (lab != 255))),
            "naive": _naive_wrong_rate(truth, poses),
        }
    ex, er = runs["exact"], runs["error"]
    assert er["wrong"] / er["labelled"] < 0.005
    assert er["wrong"] / er["labelled"] < 0.35 * er["naive"]  # a plain warp with the same poses errs far more
    if axis == 1:  # across the view: the depth test sees the error, and the pixels it moves become unknown
        assert er["unknown"] > ex["unknown"]  # coverage drops
        assert er["unknown"] - ex["unknown"] >= 3 * max(1, er["wrong"] - ex["wrong"])
    else:  # along z, mostly a depth offset: the smooth depth bias is taken out of the test (bias.py), so the
        # coverage stays that of the exact poses, and what the offset moves sideways errs at under 0.5 %
        assert abs(er["labelled"] - ex["labelled"]) < 0.01 * (er["labelled"] + er["unknown"])


# --- mocap jitter ------------------------------------------------------------------------------------
def _pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(translation mm, rotation degrees) between two (4, 4) poses."""
    c = np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]) * 1000.0), float(np.degrees(np.arccos(c)))


def test_pose_smoothing_removes_mocap_jitter_and_keeps_smooth_motion(tmp_path):
    scene = F.Scene([], F.stripes)
    path = F.Path2D((0.0, 0.0, 0.0), (0.3, 0.05, 0.1), 1.0, accelerate=True)
    stamps = [0.2 * i + 0.0037 for i in range(30)]  # between mocap samples
    small = F.camera(32, 24, 24.0)
    truth = F.write_trial(tmp_path / "exact", "t0", scene, path, stamps, [0], cam=small)
    with Recording(tmp_path / "exact/trials/t0/recording.h5") as rec:
        for T, T_true in zip(smoothed_camera_poses(rec), truth["pose"], strict=True):
            mm, deg = _pose_error(T, T_true)
            assert mm < 1e-6 and deg < 1e-4  # quadratic motion: the quadratic fit is exact (arccos rounding)
    truth = F.write_trial(tmp_path / "noisy", "t0", scene, path, stamps, [0, 5], mocap_noise=(0.0005, 0.05, 1),
                          cam=small)
    with Recording(tmp_path / "noisy/trials/t0/recording.h5") as rec:
        plain = np.array([_pose_error(T, Tt) for T, Tt in zip(rec.camera_poses(), truth["pose"], strict=True)])
        smooth = np.array([_pose_error(T, Tt) for T, Tt in zip(smoothed_camera_poses(rec), truth["pose"],
                                                                   strict=True)])
        assert np.array_equal(smoothed_camera_poses(rec, half_window=0.0), rec.camera_poses())
    # +-0.2 s at 100 Hz: 41 samples, the fit's value at the centre has about 1/4 of one sample's noise
    assert smooth.mean(0)[0] < 0.6 * plain.mean(0)[0] and smooth.mean(0)[1] < 0.6 * plain.mean(0)[1]
    report = propagate_collection(tmp_path / "noisy", params=PropagationParams(pose_smoothing=0.2)).trials[0]
    assert report.parameters["pose_smoothing"] == 0.2 and report.parameters["pose_smoothing_source"] == "option"
    # the default chooses from the pose stream: 100 Hz jittery mocap -> a wide fit, recorded as such
    auto = propagate_collection(tmp_path / "noisy", overwrite=True).trials[0]
    assert auto.parameters["pose_smoothing_source"] == "auto" and auto.parameters["pose_smoothing"] >= 0.15


def _fit_each_frame(rec: Recording, half_window: float) -> np.ndarray:
    """The smoothed poses computed frame by frame with ``lstsq`` and scipy rotations (the reference)."""
    from scipy.spatial.transform import Rotation

    from ctem.labels.poses import MIN_SAMPLES

    plain = rec.camera_poses()
    T_bc = rec.info.T_body_camera
    stamps, trans = rec.mocap_stamps, rec.mocap_poses[:, :3]
    rots = Rotation.from_quat(rec.mocap_poses[:, 3:7])
    out = plain.copy()
    for j, t in enumerate(rec.stamps + rec.info.clock_offset):
        sel = np.flatnonzero((stamps >= t - half_window) & (stamps <= t + half_window))
        if sel.size < MIN_SAMPLES:
            continue
        dt = stamps[sel] - t
        body = plain[j] @ np.linalg.inv(T_bc)
        R0 = Rotation.from_matrix(body[:3, :3])
        y = np.concatenate([trans[sel], (R0.inv() * rots[sel]).as_rotvec()], axis=1)
        c = np.linalg.lstsq(np.stack([np.ones_like(dt), dt, dt * dt], 1), y, rcond=None)[0][0]
        T = np.eye(4)
        T[:3, :3] = (R0 * Rotation.from_rotvec(c[3:])).as_matrix()
        T[:3, 3] = c[:3]
        out[j] = T @ T_bc
    return out


def test_pose_fits_solved_together_equal_each_frame_fit_alone(tmp_path, monkeypatch):
    import ctem.labels.poses as poses

    scene = F.Scene([], F.stripes)
    path = F.Path2D((0.0, 0.0, 0.0), (0.3, 0.05, 0.1), 1.0, accelerate=True)
    stamps = [0.2 * i + 0.0037 for i in range(30)]
    F.write_trial(tmp_path, "t0", scene, path, stamps, [0, 5], mocap_noise=(0.0005, 0.05, 1),
                  cam=F.camera(32, 24, 24.0))
    with Recording(tmp_path / "trials/t0/recording.h5") as rec:
        for h in (0.02, 0.2, 0.3):  # 0.02 s at 100 Hz: fewer than MIN_SAMPLES, the interpolated pose
            ref = _fit_each_frame(rec, h)
            assert np.abs(smoothed_camera_poses(rec, half_window=h) - ref).max() < 1e-9
            monkeypatch.setattr(poses, "FIT_CHUNK", 7)  # several chunks, the last one short
            assert np.abs(smoothed_camera_poses(rec, half_window=h) - ref).max() < 1e-9
            monkeypatch.undo()
        assert np.array_equal(smoothed_camera_poses(rec, half_window=0.02), rec.camera_poses())
        sub = smoothed_camera_poses(rec, half_window=0.2, frames=np.array([3, 7, 7, 29]))
        assert np.abs(sub - _fit_each_frame(rec, 0.2)[[3, 7, 7, 29]]).max() < 1e-9


# --- multi-key fusion --------------------------------------------------------------------------------
def test_two_keys_that_disagree_nearer_key_wins_with_lower_confidence_and_a_tie_is_unknown(tmp_path):
    scene = F.Scene([], F.stripes)
    exact = scene.render(F.camera(), STATIC.at(0.0) @ F.mast_transform(1.0, 35.0))[1]
    region = np.zeros(exact.shape, bool)
    region[60:100, 40:120] = True
    ann_a = exact.copy()
    ann_a[region] = F.SOIL
    ann_b = exact.copy()
    ann_b[region] = F.GRAVEL
    stamps = [0.2 * i for i in range(7)]
    F.write_trial(tmp_path, "t0", scene, STATIC, stamps, {0: ann_a, 6: ann_b})
    propagate_collection(tmp_path)
    inner = np.zeros_like(region)
    inner[62:98, 42:118] = True  # away from the annotation edges
    agreed = np.zeros_like(region)
    agreed[5:50, 5:150] = True
    for frame, expect in ((1, F.SOIL), (5, F.GRAVEL)):
        lab, conf = _out(tmp_path, "t0", frame)
        assert np.all(lab[inner] == expect)
        assert np.median(conf[inner]) < np.median(conf[agreed & (lab == exact)]) - 0.1
    lab, conf = _out(tmp_path, "t0", 3)  # equidistant: neither key can be preferred
    assert np.all(lab[inner] == 255) and np.all(conf[inner] == 0.0)
    report = read_json(tmp_path / "trials/t0/propagation.json", "propagation")
    contested = {f["frame"]: f["contested"] for f in report["frames"]}
    share = region.sum() / region.size
    assert contested[3] == pytest.approx(share, rel=0.05)
    assert contested[0] == 0.0


# --- splat fill --------------------------------------------------------------------------------------
def test_splat_fills_pixels_without_depth_from_the_nearest_key_point(tmp_path):
    scene = F.rock_field()
    path = F.Path2D((0.0, 0.0, 0.0), (0.3, 0.0, 0.0), 0.4)
    hole = np.zeros((120, 160), bool)
    hole[40:75, 50:110] = True  # over the rocks and the ground between them

    def punch(i, mm):
        if i == 1:
            mm = mm.copy()
            mm[hole] = 0
        return mm

    truth = F.write_trial(tmp_path, "t0", scene, path, [0.0, 0.2, 0.4], [0, 2], depth_edit=punch)
    propagate_collection(tmp_path, params=PropagationParams(fill="none"))
    lab, _ = _out(tmp_path, "t0", 1)
    assert np.all(lab[hole] == 255)
    propagate_collection(tmp_path, params=PropagationParams(fill="splat"), overwrite=True)
    lab, conf = _out(tmp_path, "t0", 1)
    gt = truth["label"][1]
    filled = hole & (lab != 255)
    assert filled.sum() > 0.8 * hole.sum()
    assert np.mean(lab[filled] == gt[filled]) > 0.97
    rock = hole & (gt == F.ROCK) & filled
    assert rock.sum() > 50 and np.mean(lab[rock] == F.ROCK) > 0.95  # the z-buffer keeps the rock in front
    assert conf[filled].max() <= 0.5 + 1 / 255  # SPLAT_FACTOR, stored in 8 bits
    assert np.median(conf[~hole & (lab != 255)]) > conf[filled].max() + 0.3
    report = read_json(tmp_path / "trials/t0/propagation.json", "propagation")
    assert report["parameters"]["fill"] == "splat"
    assert report["frames"][1]["filled"] == pytest.approx(filled.sum() / hole.size, abs=1e-6)


# --- clock offset ------------------------------------------------------------------------------------
def test_poses_use_the_recordings_clock_offset_and_time_offset_overrides_it(tmp_path):
    scene = F.Scene(F.rock_field().spheres, F.stripes)
    path = F.Path2D((0.0, 0.0, 0.0), (1.2, 0.0, 0.4), 1.2, accelerate=True)  # a time shift changes relative poses
    stamps = [0.2 * i for i in range(7)]
    # the camera clock lags by 0.15 s; the recording knows it (clock_offset 0.15)
    truth = F.write_trial(tmp_path, "t0", scene, path, stamps, [0, 6], clock_offset=0.15, camera_lag=0.15,
                          mocap_span=(-1.0, 2.5))

    def accuracy(root):
        acc = []
        for i in range(1, 6):
            lab, _ = _out(root, "t0", i)
            m = lab != 255
            acc.append(np.mean(lab[m] == truth["label"][i][m]) * m.mean())  # share labelled right
        return float(np.mean(acc))

    propagate_collection(tmp_path)
    good = accuracy(tmp_path)
    report = read_json(tmp_path / "trials/t0/propagation.json", "propagation")
    assert report["parameters"]["time_offset"] == 0.15 and report["parameters"]["time_offset_source"] == "recording"
    propagate_collection(tmp_path, params=PropagationParams(time_offset=0.0), overwrite=True)
    bad = accuracy(tmp_path)
    report = read_json(tmp_path / "trials/t0/propagation.json", "propagation")
    assert report["parameters"]["time_offset"] == 0.0 and report["parameters"]["time_offset_source"] == "option"
    assert good > 0.9 and bad < good - 0.1
    assert main(["-q", "propagate-labels", str(tmp_path), "--time-offset", "0.15", "--overwrite"]) == 0
    assert accuracy(tmp_path) == pytest.approx(good)


# --- bad input ---------------------------------------------------------------------------------------
def _simple(tmp_path: Path, **kw) -> dict:
    path = F.Path2D((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), 0.4)
    return F.write_trial(tmp_path, "t0", F.rock_field(), path, [0.0, 0.2, 0.4], kw.pop("keys", [0, 2]), **kw)


def _untouched(tmp_path: Path) -> None:
    t = tmp_path / "trials" / "t0"
    assert not (t / "labels").exists() and not (t / "confidence").exists() and not (t / "propagation.json").exists()
    assert [p.name for p in t.iterdir() if p.name.startswith(".")] == []


def _fails(tmp_path: Path, *words: str) -> str:
    with pytest.raises(CtemError) as e:
        propagate_collection(tmp_path)
    msg = str(e.value)
    for w in words:
        assert w in msg, msg
    assert main(["-q", "propagate-labels", str(tmp_path)]) == 1
    _untouched(tmp_path)
    return msg


def test_bad_key_mask_size(tmp_path):
    _simple(tmp_path)
    write_label(tmp_path / "trials/t0/annotations/000002.png", np.zeros((60, 80), np.uint8))
    _fails(tmp_path, "trial t0", "frame 2", "000002.png", "does not match")


def test_bad_class_ids(tmp_path):
    _simple(tmp_path)
    ann = read_label(tmp_path / "trials/t0/annotations/000000.png")
    ann[10, 10] = 17
    write_label(tmp_path / "trials/t0/annotations/000000.png", ann)
    _fails(tmp_path, "trial t0", "frame 0", "[17]", "class map")


def test_frame_outside_mocap_coverage(tmp_path):
    _simple(tmp_path, mocap_span=(-0.5, 0.3))
    _fails(tmp_path, "trial t0", "frame 2", "outside the pose coverage")


def test_trial_without_annotations(tmp_path):
    _simple(tmp_path, keys=[])
    _fails(tmp_path, "trial t0", "no annotations")


def test_annotation_of_a_frame_the_recording_lacks(tmp_path):
    truth = _simple(tmp_path)
    write_label(tmp_path / "trials/t0/annotations/000009.png", truth["label"][0])
    _fails(tmp_path, "trial t0", "frame 9", "3 frames")


def _corrupt_depth_chunk(path: Path, frame: int) -> None:
    with h5py.File(path, "r") as f:
        info = f["camera/depth"].id.get_chunk_info_by_coord((frame, 0, 0))
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + 8)
        fh.write(b"\xff" * min(64, info.size - 8))


def test_corrupt_depth_frame(tmp_path):
    _simple(tmp_path)
    _corrupt_depth_chunk(tmp_path / "trials/t0/recording.h5", 1)
    _fails(tmp_path, "trial t0", "frame 1", "/camera/depth[1]")


def test_corrupt_depth_frame_in_a_worker_process(tmp_path):
    _simple(tmp_path)
    _corrupt_depth_chunk(tmp_path / "trials/t0/recording.h5", 1)
    with pytest.raises(CtemError, match=r"trial t0, frame 1: .*/camera/depth\[1\]"):
        propagate_collection(tmp_path, params=PropagationParams(workers=2))
    _untouched(tmp_path)


def test_missing_depth_frame(tmp_path):
    _simple(tmp_path, depth_edit=lambda i, mm: np.zeros_like(mm) if i == 1 else mm)
    _fails(tmp_path, "trial t0", "frame 1", "no valid pixel")


def test_existing_labels_are_kept_without_overwrite(tmp_path):
    _simple(tmp_path)
    propagate_collection(tmp_path)
    t = tmp_path / "trials" / "t0"
    before = {p: p.read_bytes() for p in sorted(t.rglob("*.png")) + [t / "propagation.json"]}
    assert main(["-q", "propagate-labels", str(tmp_path), "--window", "1"]) == 1
    with pytest.raises(CtemError, match="already exists"):
        propagate_collection(tmp_path, params=PropagationParams(window=1))
    assert {p: p.read_bytes() for p in before} == before
    # with --overwrite they are replaced, all of them at once
    assert main(["-q", "propagate-labels", str(tmp_path), "--window", "1", "--overwrite"]) == 0
    report = json.loads((t / "propagation.json").read_text())
    assert report["parameters"]["window"] == 1
    assert [p.name for p in t.iterdir() if p.name.startswith(".")] == []


def test_a_failure_with_overwrite_leaves_the_previous_outputs(tmp_path):
    _simple(tmp_path)
    propagate_collection(tmp_path)
    t = tmp_path / "trials" / "t0"
    before = {p: p.read_bytes() for p in sorted(t.rglob("*.png")) + [t / "propagation.json"]}
    _corrupt_depth_chunk(t / "recording.h5", 1)
    with pytest.raises(CtemError, match="frame 1"):
        propagate_collection(tmp_path, overwrite=True)
    assert {p: p.read_bytes() for p in before if p.exists()} == before
    assert all(p.exists() for p in before)
    assert [p.name for p in t.iterdir() if p.name.startswith(".")] == []


def test_bad_options(tmp_path, capsys):
    _simple(tmp_path)
    for kw, flag in (({"window": 0}, "--window"), ({"max_keys": 0}, "--max-keys"), ({"depth_tol": 1.5}, "--depth-tol"),
                     ({"fill": "blur"}, "--fill"), ({"workers": 0}, "--workers"), ({"time_offset": "soon"},
                                                                                    "--time-offset"),
                     ({"pose_smoothing": -1.0}, "--pose-smoothing"), ({"depth_tol": float("nan")}, "--depth-tol"),
                     ({"time_offset": float("inf")}, "--time-offset")):
        (name, value), = kw.items()
        with pytest.raises(ParamError, match=f"^{name} ") as e:  # the library names the parameter
            propagate_collection(tmp_path, params=PropagationParams(**kw))
        assert e.value.param == name and "--" not in str(e.value)
        # the command line names its option, with the same message
        assert main(["-q", "propagate-labels", str(tmp_path), flag, str(value)]) == 1
        out = capsys.readouterr()
        assert f"error: {flag} {e.value.message}" in " ".join((out.out + out.err).split())
    _untouched(tmp_path)


def test_only_the_named_trials_and_frames_without_a_key_in_the_window_stay_unknown(tmp_path):
    path = F.Path2D((0.0, 0.0, 0.0), (0.4, 0.0, 0.0), 0.4)
    for trial in ("a", "b"):
        F.write_trial(tmp_path, trial, F.rock_field(), path, [0.0, 0.2, 0.4], [0])
    assert main(["-q", "propagate-labels", str(tmp_path), "--trial", "b", "--window", "1"]) == 0
    assert not (tmp_path / "trials/a/labels").exists()
    report = read_json(tmp_path / "trials/b/propagation.json", "propagation")
    assert report["summary"]["targets_without_keys"] == 1
    assert report["frames"][2]["keys"] == [] and report["frames"][2]["coverage"] == 0.0
    lab, conf = _out(tmp_path, "b", 2)
    assert np.all(lab == 255) and np.all(conf == 0.0)
    assert report["frames"][1]["keys"] == [0] and report["frames"][1]["coverage"] > 0.8
    assert main(["-q", "propagate-labels", str(tmp_path), "--trial", "nope"]) == 1
