"""Label propagation and key-frame planning on a small synthetic yard, checked against its ground truth."""

from __future__ import annotations

import concurrent.futures
import shutil
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from ctem.cli import main
from ctem.geometry.se3 import apply, invert
from ctem.io.classes import ClassMap
from ctem.io.labels import read_confidence, read_label, write_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.labels import propagation as P
from ctem.labels.edges import label_edges
from ctem.labels.keyframes import KeyframePlanParams, plan_keyframes
from ctem.labels.poses import smoothed_camera_poses
from ctem.labels.propagation import run, save_propagation_overlay
from ctem.synth.generate import SynthParams, synth_collection

FRAMES, H, W = 21, 90, 160


@pytest.fixture(scope="session")
def yard(tmp_path_factory) -> Path:
    """One synthetic trial of 21 frames at 90x160 with annotations on frames 0, 10, 20 (never written to); the
    ideal sensor, so that the geometry below (what a key can see) is exact."""
    root = tmp_path_factory.mktemp("yard") / "coll"
    synth_collection(root, params=SynthParams(trials=1, frames=FRAMES, height=H, width=W, seed=3, key_every=10,
                                              sensor="ideal"))
    return root


@pytest.fixture()
def coll(yard, tmp_path) -> Path:
    root = tmp_path / "coll"
    shutil.copytree(yard, root)
    return root


def _confusion(pred: np.ndarray, gt: np.ndarray, k: int) -> np.ndarray:
    m = (pred != 255) & (gt != 255)
    return np.bincount(gt[m].astype(int) * k + pred[m], minlength=k * k).reshape(k, k)


def _in_some_key_view(rec: Recording, poses: np.ndarray, i: int, keys: list[int]) -> np.ndarray:
    """(H, W) bool: pixels of frame i with depth that project inside at least one of ``keys`` (geometry only,
    float64, with 0.01 px to spare for the float32 arithmetic of propagation)."""
    cam = rec.camera
    z = rec.depth(i)
    pts = apply(poses[i], cam.backproject_depth(z))
    seen = np.zeros(z.shape, bool)
    m = 0.5 + 0.01
    for k in keys:
        uv, zz = cam.project(apply(invert(poses[k]), pts))
        with np.errstate(invalid="ignore"):
            inside = (uv[..., 0] >= -m) & (uv[..., 0] < cam.width - 1 + m) & (uv[..., 1] >= -m)
            inside &= uv[..., 1] < cam.height - 1 + m
        seen |= inside & (zz > 0)
    return seen & (z > 0)


