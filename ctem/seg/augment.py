"""Training augmentations of the paper (section IV.B) on image/label pairs.

Images are (H, W, 3) uint8 or float32 RGB in 0..255, labels (H, W) uint8 class ids with 255 = ignore. All
randomness comes from the ``numpy.random.Generator`` passed in, so a sample's augmentation depends only on
the seed it was drawn with (not on the number of loader workers).

* resize to the training size (image bilinear or area, label nearest: labels are never interpolated);
* random scale by s in [0.5, 2]: when the scaled pair is larger than the training size a random crop of it,
  when smaller the pair is padded (image with ``fill``, label with the ignore index); per axis, so a pair
  larger in one axis and smaller in the other is both cropped and padded. With ``crop`` set the crop (or pad)
  is to that size instead: the network then sees the pair at the training size's scale at the cost of a
  ``crop``-sized one (mmsegmentation's resize-then-random-crop);
* horizontal flip with probability 0.5;
* brightness: the image multiplied by b in [0.9, 1.1] and clipped to 0..255.

Training runs this in two halves with the same draws and the same bytes (:func:`augment_pair` followed by
:func:`normalize` is the reference, and the tests hold them equal): per pair, :func:`place_pair` does the
geometry on uint8 (resize, crop, flip) and returns the pair at the training size with where its padding lies
and its brightness factor (:class:`Placed`); then the arithmetic (pad fill, brightness, clip, normalisation)
either per pair on CPU by table look-up (:func:`finish_pair`: the 256 values of each channel computed by the
reference's own float32 operations, one pass over the pixels), or per batch in torch on the training device
(:func:`finish_batch`: on a GPU, so that the loader moves uint8, a quarter of float32).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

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
    #: (h, w) the scaled pair is cropped or padded to; None: the training size
    crop: tuple[int, int] | None = None

    def out_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """(h, w) of a pair augmented for the training size ``size``."""
        return (int(self.crop[0]), int(self.crop[1])) if self.crop is not None else (int(size[0]), int(size[1]))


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
    (h, w) uint8 label at ``size = (h, w)``, or at ``config.crop`` where set (random scale with crop/pad, flip,
    brightness)."""
    height, width = size
    s = float(rng.uniform(*config.scale))
    sh, sw = max(1, round(height * s)), max(1, round(width * s))
    image = resize_image(image, sh, sw)
    label = resize_label(label, sh, sw)
    image, label = crop_or_pad(image, label, *config.out_size(size), rng, config.fill, config.ignore_index)
    if rng.random() < config.hflip_probability:
        image = image[:, ::-1]
        label = label[:, ::-1]
    image = adjust_brightness(image, float(rng.uniform(*config.brightness)))
    return np.ascontiguousarray(image), np.ascontiguousarray(label)


