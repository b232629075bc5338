"""Labels where depth is missing (issue 28): the holes of a realistic yard labelled against its ground truth, an
occluder the key sees in front of a hole rejected, coverage of the whole frame beside coverage of valid-depth
pixels (propagation.json and the review queue against counts from the PNGs and the depth), and the DTTD excerpt
(a real sensor with depth on 23-60 % of each frame)."""

from __future__ import annotations

import importlib.util
import json

import cv2
import numpy as np
import pytest
from conftest import ROOT, real_data

from ctem.geometry.camera import PinholeCamera
from ctem.io.classes import ClassMap
from ctem.io.labels import read_confidence, read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.labels import propagation as P
from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame
from ctem.labels.propagation.frame import FILLED_MAX, FILLED_MIN, TESTED_MIN
from ctem.labels.review import ReviewParams, run_review
from ctem.synth.generate import SynthParams, synth_collection

FRAMES, H, W = 21, 135, 240


@pytest.fixture(scope="module")
def realistic(tmp_path_factory):
    """A realistic-sensor trial (holes of a real sensor's kind: the far field, dark surfaces, the footprint's
    corners), keys every 10th frame, propagated with the defaults."""
    root = tmp_path_factory.mktemp("holes") / "coll"
    synth_collection(root, params=SynthParams(trials=1, frames=FRAMES, height=H, width=W, seed=3, key_every=10,
                                              sensor="realistic"))
    P.propagate_collection(root)
    return root


def test_the_realistic_sensors_holes_are_labelled_at_98_percent_against_the_ground_truth(realistic):
    trial = Collection.open(realistic).trial("trial_000")
    classes = ClassMap.load(realistic / "classes.json")
    right = labelled = holes = 0
    conf_hole, conf_depth = [], []
    with Recording(trial.recording_path) as rec:
        for i in range(FRAMES):
            if i % 10 == 0:
                continue
            lab = read_label(trial.frame_path("labels", i), (H, W), classes)
            gt = read_label(trial.frame_path("ground_truth", i))
            conf = np.round(read_confidence(trial.frame_path("confidence", i)) * 255).astype(np.uint8)
            hole = (rec.depth(i) == 0) & (gt != 255)
            m = hole & (lab != 255)
            right += int(np.count_nonzero(m & (lab == gt)))
            labelled += int(np.count_nonzero(m))
            holes += int(np.count_nonzero(hole))
            conf_hole.append(conf[m])
            conf_depth.append(conf[~hole & (lab != 255)])
    assert holes / (FRAMES * H * W) > 0.2  # the sensor leaves a real sensor's share without depth
    assert labelled / holes > 0.6
    assert right / labelled >= 0.98
    # the confidence says how a label was obtained: filled labels below every depth-tested one
    hole_c, depth_c = np.concatenate(conf_hole), np.concatenate(conf_depth)
    assert hole_c.max() <= round(255 * FILLED_MAX) and hole_c.min() >= round(255 * FILLED_MIN)
    assert depth_c.min() >= round(255 * TESTED_MIN)


def test_coverage_of_the_whole_frame_and_of_valid_depth_match_a_count_from_the_pngs(realistic, tmp_path):
    trial = Collection.open(realistic).trial("trial_000")
    classes = ClassMap.load(realistic / "classes.json")
    report = json.loads((trial.dir / "propagation.json").read_text())
    cover, cover_depth = [], []
    with Recording(trial.recording_path) as rec:
        for f in report["frames"]:
            i = f["frame"]
            lab = read_label(trial.frame_path("labels", i), (H, W), classes) != 255
            valid = rec.depth(i) > 0
            assert f["coverage"] == pytest.approx(lab.mean(), abs=2e-6)
            assert f["coverage_valid_depth"] == pytest.approx(lab[valid].mean(), abs=2e-6)
            assert f["filled"] == pytest.approx((lab & ~valid).mean(), abs=2e-6)
            if not f["is_key"]:
                cover.append(lab.mean())
                cover_depth.append(lab[valid].mean())
    s = report["summary"]
    assert s["mean_coverage"] == pytest.approx(np.mean(cover), abs=2e-6)
    assert s["min_coverage"] == pytest.approx(np.min(cover), abs=2e-6)
    assert s["mean_coverage_valid_depth"] == pytest.approx(np.mean(cover_depth), abs=2e-6)
    assert s["mean_coverage"] < s["mean_coverage_valid_depth"]  # the yard's far field stays partly unlabelled
    # the review queue shows both beside its doubt; its 'unlabelled' term is the whole frame's
    review = run_review(realistic, params=ReviewParams(), overwrite=True).trials[0].queue
    by_frame = {f["frame"]: f for f in report["frames"]}
    for q in review:
        f = by_frame[q["frame"]]
        assert q["coverage"] == f["coverage"] and q["coverage_valid_depth"] == f["coverage_valid_depth"]
        assert q["terms"]["unlabelled"] == pytest.approx(1 - f["coverage"], abs=2e-6)


