"""``propagate-labels --complete PX``: pixels no key labelled, completed from their labelled neighbours in the image
(one class in reach, of like colour), checked on drawn labels and on a realistic yard against its ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_ctem

from ctem.io.labels import read_confidence, read_label
from ctem.io.layout import Collection
from ctem.io.schema import read_json
from ctem.labels import propagation as P
from ctem.labels.propagation.complete import COMPLETE_STEP, COMPLETED_CONFIDENCE, complete_labels
from ctem.stage import ParamError
from ctem.synth.generate import SynthParams, synth_collection

GREY, SAND = (120, 120, 120), (200, 170, 110)


def picture(h: int = 60, w: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """Class 1 (grey) on the left half, class 2 (sand) on the right, each coloured alike."""
    label = np.full((h, w), 1, np.uint8)
    label[:, w // 2:] = 2
    color = np.empty((h, w, 3), np.uint8)
    color[:, : w // 2] = GREY
    color[:, w // 2:] = SAND
    return label, color


def test_an_unseen_strip_is_completed_within_reach_and_no_further():
    label, color = picture()
    truth = label.copy()
    label[:20] = 255  # the top 20 rows: no key saw them
    done = complete_labels(label, color, reach=12)
    rows = np.flatnonzero(done.any(1))
    assert rows.min() == 20 - 2 * COMPLETE_STEP and rows.max() == 19  # two passes of 6 px: 12 rows up
    assert np.all(label[:8] == 255)  # beyond reach: a person draws it
    assert np.all(label[8:14] != 255)
    assert np.array_equal(label[done], truth[done])  # every completed pixel right
    assert np.array_equal(done, (label != 255) & (np.arange(60)[:, None] < 20))


def test_pixels_near_a_class_boundary_stay_unknown():
    label, color = picture()
    truth = label.copy()
    label[:20] = 255
    complete_labels(label, color, reach=6)  # one pass
    mid = label.shape[1] // 2
    # a square that holds both classes: left unlabelled
    assert np.all(label[14:20, mid - COMPLETE_STEP:mid + COMPLETE_STEP] == 255)
    assert np.all(label[14:20, : mid - COMPLETE_STEP] == 1) and np.all(label[14:20, mid + COMPLETE_STEP:] == 2)
    assert np.all(label[:14] == 255)
    on = label != 255
    assert np.array_equal(label[on], truth[on])


def test_a_pixel_whose_colour_differs_from_the_class_it_would_join_stays_unknown():
    label, color = picture()
    label[:20] = 255
    color[10:20, 5:15] = (30, 90, 200)  # something else, unseen, inside the grey class's reach
    complete_labels(label, color, reach=12)
    assert np.all(label[10:20, 5:15] == 255)
    assert np.all(label[10:20, 16:30] == 1)


def test_off_and_nothing_to_complete_from():
    label, color = picture()
    label[:20] = 255
    before = label.copy()
    assert not complete_labels(label, color, reach=0).any() and np.array_equal(label, before)
    empty = np.full_like(label, 255)
    assert not complete_labels(empty, color, reach=12).any() and np.all(empty == 255)
    with pytest.raises(ValueError, match="differ in size"):
        complete_labels(label, color[:10], reach=12)


FRAMES, H, W = 21, 135, 240


@pytest.fixture(scope="module")
def yard(tmp_path_factory):
    """A realistic-sensor trial, keys every 10th frame, propagated without and with completion (12 px)."""
    root = tmp_path_factory.mktemp("complete") / "coll"
    synth_collection(root, params=SynthParams(trials=1, frames=FRAMES, height=H, width=W, seed=5, key_every=10,
                                              sensor="realistic"))
    P.propagate_collection(root)
    trial = Collection.open(root).trial("trial_000")
    before = {i: read_label(trial.frame_path("labels", i)) for i in range(FRAMES)}
    report_before = read_json(trial.dir / "propagation.json", "propagation")
    P.propagate_collection(root, params=P.PropagationParams(complete=12), overwrite=True)
    return root, before, report_before


def test_completion_labels_more_of_each_frame_and_is_right_against_the_ground_truth(yard):
    root, before, report_before = yard
    trial = Collection.open(root).trial("trial_000")
    report = read_json(trial.dir / "propagation.json", "propagation")  # validated against its schema
    assert report["parameters"]["complete"] == 12 and report_before["parameters"]["complete"] == 0
    right = completed = unknown = 0
    for f, f0 in zip(report["frames"], report_before["frames"], strict=True):
        i = f["frame"]
        lab = read_label(trial.frame_path("labels", i))
        gt = read_label(trial.frame_path("ground_truth", i))
        new = (before[i] == 255) & (lab != 255)
        if f["is_key"]:
            assert not new.any() and f["completed"] == 0.0  # a person's labels are left as drawn
            continue
        # nothing else changes: the completed pixels are the only difference, at the completed confidence
        assert np.array_equal(lab[before[i] != 255], before[i][before[i] != 255])
        conf = read_confidence(trial.frame_path("confidence", i))
        assert np.allclose(conf[new], COMPLETED_CONFIDENCE, atol=1 / 255)
        assert f["completed"] == pytest.approx(np.count_nonzero(new) / lab.size, abs=1e-6)
        assert f["coverage"] == pytest.approx(f0["coverage"] + f["completed"], abs=2e-6)
        right += int(np.count_nonzero(new & (lab == gt)))
        completed += int(np.count_nonzero(new))
        unknown += int(np.count_nonzero(before[i] == 255))
    assert completed / unknown > 0.2
    assert right / completed >= 0.98  # measured: 1.0 on this trial (32 % of its unknown pixels)


def test_the_command_takes_complete_and_refuses_a_negative_reach(yard, tmp_path):
    root, _, _ = yard
    r = run_ctem("propagate-labels", str(root), "--complete", "-3", "--overwrite")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "complete" in r.stderr
    r = run_ctem("propagate-labels", str(root), "--complete", "12", "--no-residual-align", "--overwrite")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "residual alignment" in r.stderr, r.stderr
    assert json.loads((root / "trials" / "trial_000" / "propagation.json").read_text())["parameters"]["complete"] == 12
    with pytest.raises(ParamError, match="complete"):
        P.PropagationParams(complete=12, residual_align=False)
