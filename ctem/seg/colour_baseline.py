"""A per-pixel colour classifier: the floor a segmentation network must clear to show it learnt more than colour.

:class:`GaussianColourClassifier` fits one Gaussian (mean and full 3x3 covariance of RGB) per class on the
labelled pixels of training pairs and labels each pixel with the class of highest posterior (Gaussian
likelihood times the class's training proportion). It sees colour only: a network that beats it by a clear
margin has learnt texture and context, not just the palette.

:func:`colour_baseline` fits it on training (image, label) files at a network's training size and evaluates it
on test files at the labels' own resolution, in the mmsegmentation convention (:mod:`ctem.seg.metrics`).
When the test set has more than a few million pixels, prediction goes through a table of all 2^24 colours,
computed once per fitted classifier: the same decision, to the bit, as scoring each pixel.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.seg.augment import resize_image, resize_label
from ctem.seg.data import native_size
from ctem.seg.metrics import confusion_matrix, jsonable, scores

#: red levels per slab of the colour cube when the look-up table is built (16 x 256 x 256 colours)
_LUT_REDS = 16


class GaussianColourClassifier:
    """Per-class RGB Gaussians with class priors; ``predict((H, W, 3) uint8) -> (H, W) class ids``."""

    def __init__(self, num_classes: int, max_pixels_per_class: int = 200_000, seed: int = 0) -> None:
        self.k = num_classes
        self.max_pixels = max_pixels_per_class
        self.rng = np.random.default_rng(seed)
        self._lut: np.ndarray | None = None

    def fit(self, pairs: list[tuple[np.ndarray, np.ndarray]], ignore_index: int = 255) -> GaussianColourClassifier:
        """Fit on (image (H, W, 3) uint8, label (H, W) uint8) pairs; ``ignore_index`` pixels are left out."""
        per_class: list[list[np.ndarray]] = [[] for _ in range(self.k)]
        counts = np.zeros(self.k, np.int64)
        for image, label in pairs:
            keep = label != ignore_index
            px, lab = image[keep].astype(np.float64), label[keep]
            for c in range(self.k):
                sel = px[lab == c]
                counts[c] += len(sel)
                if len(sel) > 20_000:  # bound memory: a random subset of each image's pixels of the class
                    sel = sel[self.rng.choice(len(sel), 20_000, replace=False)]
                if len(sel):
                    per_class[c].append(sel)
        self.mean = np.zeros((self.k, 3))
        self.inv = np.tile(np.eye(3), (self.k, 1, 1))
        self.logdet = np.zeros(self.k)
        self.log_prior = np.full(self.k, -np.inf)
        total = counts.sum()
        for c in range(self.k):
            if not per_class[c]:
                continue
            x = np.concatenate(per_class[c])
            if len(x) > self.max_pixels:
                x = x[self.rng.choice(len(x), self.max_pixels, replace=False)]
            cov = np.cov(x.T) + np.eye(3) * 1.0  # +1 grey level^2: regularise flat classes
            self.mean[c] = x.mean(0)
            self.inv[c] = np.linalg.inv(cov)
            self.logdet[c] = np.linalg.slogdet(cov)[1]
            self.log_prior[c] = np.log(counts[c] / total)
        self._lut = None
        return self

    def _class_score(self, c: int, r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Log posterior (up to a constant) of class ``c`` for colours given as broadcastable float64 channel
        arrays: the same operations in the same order whatever their shapes, so a table over the colour cube and
        a pixel-by-pixel evaluation agree to the bit."""
        inv, mean = self.inv[c], self.mean[c]
        d0, d1, d2 = r - mean[0], g - mean[1], b - mean[2]
        maha = (inv[0, 0] * (d0 * d0) + inv[1, 1] * (d1 * d1) + inv[2, 2] * (d2 * d2)
                + (inv[0, 1] + inv[1, 0]) * (d0 * d1) + (inv[0, 2] + inv[2, 0]) * (d0 * d2)
                + (inv[1, 2] + inv[2, 1]) * (d1 * d2))
        return -0.5 * (maha + self.logdet[c]) + self.log_prior[c]

    def _best(self, r: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The class of highest score (the lowest id among equals), broadcast over ``r``, ``g``, ``b``."""
        best = self._class_score(0, r, g, b)
        cls = np.zeros(best.shape, np.uint8)
        for c in range(1, self.k):
            sc = self._class_score(c, r, g, b)
            better = sc > best
            best = np.where(better, sc, best)
            cls[better] = c
        return cls

    def predict_direct(self, image: np.ndarray) -> np.ndarray:
        """The class of each pixel, scoring every pixel (what :meth:`predict` computes through its table)."""
        x = np.asarray(image).reshape(-1, 3).astype(np.float64)
        return self._best(x[:, 0], x[:, 1], x[:, 2]).reshape(image.shape[:2])

    def lut(self) -> np.ndarray:
        """(2^24,) uint8: the class of colour ``r << 16 | g << 8 | b`` (built once, a slab of reds at a time)."""
        if self._lut is None:
            table = np.empty((256, 256, 256), np.uint8)
            levels = np.arange(256, dtype=np.float64)
            g, b = levels[None, :, None], levels[None, None, :]
            for r0 in range(0, 256, _LUT_REDS):
                table[r0:r0 + _LUT_REDS] = self._best(levels[r0:r0 + _LUT_REDS, None, None], g, b)
            self._lut = table.reshape(-1)
        return self._lut

    def predict(self, image: np.ndarray) -> np.ndarray:
        """The class of each pixel: through the colour table once :meth:`lut` has built it, else pixel by
        pixel (building the table costs about as much as scoring 4 million pixels)."""
        if self._lut is None:
            return self.predict_direct(image)
        img = np.asarray(image, np.uint8)
        code = (img[..., 0].astype(np.int32) << 16) | (img[..., 1].astype(np.int32) << 8) | img[..., 2]
        return self.lut()[code]


def colour_baseline(
    train_items: list[tuple[Path, Path]],
    test_items: list[tuple[Path, Path]],
    classes: ClassMap,
    size: tuple[int, int],
    seed: int = 0,
) -> dict[str, Any]:
    """Fit the classifier on ``train_items`` (image, label) resized to ``size`` (image by area, label nearest, as
    the network trains) and evaluate it on ``test_items`` at the labels' resolution.

    Returns JSON data: ``miou``, ``pixel_accuracy``, ``mean_accuracy`` (None when undefined), per-class ``iou``
    and ``recall`` (None where undefined), ``confusion`` and ``train_images``.
    """
    k, ignore = classes.num_classes, classes.ignore_index
    h, w = size
    pairs = []
    for image_path, label_path in train_items:
        img = read_rgb(image_path)
        lab = read_label(label_path, img.shape[:2], classes)
        pairs.append((resize_image(img, h, w), resize_label(lab, h, w)))
    clf = GaussianColourClassifier(k, seed=seed).fit(pairs, ignore)
    if test_items:
        th, tw = native_size(test_items[0][0])
        if len(test_items) * th * tw > (1 << 22):  # the table costs about as much as scoring 4 M pixels
            clf.lut()
    cm = np.zeros((k, k), np.int64)
    for image_path, label_path in test_items:
        img = read_rgb(image_path)
        cm += confusion_matrix(clf.predict(img), read_label(label_path, img.shape[:2], classes), k, ignore)
    sc = scores(cm)
    fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
    return {"miou": fin(sc["miou"]), "pixel_accuracy": fin(sc["pixel_accuracy"]),
            "mean_accuracy": fin(sc["mean_accuracy"]), "iou": jsonable(sc["iou"]), "recall": jsonable(sc["recall"]),
            "confusion": cm.tolist(), "train_images": len(train_items)}


__all__ = ["GaussianColourClassifier", "colour_baseline"]
