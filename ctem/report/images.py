"""The pictures of a report: JPEG colour, depth and confidence, PNG label layers with transparency, small
JPEG thumbnails. Each is written once at build time, at the size the page shows it.

Shapes: colour (H, W, 3) uint8 RGB; labels (H, W) uint8 class ids with ``ignore`` = unlabelled; depth (H, W)
float metres with 0 = invalid; confidence (H, W) float in [0, 1].
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

# viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's), interpolated linearly: a colour scale without matplotlib
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], np.float64)
ERROR_RGB = (255, 32, 32)


def _lut() -> np.ndarray:
    v = np.linspace(0.0, 1.0, 256) * (len(_VIRIDIS) - 1)
    lo = np.minimum(np.floor(v).astype(int), len(_VIRIDIS) - 2)
    t = (v - lo)[:, None]
    return np.round(_VIRIDIS[lo] * (1 - t) + _VIRIDIS[lo + 1] * t).astype(np.uint8)


VIRIDIS_LUT = _lut()  # (256, 3) uint8


def colormap(values: np.ndarray, invalid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) values in [0, 1] (or uint8 0-255) -> (H, W, 3) uint8 viridis; ``invalid`` pixels black."""
    values = np.asarray(values)
    if values.dtype == np.uint8:
        q = values
    else:
        q = (np.clip(np.nan_to_num(values.astype(np.float32), nan=0.0), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    out = VIRIDIS_LUT[q]
    if invalid is not None:
        out[invalid] = 0
    return out


def scaled_size(shape: tuple[int, int], max_width: int) -> tuple[int, int]:
    """(width, height) of a (H, W) picture scaled down (never up) to at most ``max_width`` wide."""
    h, w = shape
    if w <= max_width:
        return w, h
    return max_width, max(1, round(h * max_width / w))


def _resize(im: Image.Image, size: tuple[int, int], nearest: bool) -> Image.Image:
    if im.size == size:
        return im
    return im.resize(size, Image.NEAREST if nearest else Image.BILINEAR, reducing_gap=None if nearest else 2.0)


def jpeg_bytes(rgb: np.ndarray, size: tuple[int, int], quality: int) -> bytes:
    buf = io.BytesIO()
    _resize(Image.fromarray(np.ascontiguousarray(rgb), "RGB"), size, False).save(
        buf, format="JPEG", quality=int(quality), optimize=True)
    return buf.getvalue()


def palette_png_bytes(index: np.ndarray, palette: np.ndarray, alpha: np.ndarray, size: tuple[int, int]) -> bytes:
    """An index image with a (256, 3) palette and (256,) alpha per index (0 = transparent) as a small PNG."""
    im = Image.fromarray(np.ascontiguousarray(index, np.uint8), "P")
    im.putpalette(np.asarray(palette, np.uint8).reshape(-1).tolist())
    im = _resize(im, size, True)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=False, compress_level=9, transparency=bytes(np.asarray(alpha, np.uint8)))
    return buf.getvalue()


def label_png(label: np.ndarray, colors: np.ndarray, ignore: int, size: tuple[int, int]) -> bytes:
    """Class colours, ``ignore`` transparent."""
    alpha = np.full(256, 255, np.uint8)
    alpha[ignore] = 0
    return palette_png_bytes(label, colors, alpha, size)


def error_png(label: np.ndarray, truth: np.ndarray, ignore: int, size: tuple[int, int]) -> tuple[bytes, float | None]:
    """Red where ``label`` and ``truth`` both label a pixel and disagree, transparent elsewhere; with the
    accuracy (agreeing share of the pixels both label; None when there are none)."""
    both = (label != ignore) & (truth != ignore)
    wrong = both & (label != truth)
    n = int(both.sum())
    palette = np.zeros((256, 3), np.uint8)
    palette[1] = ERROR_RGB
    alpha = np.zeros(256, np.uint8)
    alpha[1] = 255
    data = palette_png_bytes(wrong.astype(np.uint8), palette, alpha, size)
    return data, (1.0 - float(wrong.sum()) / n) if n else None


def blend(rgb: np.ndarray, label: np.ndarray | None, colors: np.ndarray, ignore: int, weight: float) -> np.ndarray:
    """Colour with the label colours blended in at ``weight`` (unlabelled pixels untouched)."""
    if label is None:
        return rgb
    over = colors[label].astype(np.float32)
    keep = (label == ignore)[..., None]
    out = np.where(keep, rgb, (1 - weight) * rgb.astype(np.float32) + weight * over)
    return np.clip(out, 0, 255).astype(np.uint8)


def write(path: Path, data: bytes) -> None:
    """Plain write (the whole report folder is renamed into place at the end); makes the folder if needed."""
    try:
        path.write_bytes(data)
    except FileNotFoundError:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


__all__ = ["blend", "colormap", "error_png", "jpeg_bytes", "label_png", "palette_png_bytes",
           "scaled_size", "write"]
