"""The weighted cross-entropy (eq. 1-3), mmseg metrics, and the augmentations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ctem.errors import CtemError
from ctem.seg.augment import AugmentConfig, adjust_brightness, augment_pair, crop_or_pad, normalize
from ctem.seg.losses import WeightedCrossEntropy, class_weights
from ctem.seg.metrics import confusion_matrix, scores

torch.set_num_threads(1)


# --- class weights (eq. 3) -------------------------------------------------------------------------------
def test_class_weights_match_eq3_by_hand():
    p = [0.5, 0.3, 0.2, 0.0]
    inv = [1 / math.log(0.5 + 1.1), 1 / math.log(0.3 + 1.1), 1 / math.log(0.2 + 1.1), 1 / math.log(1.1)]
    expected = [v / sum(inv) for v in inv]
    w = class_weights(p, c=1.1)
    np.testing.assert_allclose(w, expected, rtol=1e-12)
    # by hand: 1/ln 1.6 = 2.1276, 1/ln 1.4 = 2.9720, 1/ln 1.3 = 3.8115, 1/ln 1.1 = 10.4921; sum 19.4032
    np.testing.assert_allclose(w, [0.10965, 0.15317, 0.19644, 0.54074], atol=5e-5)
    assert w.sum() == pytest.approx(1.0)
    assert list(np.argsort(w)) == [0, 1, 2, 3]  # rarer classes weigh more


def test_class_weights_reject_bad_input():
    with pytest.raises(CtemError):
        class_weights([0.5, -0.1])
    with pytest.raises(CtemError):
        class_weights([0.5, 0.5], c=1.0)


# --- loss (eq. 1-2) --------------------------------------------------------------------------------------
def _hand_loss(logits: np.ndarray, target: np.ndarray, w: np.ndarray) -> float:
    """Eq. 1 over labelled pixels, by explicit loops."""
    k, h, wd = logits.shape[1:]
    total, n = 0.0, 0
    for b in range(logits.shape[0]):
        for y in range(h):
            for x in range(wd):
                t = target[b, y, x]
                if t == 255:
                    continue
                z = logits[b, :, y, x]
                logp = z[t] - math.log(sum(math.exp(v) for v in z))
                total += -w[t] * logp
                n += 1
    return total / n


def test_loss_equals_eq1_by_hand_and_ignores_255():
    rng = np.random.default_rng(1)
    logits = rng.normal(size=(2, 4, 3, 5))
    target = rng.integers(0, 4, size=(2, 3, 5))
    target[0, 0, :3] = 255
    target[1, 2, 4] = 255
    w = class_weights([0.4, 0.3, 0.2, 0.1])
    loss = WeightedCrossEntropy(w)(torch.tensor(logits, dtype=torch.float32), torch.tensor(target))
    assert float(loss) == pytest.approx(_hand_loss(logits, target, w), rel=1e-5)
    # changing the logits of ignored pixels changes nothing
    logits2 = logits.copy()
    logits2[0, :, 0, :3] += rng.normal(scale=50.0, size=(4, 3))
    loss2 = WeightedCrossEntropy(w)(torch.tensor(logits2, dtype=torch.float32), torch.tensor(target))
    assert float(loss2) == pytest.approx(float(loss), rel=1e-6)


def test_fully_ignored_batch_gives_zero_loss_and_zero_gradient():
    logits = torch.randn(2, 6, 4, 4, requires_grad=True)
    target = torch.full((2, 4, 4), 255, dtype=torch.long)
    loss = WeightedCrossEntropy(class_weights([1 / 6] * 6))(logits, target)
    loss.backward()
    assert float(loss.detach()) == 0.0
    assert logits.grad is not None
    assert torch.isfinite(logits.grad).all() and float(logits.grad.abs().max()) == 0.0


def test_loss_gradient_only_reaches_labelled_pixels():
    logits = torch.randn(1, 3, 2, 2, requires_grad=True)
    target = torch.tensor([[[0, 255], [2, 255]]])
    WeightedCrossEntropy([0.2, 0.3, 0.5])(logits, target).backward()
    g = logits.grad[0].abs().sum(0)
    assert g[0, 1] == 0 and g[1, 1] == 0 and g[0, 0] > 0 and g[1, 0] > 0


# --- metrics (mmseg convention) ---------------------------------------------------------------------------
def test_scores_on_a_hand_made_confusion_matrix():
    # rows truth, columns prediction; class 3 absent from labels and predictions; class 2 present, never hit
    cm = np.array([[50, 10, 0, 0], [5, 30, 5, 0], [0, 10, 0, 0], [0, 0, 0, 0]])
    s = scores(cm)
    # IoU0 = 50 / (60 + 55 - 50) = 50/65; IoU1 = 30 / (40 + 50 - 30) = 30/60; IoU2 = 0 / (10 + 5 - 0) = 0
    np.testing.assert_allclose(s["iou"][:3], [50 / 65, 0.5, 0.0])
    assert np.isnan(s["iou"][3])
    assert s["miou"] == pytest.approx((50 / 65 + 0.5 + 0.0) / 3)
    assert s["pixel_accuracy"] == pytest.approx(80 / 110)
    np.testing.assert_allclose(s["recall"][:3], [50 / 60, 30 / 40, 0.0])
    assert s["mean_accuracy"] == pytest.approx((50 / 60 + 0.75 + 0.0) / 3)
    np.testing.assert_allclose(s["precision"][:3], [50 / 55, 30 / 50, 0.0])


def test_confusion_matrix_against_a_loop_and_drops_ignore():
    rng = np.random.default_rng(3)
    label = rng.integers(0, 5, size=(7, 9)).astype(np.uint8)
    label[rng.random((7, 9)) < 0.3] = 255
    pred = rng.integers(0, 5, size=(7, 9))
    cm = confusion_matrix(pred, label, 5)
    ref = np.zeros((5, 5), np.int64)
    for t, p in zip(label.ravel(), pred.ravel(), strict=True):
        if t != 255:
            ref[t, p] += 1
    np.testing.assert_array_equal(cm, ref)
    assert cm.sum() == int((label != 255).sum())
    with pytest.raises(CtemError, match="does not match"):
        confusion_matrix(pred[:3], label, 5)


def test_accumulated_iou_is_not_a_mean_of_per_image_ious():
    a_lab, a_pred = np.array([0, 0, 0, 1]), np.array([0, 0, 0, 0])
    b_lab, b_pred = np.array([1, 1, 1, 1]), np.array([1, 1, 1, 1])
    cm = confusion_matrix(a_pred, a_lab, 2) + confusion_matrix(b_pred, b_lab, 2)
    # totals: class 0 I=3 U=4; class 1 I=4 U=5
    np.testing.assert_allclose(scores(cm)["iou"], [3 / 4, 4 / 5])


# --- augmentations --------------------------------------------------------------------------------------
def _pair(h=40, w=60):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    label = (np.arange(w)[None, :].repeat(h, 0) % 5).astype(np.uint8)
    return image, label


def test_pad_fills_image_and_labels_ignore():
    image, label = _pair(10, 12)
    img, lab = crop_or_pad(image, label, 16, 20, np.random.default_rng(0), fill=(1.0, 2.0, 3.0))
    assert img.shape == (16, 20, 3) and lab.shape == (16, 20)
    assert (lab[10:] == 255).all() and (lab[:, 12:] == 255).all()
    np.testing.assert_array_equal(lab[:10, :12], label)
    np.testing.assert_array_equal(img[12, 15], [1.0, 2.0, 3.0])


def test_crop_is_a_window_of_the_input():
    image, label = _pair(30, 40)
    img, lab = crop_or_pad(image, label, 20, 25, np.random.default_rng(5))
    found = [(y, x) for y in range(11) for x in range(16) if np.array_equal(image[y : y + 20, x : x + 25], img)]
    assert len(found) >= 1
    y, x = found[0]
    np.testing.assert_array_equal(label[y : y + 20, x : x + 25], lab)


def test_augment_pair_size_values_and_reproducibility():
    image, label = _pair()
    cfg = AugmentConfig()
    outs = [augment_pair(image, label, (32, 48), cfg, np.random.default_rng([7, 1, i])) for i in range(20)]
    for img, lab in outs:
        assert img.shape == (32, 48, 3) and lab.shape == (32, 48)
        assert img.dtype == np.float32 and 0 <= img.min() and img.max() <= 255
        assert set(np.unique(lab)) <= {0, 1, 2, 3, 4, 255}  # nearest: no new label values
    assert any((lab == 255).any() for _, lab in outs)  # some scales < 1 padded
    assert any(not (lab == 255).any() for _, lab in outs)  # some scales > 1 cropped
    a = augment_pair(image, label, (32, 48), cfg, np.random.default_rng([7, 1, 3]))
    np.testing.assert_array_equal(a[0], outs[3][0])
    np.testing.assert_array_equal(a[1], outs[3][1])


def test_flip_moves_image_and_label_together():
    image, label = _pair(32, 48)
    cfg = AugmentConfig(scale=(1.0, 1.0), hflip_probability=1.0, brightness=(1.0, 1.0))
    img, lab = augment_pair(image, label, (32, 48), cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(lab, label[:, ::-1])
    np.testing.assert_array_equal(img, image[:, ::-1].astype(np.float32))


def test_brightness_scales_and_clips():
    img = np.array([[[100, 200, 250]]], np.uint8)
    np.testing.assert_allclose(adjust_brightness(img, 1.1), [[[110, 220, 255]]])
    np.testing.assert_allclose(adjust_brightness(img, 0.9), [[[90, 180, 225]]])
    cfg = AugmentConfig(scale=(1.0, 1.0), hflip_probability=0.0)
    image, label = _pair(8, 8)
    image = np.full_like(image, 100)
    for i in range(10):
        out, _ = augment_pair(image, label, (8, 8), cfg, np.random.default_rng(i))
        assert 90.0 - 1e-3 <= out.min() and out.max() <= 110.0 + 1e-3


def test_normalize_layout():
    img = np.zeros((4, 5, 3), np.float32)
    out = normalize(img)
    assert out.shape == (3, 4, 5) and out.dtype == np.float32
    assert out[0, 0, 0] == pytest.approx(-123.675 / 58.395)
