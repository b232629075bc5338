"""Label and confidence PNGs.

* Label maps: single-channel 8-bit PNG (PIL mode ``L``), one class id per pixel, 255 = ignore/unknown.
* Confidence maps: single-channel 8-bit PNG, value = round(255 * confidence), confidence in [0, 1].
* Colour images: 8-bit RGB PNG.

Writes are atomic (temporary name, then rename); reads check the declared size before decoding (against the
frame size and :data:`ctem.io.inputs.MAX_PIXELS`) and, given a class map, values.
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.classes import ClassMap
from ctem.io.inputs import decode_image

GREY_PNG_FILTER = cv2.IMWRITE_PNG_FILTER_SUB
"""PNG row filter of label and confidence maps (OpenCV's encoder, with zlib's run-length strategy): maps of regions
compress as well as with the adaptive filters of PIL's encoder, in a quarter of its time. A propagated 960x540 map
of the yard: label at level 6 8.6 kB in 1.7 ms (PIL 8.7 kB in 6.5 ms); confidence at level 1 26.2 kB in 1.7 ms
(PIL 35.9 kB in 5.5 ms)."""


def _png_bytes(arr: np.ndarray, mode: str, compress_level: int = 6) -> bytes:
    if mode == "L":  # (H, W) uint8, written as 8-bit grey
        ok, buf = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, int(compress_level),
                                             cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
                                             cv2.IMWRITE_PNG_FILTER, GREY_PNG_FILTER])
        if not ok:
            raise CtemError(f"could not encode a {arr.shape} map as PNG")
        return buf.tobytes()
    buf = io.BytesIO()
    Image.fromarray(arr, mode=mode).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def write_label(path: Path | str, label: np.ndarray, compress_level: int = 6) -> None:
    """Write an (H, W) uint8 label map as an index PNG (zlib ``compress_level`` 0-9: 1 is fastest)."""
    label = np.asarray(label)
    if label.ndim != 2 or label.dtype != np.uint8:
        raise CtemError(f"{path}: a label map must be (H, W) uint8, got {label.shape} {label.dtype}")
    write_bytes(path, _png_bytes(np.ascontiguousarray(label), "L", compress_level), clean=False)


def read_label(
    path: Path | str, shape: tuple[int, int] | None = None, classes: ClassMap | None = None
) -> np.ndarray:
    """Read an index PNG as (H, W) uint8; check its size against ``shape`` and values against ``classes``.

    The declared size is checked (against ``shape`` and :data:`ctem.io.inputs.MAX_PIXELS`) before a pixel is
    decoded; anything but a regular file is refused unopened (:mod:`ctem.io.inputs`)."""
    path = Path(path)
    label = decode_image(path, "label PNG", expected=shape, modes=("L", "P"))
    label = label.astype(np.uint8, copy=False)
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
    write_bytes(path, _png_bytes(np.round(c * 255.0).astype(np.uint8), "L", compress_level), clean=False)


def read_confidence(path: Path | str) -> np.ndarray:
    """Read a confidence PNG back to float32 in [0, 1]."""
    return read_label(path).astype(np.float32) / 255.0


def write_rgb(path: Path | str, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise CtemError(f"{path}: an RGB image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    write_bytes(path, _png_bytes(np.ascontiguousarray(image), "RGB"), clean=False)


def read_rgb(path: Path | str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read any image file as (H, W, 3) uint8 RGB; its declared size is checked (against ``shape`` (H, W) when
    given, and :data:`ctem.io.inputs.MAX_PIXELS`) before it is decoded."""
    return decode_image(path, "image", expected=shape, convert="RGB")
