"""Input files from elsewhere, checked before they are opened, decoded or allocated.

Every file ctem reads as an input (images, label PNGs, recordings, JSON, CSV and text files) goes through
:func:`regular_file` first: anything that is not a regular file (a named pipe, a device, a socket, a folder) is
refused in one line naming the file, from ``os.stat`` alone, before it is opened (opening a named pipe blocks
until someone writes to it; a device such as ``/dev/zero`` never ends). Symbolic links are followed: what they
point to must be a regular file.

Images are opened lazily (Pillow reads the header only) and their declared size is checked against
:data:`MAX_PIXELS` and against the frame size they must match before a pixel is decoded
(:func:`decode_image`). The stated limits:

* :data:`MAX_PIXELS`: 100 megapixels per image (a 10000x10000 picture; the largest frame of a real RGB-D
  camera is about 2 MP), so decoding one image takes at most about 400 MB (RGBA);
* :data:`MAX_FRAMES`: 10 million frames per recording (more than 3 days at 30 Hz);
* :data:`MAX_ARRAY_BYTES`: 2 GiB for any one-dimensional table read whole from a recording (stamps, poses).
"""

from __future__ import annotations

import os
import stat
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from ctem.errors import CtemError

MAX_PIXELS = 100_000_000
"""Most pixels (width x height) of any image ctem decodes: 100 megapixels."""
MAX_FRAMES = 10_000_000
"""Most frames of one recording (and highest frame index + 1 of a frame list)."""
MAX_ARRAY_BYTES = 2 * 1024**3
"""Most bytes of a table read whole from a recording (stamps, poses, wheel logs)."""

_PILLOW_LOCK = threading.Lock()

# what Pillow and its decoders raise on a hostile or damaged file (beside OSError): a header that does not
# parse, a chunk that lies about its length, a palette index out of range, ...
_DECODE_ERRORS = (OSError, SyntaxError, ValueError, EOFError, IndexError, TypeError, KeyError, ArithmeticError,
                  AttributeError, RuntimeError, MemoryError, Image.DecompressionBombError)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def regular_file(path: Path | str, what: str = "file") -> Path:
    """``path`` if it is a regular file (or a link to one); else a CtemError naming it and what it is.

    Decided by ``os.stat`` before anything opens it: a named pipe is never opened (that blocks)."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise CtemError(f"{shown(p)}: file not found") from None
    except NotADirectoryError:
        raise CtemError(f"{shown(p)}: file not found (a parent is not a folder)") from None
    except OSError as e:  # permission, a loop of links, a name too long
        raise CtemError(f"{shown(p)}: {what} cannot be read ({e.strerror or e})") from None
    except ValueError:  # a NUL in the name
        raise CtemError(f"{shown(p)}: {what}: the file name holds a NUL character") from None
    if not stat.S_ISREG(st.st_mode):
        kind = _kind(st.st_mode)
        raise CtemError(f"{p}: {what} is {kind}, not a regular file" if kind != "not a regular file"
                        else f"{p}: {what} is not a regular file")
    return p


def shown(path: Path | str, limit: int = 300) -> str:
    """``path`` for a message: at most ``limit`` characters (a hostile name may be thousands long), NUL shown."""
    text = str(path).replace("\0", "\\0")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_bytes(path: Path | str, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (:func:`regular_file`); a read error is a CtemError naming it."""
    p = regular_file(path, what)
    try:
        return p.read_bytes()
    except OSError as e:
        raise CtemError(f"{p}: {what} cannot be read ({e.strerror or e})") from None


def read_text(path: Path | str, what: str = "file") -> str:
    """The UTF-8 text of the regular file ``path``; bytes that are not UTF-8 are a CtemError naming the file."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise CtemError(f"{path}: {what} is not UTF-8 text (byte {e.start})") from None


def _open_lazy(p: Path, what: str) -> Image.Image:
    """``Image.open`` (the header only) without Pillow's own decompression-bomb check: ctem checks the size
    itself (:func:`check_size`) and names it."""
    with _PILLOW_LOCK, warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        before = Image.MAX_IMAGE_PIXELS
        Image.MAX_IMAGE_PIXELS = None
        try:
            return Image.open(p)
        except FileNotFoundError:
            raise CtemError(f"{p}: file not found") from None
        except Image.UnidentifiedImageError:
            raise CtemError(f"{p}: {what} is not a readable image (unknown format)") from None
        except _DECODE_ERRORS as e:
            raise CtemError(f"{p}: {what} is not a readable image ({_short(e)})") from None
        finally:
            Image.MAX_IMAGE_PIXELS = before


def _short(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def check_size(path: Path | str, size: tuple[int, int], what: str = "image",
               expected: tuple[int, int] | None = None) -> None:
    """Refuse a declared ``size`` (W, H) over :data:`MAX_PIXELS` or other than ``expected`` (H, W)."""
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise CtemError(f"{path}: {what} declares an empty size {w}x{h} (WxH)")
    if w * h > MAX_PIXELS:
        frame = f"; the frame is {expected[1]}x{expected[0]}" if expected is not None else ""
        raise CtemError(f"{path}: {what} declares {w}x{h} (WxH) pixels, more than the limit of "
                        f"{MAX_PIXELS // 1_000_000} megapixels{frame}")
    if expected is not None and (h, w) != (int(expected[0]), int(expected[1])):
        raise CtemError(f"{path}: {what} size {w}x{h} (WxH) does not match the frame size "
                        f"{expected[1]}x{expected[0]}")


def image_size(path: Path | str, what: str = "image") -> tuple[int, int]:
    """(H, W) of the image ``path`` from its header alone (nothing decoded), checked against
    :data:`MAX_PIXELS`."""
    p = regular_file(path, what)
    with _open_lazy(p, what) as im:
        check_size(p, im.size, what)
        return im.height, im.width


def decode_image(path: Path | str, what: str = "image", *, expected: tuple[int, int] | None = None,
                 modes: Sequence[str] | None = None, convert: str | None = None) -> np.ndarray:
    """Decode the image ``path`` as an array, only after its declared size has been checked against
    :data:`MAX_PIXELS` and ``expected`` (H, W) and its mode against ``modes`` (e.g. ``("L", "P")``);
    ``convert``: a Pillow mode to convert to (``"RGB"``). Every failure is a CtemError naming the file."""
    p = regular_file(path, what)
    with _open_lazy(p, what) as im:
        check_size(p, im.size, what, expected)
        if modes is not None and im.mode not in modes:
            raise CtemError(f"{p}: {what} has mode {im.mode}, expected {' or '.join(modes)}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                out = im.convert(convert) if convert is not None and im.mode != convert else im
                arr = np.asarray(out).copy()
        except _DECODE_ERRORS as e:
            raise CtemError(f"{p}: {what} is not a readable image ({_short(e)})") from None
    if arr.shape[:2] != (im.height, im.width):
        raise CtemError(f"{p}: {what} decodes to {arr.shape}, not its declared {im.width}x{im.height}")
    return arr


def check_frame_count(n: int, where: str) -> None:
    """Refuse a declared frame count over :data:`MAX_FRAMES`."""
    if n > MAX_FRAMES:
        raise CtemError(f"{where}: declares {n} frames, more than the limit of {MAX_FRAMES}")


__all__ = ["MAX_ARRAY_BYTES", "MAX_FRAMES", "MAX_PIXELS", "check_frame_count", "check_size", "decode_image",
           "image_size", "read_bytes", "read_text", "regular_file", "shown"]
