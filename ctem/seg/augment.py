"""Training augmentations of the paper (section IV.B) on image/label pairs.

Images are (H, W, 3) uint8 or float32 RGB in 0..255, labels (H, W) uint8 class ids with 255 = ignore. All
randomness comes from the ``numpy.random.Generator`` passed in, so a sample's augmentation depends only on
the seed it was drawn with (not on the number of loader workers).

* resize to the training size (image bilinear or area, label nearest: labels are never interpolated);
* random scale by s in [0.5, 2]: when the scaled pair is larger than the training size a random crop of it,
  when smaller the pair is padded (image with ``fill``, label with the ignore index); per axis, so a pair
  larger in one axis and smaller in the other is both cropped and padded;
* horizontal flip with probability 0.5;
* brightness: the image multiplied by b in [0.9, 1.1] and clipped to 0..255.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: ImageNet mean RGB in 0..255: the pad fill, so that padding becomes 0 after normalisation
MEAN_RGB = (123.675, 116.28, 103.53)
STD_RGB = (58.395, 57.12, 57.375)


@dataclass(frozen=True)
class AugmentConfig:
    """Parameters of :func:`augment_pair` (defaults: the paper's recipe)."""

    scale: tuple[float, float] = (0.5, 2.0)
    hflip_probability: float = 0.5
    brightness: tuple[float, float] = (0.9, 1.1)
    fill: tuple[float, float, float] = MEAN_RGB
    ignore_index: int = 255


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W, 3) -> (height, width, 3): area averaging when shrinking, bilinear when enlarging."""
    if image.shape[:2] == (height, width):
        return image
    shrink = height * width < image.shape[0] * image.shape[1]
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_label(label: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W) uint8 -> (height, width) by nearest neighbour (no new label values appear)."""
    if label.shape == (height, width):
        return label
    return cv2.resize(label, (width, height), interpolation=cv2.INTER_NEAREST)


def crop_or_pad(
    image: np.ndarray,
    label: np.ndarray,
    height: int,
    width: int,
    rng: np.random.Generator,
    fill: tuple[float, float, float] = MEAN_RGB,
    ignore_index: int = 255,
) -> tuple[np.ndarray, np.ndarray]:
    """Bring a pair to (height, width): a random crop along an axis that is too long, padding at the far
    side (image ``fill``, label ``ignore_index``) along an axis that is too short."""
    h, w = label.shape
    if h > height or w > width:
        y0 = int(rng.integers(0, h - height + 1)) if h > height else 0
        x0 = int(rng.integers(0, w - width + 1)) if w > width else 0
        image = image[y0 : y0 + min(h, height), x0 : x0 + min(w, width)]
        label = label[y0 : y0 + min(h, height), x0 : x0 + min(w, width)]
        h, w = label.shape
    if h < height or w < width:
        img = np.empty((height, width, 3), np.float32)
        img[...] = np.asarray(fill, np.float32)
        img[:h, :w] = image
        lab = np.full((height, width), ignore_index, np.uint8)
        lab[:h, :w] = label
        image, label = img, lab
    return image, label


def adjust_brightness(image: np.ndarray, factor: float) -> np.ndarray:
    """(H, W, 3) image times ``factor``, clipped to 0..255, as float32."""
    return np.clip(image.astype(np.float32) * np.float32(factor), 0.0, 255.0)


def augment_pair(
    image: np.ndarray,
    label: np.ndarray,
    size: tuple[int, int],
    config: AugmentConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The training pipeline: (H, W, 3) uint8 image and (H, W) uint8 label -> (h, w, 3) float32 image and
    (h, w) uint8 label at ``size = (h, w)`` (random scale with crop/pad, flip, brightness)."""
    height, width = size
    s = float(rng.uniform(*config.scale))
    sh, sw = max(1, round(height * s)), max(1, round(width * s))
    image = resize_image(image, sh, sw)
    label = resize_label(label, sh, sw)
    image, label = crop_or_pad(image, label, height, width, rng, config.fill, config.ignore_index)
    if rng.random() < config.hflip_probability:
        image = image[:, ::-1]
        label = label[:, ::-1]
    image = adjust_brightness(image, float(rng.uniform(*config.brightness)))
    return np.ascontiguousarray(image), np.ascontiguousarray(label)


def normalize(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB in 0..255 -> (3, H, W) float32 with the ImageNet mean and std removed."""
    img = (image.astype(np.float32) - np.asarray(MEAN_RGB, np.float32)) / np.asarray(STD_RGB, np.float32)
    return np.ascontiguousarray(img.transpose(2, 0, 1))