def test_propagation_matches_ground_truth_on_a_synthetic_trial(coll):
    result = P.propagate_collection(coll)
    trial = Collection.open(coll).trial("trial_000")
    classes = ClassMap.load(coll / "classes.json")
    report = read_json(trial.dir / "propagation.json", "propagation")
    assert report["key_frames"] == [0, 10, 20] and result.trials[0].summary["targets"] == 18
    cm = np.zeros((classes.num_classes, classes.num_classes), np.int64)
    interior = [0, 0]  # right, labelled: pixels 2 px or more from a ground-truth class boundary
    hi = lo = np.zeros(2)
    with Recording(trial.recording_path) as rec:
        poses = smoothed_camera_poses(rec, half_window=report["parameters"]["pose_smoothing"])  # as propagation did
        for f in report["frames"]:
            i = f["frame"]
            lab = read_label(trial.frame_path("labels", i), (H, W), classes)
            gt = read_label(trial.frame_path("ground_truth", i))
            conf = read_confidence(trial.frame_path("confidence", i))
            if f["is_key"]:
                assert np.array_equal(lab, read_label(trial.frame_path("annotations", i)))
                continue
            assert f["keys"] == P.select_keys(i, [0, 10, 20], 20, 2)
            cm += _confusion(lab, gt, classes.num_classes)
            inner = ~cv2.dilate(label_edges(gt).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            mi = inner & (lab != 255) & (gt != 255)
            interior[0] += np.count_nonzero(mi & (lab == gt))
            interior[1] += np.count_nonzero(mi)
            # coverage: the share of depth pixels labelled, as reported, and most of what the keys can see at all
            valid = rec.depth(i) > 0
            assert f["coverage_valid_depth"] == pytest.approx(np.mean(lab[valid] != 255), abs=1e-6)
            assert f["coverage"] == pytest.approx(np.mean(lab != 255), abs=1e-6)  # of the whole frame
            seen = _in_some_key_view(rec, poses, i, f["keys"])
            assert np.count_nonzero(valid & (lab != 255) & ~seen) == 0  # nothing labelled out of every key's view
            assert np.count_nonzero(valid & (lab != 255)) >= 0.95 * np.count_nonzero(seen)
            m = (lab != 255) & (gt != 255)
            ok = lab == gt
            hi = hi + [np.count_nonzero(m & (conf >= 0.9) & ok), np.count_nonzero(m & (conf >= 0.9))]
            lo = lo + [np.count_nonzero(m & (conf < 0.9) & ok), np.count_nonzero(m & (conf < 0.9))]
    accuracy = np.trace(cm) / cm.sum()
    iou = np.diag(cm) / np.maximum(cm.sum(0) + cm.sum(1) - np.diag(cm), 1)
    present = (cm.sum(0) + cm.sum(1)) > 0
    # nearly every error is on a class boundary, where the nearest key pixel may lie across it (every class is in
    # view, so boundaries are many: 2,855 of 2,857 wrong pixels within 1 px of one, seen)
    assert interior[0] / interior[1] >= 0.999
    assert accuracy >= 0.985
    assert iou[present].mean() >= 0.95
    assert report["summary"]["mean_coverage"] >= 0.85
    assert hi[0] / hi[1] > lo[0] / lo[1]  # confidence tells good labels from guesses
    assert hi[0] / hi[1] >= 0.998


def test_realistic_sensor_propagation_stays_accurate_and_the_residual_alignment_adds_labels(tmp_path):
    root = tmp_path / "real"
    synth_collection(root, params=SynthParams(trials=1, frames=FRAMES, height=H, width=W, seed=3, key_every=10))
    trial = Collection.open(root).trial("trial_000")
    classes = ClassMap.load(root / "classes.json")

    def scores(params):
        P.propagate_collection(root, params=params, overwrite=True)
        right = labelled = valid_n = 0
        with Recording(trial.recording_path) as rec:
            for i in range(FRAMES):
                if i % 10 == 0:
                    continue
                lab = read_label(trial.frame_path("labels", i), (H, W), classes)
                gt = read_label(trial.frame_path("ground_truth", i))
                valid = rec.depth(i) > 0
                m = (lab != 255) & valid
                right += np.count_nonzero(m & (lab == gt))
                labelled += np.count_nonzero(m)
                valid_n += np.count_nonzero(valid)
        return right / labelled, labelled / valid_n

    acc, cov = scores(P.PropagationParams())
    plain_acc, plain_cov = scores(P.PropagationParams(residual_align=False))
    assert acc >= 0.98 and cov >= 0.85
    # the images confirm correspondences that the sensor's errors push past the depth tolerance: more labels, as
    # right as the geometry's (on the yard the residual changes the accuracy within 10 frames by -0.01 to +0.04
    # points with its settings, tools/bench_propagation.py: the yard's ~1 px registration error is below what its
    # textures let the images resolve; on 7-Scenes it adds 6-15 points of agreement)
    assert cov > plain_cov
    assert acc >= plain_acc - 5e-4


def test_workers_give_the_same_bytes(coll, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(coll, other)
    P.propagate_collection(coll, params=P.PropagationParams(workers=1))
    assert main(["-q", "propagate-labels", str(other), "--workers", "2"]) == 0
    t1, t2 = coll / "trials/trial_000", other / "trials/trial_000"
    files = sorted(p.relative_to(t1) for p in t1.rglob("*") if p.is_file() and p.parts[-2] in ("labels", "confidence"))
    assert len(files) == 2 * FRAMES
    for rel in files + [Path("propagation.json")]:
        assert (t1 / rel).read_bytes() == (t2 / rel).read_bytes(), rel


class _InlineExecutor:
    """A stand-in for the I/O thread's executor: each task runs at once, in the calling thread."""

    def __init__(self, *args, **kwargs):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args, **kwargs):
        done: concurrent.futures.Future = concurrent.futures.Future()
        try:
            done.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed on as the executor would
            done.set_exception(e)
        return done


def test_threads_read_compute_and_write_beside_each_other_and_change_no_byte(coll, tmp_path, monkeypatch):
    other = tmp_path / "other"
    shutil.copytree(coll, other)
    writers, computers, opencv = set(), set(), set()
    before = cv2.getNumThreads()
    real_write, real_frame = run.write_label, run.propagate_frame

    def write_label(path, label):
        writers.add(threading.current_thread().name)
        return real_write(path, label)

    def propagate_frame(*args, **kwargs):
        computers.add(threading.current_thread().name)
        opencv.add(cv2.getNumThreads())
        return real_frame(*args, **kwargs)

    monkeypatch.setattr(run, "write_label", write_label)
    monkeypatch.setattr(run, "propagate_frame", propagate_frame)
    P.propagate_collection(coll, params=P.PropagationParams(workers=1, threads=3))
    assert writers and all(n.startswith("ctem-propagation-io") for n in writers), writers
    assert computers and all(n.startswith("ctem-propagation_") for n in computers), computers
    assert opencv == {1} and cv2.getNumThreads() == before  # OpenCV's own pool held at one thread, then given back
    writers.clear()
    computers.clear()
    monkeypatch.setattr(run, "ThreadPoolExecutor", _InlineExecutor)
    assert main(["-q", "propagate-labels", str(other), "--threads", "1"]) == 0
    assert writers == computers == {threading.current_thread().name}
    t1, t2 = coll / "trials/trial_000", other / "trials/trial_000"
    files = sorted(p.relative_to(t1) for p in t1.rglob("*") if p.is_file() and p.parts[-2] in ("labels", "confidence"))
    assert len(files) == 2 * FRAMES
    for rel in files + [Path("propagation.json")]:
        assert (t1 / rel).read_bytes() == (t2 / rel).read_bytes(), rel


def test_only_the_key_frames_in_use_are_loaded_once_each(coll, monkeypatch):
    loads, alive = [], []
    real = run.load_key

    def counting(plan, rec, classes, k):
        loads.append(k)
        return real(plan, rec, classes, k)

    real_frame = run.propagate_frame

    def watching(depth, pose, target, keys, camera, params, **kwargs):
        alive.append(len(keys))
        return real_frame(depth, pose, target, keys, camera, params)

    monkeypatch.setattr(run, "load_key", counting)  # as the worker looks them up
    monkeypatch.setattr(run, "propagate_frame", watching)
    P.propagate_collection(coll)
    assert sorted(loads) == [0, 10, 20]  # streamed in order: each key read once, no target cached
    assert max(alive) <= 2


def test_plan_keyframes_reaches_the_goal_and_its_prediction_holds(coll):
    goal = 0.9
    (plan,) = plan_keyframes(coll, params=KeyframePlanParams(coverage=goal)).plans
    trial = Collection.open(coll).trial("trial_000")
    assert read_json(trial.dir / "keyframe_plan.json", "keyframe_plan") == plan.to_json()
    predicted = np.array([f["coverage"] for f in plan.frames])
    assert predicted.min() >= goal
    assert [f["frame"] for f in plan.frames if f["is_key"]] == plan.key_frames
    # the baseline (a key every 10th frame) is what the synth annotated: its prediction matches propagation
    base = plan.baseline
    assert base["key_frames"] == [0, 10, 20] == trial.frames_in("annotations")
    P.propagate_collection(coll)
    got = read_json(trial.dir / "propagation.json", "propagation")
    got_cov = np.array([f["coverage_valid_depth"] for f in got["frames"]])  # the plan predicts valid-depth pixels
    assert base["min_coverage"] == pytest.approx(got_cov.min(), abs=0.03)
    assert base["mean_coverage"] == pytest.approx(got_cov.mean(), abs=0.02)
    assert base["frames_below_goal"] == np.count_nonzero(got_cov < goal) or abs(got_cov - goal).min() < 0.03
    # annotate the planned frames (from the ground truth) and propagate: the plan's prediction holds
    shutil.rmtree(trial.folder("annotations"))
    for k in plan.key_frames:
        write_label(trial.frame_path("annotations", k), read_label(trial.frame_path("ground_truth", k)))
    P.propagate_collection(coll, overwrite=True)
    actual = np.array([f["coverage_valid_depth"]
                       for f in read_json(trial.dir / "propagation.json", "propagation")["frames"]])
    assert np.max(np.abs(actual - predicted)) < 0.03
    assert actual.min() >= goal - 0.02
    # a goal the every-10th keys already meet needs no more keys than they are
    (easy,) = plan_keyframes(coll, params=KeyframePlanParams(coverage=base["min_coverage"]), write=False).plans
    assert len(easy.key_frames) <= len(base["key_frames"])
    assert easy.predicted["min_coverage"] >= base["min_coverage"]


def test_plan_keyframes_cli_prints_the_frames_and_refuses_to_overwrite(coll, capsys):
    assert main(["-q", "plan-keyframes", str(coll), "--trial", "trial_000", "--coverage", "0.8"]) == 0
    out = capsys.readouterr().out
    plan = read_json(coll / "trials/trial_000/keyframe_plan.json", "keyframe_plan")
    assert f"trial_000: annotate frames {' '.join(map(str, plan['key_frames']))}" in out
    assert main(["-q", "plan-keyframes", str(coll), "--coverage", "0.8"]) == 1
    assert main(["-q", "plan-keyframes", str(coll), "--coverage", "1.5", "--no-write"]) == 1


def test_overlay_picture(coll):
    P.propagate_collection(coll)
    out = save_propagation_overlay(coll, "trial_000", [0, 5, 15], coll / "overlay.png")
    from PIL import Image

    with Image.open(out) as im:
        assert im.width > 600 and im.height > 300
        px = np.asarray(im.convert("RGB"))
    assert px.std() > 20  # a picture, not a blank page
    with pytest.raises(Exception, match="frame 99"):
        save_propagation_overlay(coll, "trial_000", [99], coll / "x.png")