def _scene(cam_x: float, cam: PinholeCamera):
    """A textured wall at 2 m and a box (a textured square, 0.5 m wide) at 1 m in front of it, seen by a camera at
    x = cam_x looking along +z: (depth, colour RGB, label: 1 wall, 2 box)."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    dx, dy = (u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy
    bx, by = cam_x + dx * 1.0, dy * 1.0
    box = (np.abs(bx) < 0.25) & (np.abs(by) < 0.25)
    wx, wy = cam_x + dx * 2.0, dy * 2.0
    x, y = np.where(box, bx, wx), np.where(box, by, wy)
    tex = 0.5 + 0.25 * np.sin(37 * x + 11 * y) + 0.25 * np.sin(23 * y - 5 * x + 1.0 * box)
    grey = np.clip(tex * 255, 0, 255).astype(np.uint8)
    depth = np.where(box, 1.0, 2.0).astype(np.float32)
    return depth, np.repeat(grey[..., None], 3, axis=2), np.where(box, 2, 1).astype(np.uint8)


def test_an_occluder_the_key_sees_in_front_of_a_hole_is_still_rejected():
    """The target, 0.2 m to the side of the key, sees a strip of wall that the box hides from the key; the strip
    has no depth. Its label must not come from the box (the key's point there is the box, which lands elsewhere in
    the target); the rest of the hole, wall the key sees, is labelled wall."""
    cam = PinholeCamera(np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]]), 160, 120)
    k_depth, k_color, k_label = _scene(0.0, cam)
    t_depth, t_color, t_label = _scene(0.2, cam)
    T_key, T_target = np.eye(4), np.eye(4)
    T_target[0, 3] = 0.2
    # target pixels on the wall whose wall point the key cannot see (behind the box from the key)
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    wx = 0.2 + (u - cam.cx) / cam.fx * 2.0
    wy = (v - cam.cy) / cam.fy * 2.0
    hidden = (t_label == 1) & (np.abs(wx / 2.0) < 0.25) & (np.abs(wy / 2.0) < 0.25)
    assert hidden.sum() > 200
    holed = t_depth.copy()
    hole = cv2.dilate(hidden.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & (t_label == 1)
    holed[hole] = 0.0  # the disoccluded strip and a margin of seen wall around it, all on the wall
    key = KeyFrame.build(0, k_label, k_depth, T_key, color=k_color, depth_tol=0.03, fill_all=True)
    res = propagate_frame(holed, T_target, 1, [key], cam, PropagationParams(), target_color=t_color)
    core = cv2.erode(hidden.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert not np.any(res.label[core] == 2)  # never the occluder's label
    assert np.mean(res.label[core] == 255) > 0.9  # nothing the key saw there: unlabelled
    seen_hole = hole & ~cv2.dilate(hidden.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.mean(res.label[seen_hole] == 1) > 0.9  # wall the key sees, without target depth: labelled wall
    assert np.all(res.label[~hole & (res.label != 255)] == t_label[~hole & (res.label != 255)])


def _bench():
    spec = importlib.util.spec_from_file_location("bench_propagation_real", ROOT / "tools" /
                                                  "bench_propagation_real.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_dttd_labels_most_of_the_frame_beyond_its_depth_and_agrees_better_than_no_warp():
    """DTTD excerpt (depth on about half of each frame): one colour-cluster key, targets 5 and 10 frames later.
    Propagation labels far more of the frame than has depth, and agrees with the target's own clusters far better
    than the key's labels left in place (no warp)."""
    root = real_data("dttd-scene002")
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours

    bench = _bench()
    K, colors, depths, poses = bench.load_dttd(root, [287, 292, 297])
    cam = PinholeCamera(K, depths[0].shape[1], depths[0].shape[0])
    centres = colour_codebook(colors[0])
    key_label = quantise_colours(colors[0], centres)
    params = PropagationParams(window=20, max_keys=1)
    key = KeyFrame.build(0, key_label, depths[0], poses[0], color=colors[0], depth_tol=params.depth_tol,
                         fill_all=True)
    for j, d in ((1, 5), (2, 10)):
        own = quantise_colours(colors[j], centres)
        res = propagate_frame(depths[j], poses[j], d, [key], cam, params, target_color=colors[j])
        m = res.label != 255
        no_warp = np.mean(key_label == own)
        assert np.mean(res.label[m] == own[m]) > no_warp + 0.2
        assert res.coverage > (depths[j] > 0).mean() + 0.25  # labels where the sensor has no depth
        assert res.coverage > 0.8
        assert res.coverage == pytest.approx(m.mean())
