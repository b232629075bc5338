"""Label and confidence PNGs.

* Label maps: single-channel 8-bit PNG (PIL mode ``L``), one class id per pixel, 255 = ignore/unknown.
* Confidence maps: single-channel 8-bit PNG, value = round(255 * confidence), confidence in [0, 1].
* Colour images: 8-bit RGB PNG.

Writes are atomic (temporary name, then rename); reads check size and, given a class map, values.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.classes import ClassMap


def _png_bytes(arr: np.ndarray, mode: str, compress_level: int = 6) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr, mode=mode).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def write_label(path: Path | str, label: np.ndarray, compress_level: int = 6) -> None:
    """Write an (H, W) uint8 label map as an index PNG (zlib ``compress_level`` 0-9: 1 is fastest)."""
    label = np.asarray(label)
    if label.ndim != 2 or label.dtype != np.uint8:
        raise CtemError(f"{path}: a label map must be (H, W) uint8, got {label.shape} {label.dtype}")
    write_bytes(path, _png_bytes(np.ascontiguousarray(label), "L", compress_level))


def read_label(
    path: Path | str, shape: tuple[int, int] | None = None, classes: ClassMap | None = None
) -> np.ndarray:
    """Read an index PNG as (H, W) uint8; check its size against ``shape`` and values against ``classes``."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            if im.mode not in ("L", "P"):
                raise CtemError(f"{path}: a label PNG must be single-channel 8-bit (mode L or P), got {im.mode}")
            label = np.asarray(im).copy()  # mode P: the palette index is the class id
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except (OSError, SyntaxError) as e:
        raise CtemError(f"{path}: not a readable PNG ({e})") from None
    label = label.astype(np.uint8, copy=False)
    if shape is not None and label.shape != tuple(shape):
        raise CtemError(f"{path}: label size {label.shape[1]}x{label.shape[0]} (WxH) does not match the "
                        f"frame size {shape[1]}x{shape[0]}")
    if classes is not None:
        classes.check_labels(label, str(path))
    return label


def write_confidence(path: Path | str, confidence: np.ndarray, compress_level: int = 6) -> None:
    """Write an (H, W) float confidence in [0, 1] as an 8-bit PNG (0-255); uint8 input is taken as already
    scaled (0-255, as stored) and written unchanged."""
    if np.asarray(confidence).dtype == np.uint8:
        write_label(path, np.asarray(confidence), compress_level)
        return
    c = np.clip(np.nan_to_num(np.asarray(confidence, np.float64), nan=0.0), 0.0, 1.0)
    write_bytes(path, _png_bytes(np.round(c * 255.0).astype(np.uint8), "L", compress_level))


def read_confidence(path: Path | str) -> np.ndarray:
    """Read a confidence PNG back to float32 in [0, 1]."""
    return read_label(path).astype(np.float32) / 255.0


def write_rgb(path: Path | str, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise CtemError(f"{path}: an RGB image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    write_bytes(path, _png_bytes(np.ascontiguousarray(image), "RGB"))


def read_rgb(path: Path | str) -> np.ndarray:
    """Read any image file as (H, W, 3) uint8 RGB."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB")).copy()
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except (OSError, SyntaxError) as e:
        raise CtemError(f"{path}: not a readable image ({e})") from None