def normalize(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB in 0..255 -> (3, H, W) float32 with the ImageNet mean and std removed."""
    img = (image.astype(np.float32) - np.asarray(MEAN_RGB, np.float32)) / np.asarray(STD_RGB, np.float32)
    return np.ascontiguousarray(img.transpose(2, 0, 1))


@dataclass(frozen=True)
class Placed:
    """A pair at the training size after the geometry of :func:`augment_pair`, before its arithmetic.

    Pixels of ``image`` outside the first ``rows`` rows and ``cols`` columns (counted from the left, or from the
    right when ``flip``) are padding: their value is meaningless here and :func:`finish_batch` sets them to
    the fill; ``label`` there already holds the ignore index."""

    image: np.ndarray  #: (h, w, 3) uint8
    label: np.ndarray  #: (h, w) uint8
    rows: int
    cols: int
    flip: bool
    brightness: float


def place_pair(
    image: np.ndarray,
    label: np.ndarray,
    size: tuple[int, int],
    config: AugmentConfig | None,
    rng: np.random.Generator | None = None,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> Placed:
    """The geometry of :func:`augment_pair` on (H, W, 3) uint8 and (H, W) uint8, drawing from ``rng`` exactly
    what it draws, in the same order; with ``config`` None only the resize to ``size`` (no draw). ``out``:
    (h, w, 3) and (h, w) uint8 arrays to write the pair into (a slot of a batch), else new ones; (h, w) is
    ``config.out_size(size)``."""
    height, width = size if config is None else config.out_size(size)
    out_img, out_lab = out if out is not None else (np.empty((height, width, 3), np.uint8),
                                                    np.empty((height, width), np.uint8))
    if config is None:
        out_img[...] = resize_image(image, height, width)
        out_lab[...] = resize_label(label, height, width)
        return Placed(out_img, out_lab, height, width, False, 1.0)
    assert rng is not None, "augmentation needs a random generator"
    s = float(rng.uniform(*config.scale))
    sh, sw = max(1, round(size[0] * s)), max(1, round(size[1] * s))
    image = resize_image(image, sh, sw)
    label = resize_label(label, sh, sw)
    y0 = x0 = 0
    if sh > height or sw > width:  # the draws of crop_or_pad
        y0 = int(rng.integers(0, sh - height + 1)) if sh > height else 0
        x0 = int(rng.integers(0, sw - width + 1)) if sw > width else 0
    rows, cols = min(sh, height), min(sw, width)
    flip = bool(rng.random() < config.hflip_probability)
    brightness = float(rng.uniform(*config.brightness))
    src_img = image[y0 : y0 + rows, x0 : x0 + cols]
    src_lab = label[y0 : y0 + rows, x0 : x0 + cols]
    if rows < height or cols < width:
        out_img[...] = 0
        out_lab[...] = config.ignore_index
    if flip:  # padding at the far side, then the whole pair mirrored: the content ends at the right
        out_img[:rows, width - cols :] = src_img[:, ::-1]
        out_lab[:rows, width - cols :] = src_lab[:, ::-1]
    else:
        out_img[:rows, :cols] = src_img
        out_lab[:rows, :cols] = src_lab
    return Placed(out_img, out_lab, rows, cols, flip, brightness)


def _padding(rows: int, cols: int, flip: bool, height: int, width: int) -> tuple[slice | None, slice | None]:
    """(rows, columns) of a placed pair's padding: the rows below its content, the columns beside it."""
    r = slice(rows, height) if rows < height else None
    c = (slice(0, width - cols) if flip else slice(cols, width)) if cols < width else None
    return r, c


def pixel_table(brightness: float, fill: tuple[float, float, float] = MEAN_RGB) -> tuple[np.ndarray, np.ndarray]:
    """The arithmetic of :func:`augment_pair` and :func:`normalize` for one brightness factor, tabulated:
    ((3, 256) float32 network value of each channel and uint8 value, (3,) float32 value of a pad pixel), by
    the very float32 operations they do, so a look-up gives their bytes."""
    b = np.float32(brightness)
    mean, std = np.asarray(MEAN_RGB, np.float32), np.asarray(STD_RGB, np.float32)
    v = np.arange(256, dtype=np.float32)[:, None]
    table = (np.clip(v * b, 0.0, 255.0) - mean) / std
    pad = (np.clip(np.asarray(fill, np.float32)[None] * b, 0.0, 255.0) - mean) / std
    return np.ascontiguousarray(table.T), pad[0]


def finish_pair(placed: Placed, out: np.ndarray, fill: tuple[float, float, float] = MEAN_RGB) -> None:
    """The arithmetic of one placed pair into ``out`` ((3, h, w) float32, C-contiguous), by table look-up
    (:func:`pixel_table`, ``cv2.LUT``): one pass over the pixels, the bytes of :func:`finish_batch`."""
    table, pad = pixel_table(placed.brightness, fill)
    channels = cv2.split(placed.image)
    for c in range(3):
        dst = out[c]
        got = cv2.LUT(channels[c], table[c].reshape(1, 256), dst=dst)
        if not np.may_share_memory(got, dst):  # pragma: no cover - cv2 wrote elsewhere
            dst[...] = got
    height, width = placed.label.shape
    r, c = _padding(placed.rows, placed.cols, placed.flip, height, width)
    for ch in range(3):
        if r is not None:
            out[ch, r, :] = pad[ch]
        if c is not None:
            out[ch, :, c] = pad[ch]


def finish_batch(
    images: torch.Tensor,
    rows: torch.Tensor,
    cols: torch.Tensor,
    flip: torch.Tensor,
    brightness: torch.Tensor,
    fill: tuple[float, float, float] = MEAN_RGB,
) -> torch.Tensor:
    """The arithmetic of :func:`augment_pair` and :func:`normalize` on a batch of :class:`Placed` pairs:
    (B, h, w, 3) uint8 and (B,) rows, cols, flip, brightness -> (B, 3, h, w) float32 network input, on the
    device ``images`` is on. In float32, operation by operation as numpy does it, so the same bytes."""
    dev = images.device
    b, h, w, _ = images.shape
    x = images.to(torch.float32)
    padded = bool((rows < h).any()) or bool((cols < w).any())  # asked where rows and cols are (the CPU): no sync
    rows, cols, flip = rows.to(dev), cols.to(dev), flip.to(dev)
    if padded:
        r = torch.arange(h, device=dev)[None, :] < rows[:, None]  # (B, h)
        c = torch.arange(w, device=dev)[None, :]
        c = torch.where(flip[:, None], c >= w - cols[:, None], c < cols[:, None])  # (B, w)
        valid = (r[:, :, None] & c[:, None, :])[..., None]
        x = torch.where(valid, x, torch.tensor(fill, dtype=torch.float32, device=dev))
    x.mul_(brightness.to(device=dev, dtype=torch.float32)[:, None, None, None]).clamp_(0.0, 255.0)
    x.sub_(torch.tensor(MEAN_RGB, dtype=torch.float32, device=dev)).div_(torch.tensor(STD_RGB, dtype=torch.float32,
                                                                                       device=dev))
    return x.permute(0, 3, 1, 2).contiguous()
