"""Every class in every synthetic trial, however short (issue 18): the layout anchors a patch of each terrain type
and rocks on the ground the camera sees, and the rover starts where the camera sees the hall past the yard."""

from __future__ import annotations

import numpy as np
import pytest

from ctem.io.classes import default_ctem
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.synth.generate import make_trial

MIN_SHARE = 0.002  # of a trial's pixels: a class "shows" when it covers at least this (not a stray pixel)


def _trial_shares(seed: int, index: int, frames: int, height: int = 68, width: int = 120) -> np.ndarray:
    """Class shares of the ground truth over all frames of trial ``index`` (labels only, no shading)."""
    classes = default_ctem()
    trial = make_trial(seed, index, frames, height, width, classes)
    counts = np.zeros(classes.num_classes)
    for k in range(frames):
        T_wc = trial.path.pose(trial.times[k : k + 1])[0] @ trial.T_body_camera
        counts += np.bincount(trial.yard.label_view(trial.camera, T_wc).ravel(), minlength=classes.num_classes)
    return counts / counts.sum()


def _check(cases) -> None:
    names = default_ctem().names
    for seed, index, frames in cases:
        shares = _trial_shares(seed, index, frames)
        thin = [f"{names[c]} {100 * shares[c]:.2f} %" for c in range(len(names)) if shares[c] < MIN_SHARE]
        assert not thin, f"seed {seed} trial {index} ({frames} frames): {', '.join(thin)}"


def test_every_class_shows_in_every_short_trial():
    """Several seeds, trials of 1 to 20 frames (0.2-4 s: the rover barely moves), all frames' labels."""
    _check([(seed, index, frames) for seed, frames in enumerate((1, 3, 8, 20, 20)) for index in (0, 1)])


@pytest.mark.slow
def test_every_class_shows_in_every_trial_many_seeds():
    _check([(seed, index, frames) for seed in range(6, 30) for index, frames in ((0, 1), (1, 20), (2, 100))])


def test_the_issue_case_through_ctem_synth(tmp_path):
    """``ctem synth --trials 2 --frames 20 --seed 7`` lacked bedrock in trial 1 (the layout does not depend on the
    image size: checked at 68x120); every class is in each trial's written ground truth."""
    from conftest import synth_yard

    col = Collection.open(synth_yard(tmp_path / "c", "--trials", "2", "--frames", "20", "--height", "68",
                                     "--width", "120", "--seed", "7", "--workers", "0"))
    for t in col.trials():
        labels = np.stack([read_label(t.frame_path("ground_truth", k)) for k in t.frames_in("ground_truth")])
        shares = np.bincount(labels.ravel(), minlength=col.classes.num_classes) / labels.size
        assert np.all(shares >= MIN_SHARE), (t.id, np.round(100 * shares, 2))


def test_label_view_is_the_rendered_label():
    trial = make_trial(2, 0, 3, 54, 96, default_ctem())
    T_wc = trial.path.pose(trial.times[1:2])[0] @ trial.T_body_camera
    np.testing.assert_array_equal(trial.yard.label_view(trial.camera, T_wc),
                                  trial.yard.render(trial.camera, T_wc, shadows=False).label)


def test_anchor_patches_hold_their_type_where_the_camera_looks():
    """Each group of four anchors has one of each terrain type, and each anchor's texel lies in its own patch."""
    trial = make_trial(4, 0, 40, 36, 64, default_ctem())
    yard = trial.yard
    k = len(yard.anchors)
    assert k >= 4 and k % 4 == 0
    for g in range(k // 4):
        assert sorted(yard.patch_types[4 * g : 4 * g + 4].tolist()) == [0, 1, 2, 3]
    np.testing.assert_array_equal(yard.patch_at(yard.anchors), np.arange(k))
