"""Names and paths that come from untrusted input: trial ids, file names and member paths named by a task.json,
a LabelMe file, a CVAT export, a manifest or an option.

* :func:`plain_name`: one file or folder name, never a path: not empty, not ``.`` or ``..``, no ``/`` or ``\\``,
  no drive letter (``C:``), no NUL or other control character. Anything else is refused in one line that names
  where the name came from and the field.
* :func:`relative_name`: a relative path inside a folder (``JPEGImages/x.png``): ``/``-separated plain names.
* :func:`inside`: a path, symbolic links resolved, must lie inside its input's root.
* :func:`input_files`: the regular files of an input folder, by suffix.

Symbolic links inside an input (a task folder, an annotation or CVAT export folder): a link to a **regular file
inside the same input** (its root resolved once: the root itself may be a link the user named) is followed; a
link that leads out of the input, or to something that is not a regular file, is refused in one line; a linked
folder is not descended (its files are not the input's). Zip members that are links are refused before anything
is unpacked (:mod:`ctem.io.archive`). A FIFO, device or socket is refused, never opened (opening a FIFO blocks).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

from ctem.errors import CtemError
from ctem.io.inputs import regular_file

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_DRIVE = re.compile(r"^[A-Za-z]:")
MAX_NAME = 255
"""Longest name accepted (bytes of UTF-8): the limit of common file systems."""


def _why_not_plain(value: object) -> str | None:
    if not isinstance(value, str):
        return f"not a string ({type(value).__name__})"
    if not value:
        return "empty"
    if value in (".", ".."):
        return f"{value!r} names a folder, not a file"
    if "/" in value or "\\" in value:
        return "contains a path separator ('/' or '\\')"
    m = _CONTROL.search(value)
    if m:
        return f"contains control character {m.group()!r}"
    if _DRIVE.match(value):
        return "starts with a drive letter"
    try:
        encoded = value.encode("utf-8")
    except UnicodeEncodeError:
        return "is not valid Unicode text"
    if len(encoded) > MAX_NAME:
        return f"is longer than {MAX_NAME} bytes"
    return None


def plain_name(value: object, what: str, source: str) -> str:
    """``value`` if it is a plain name (see the module doc), else a CtemError ``SOURCE: WHAT 'VALUE' is not a plain
    name (why)``; ``what`` names the field (``field trial``, ``trial id``), ``source`` the file or option it came
    from."""
    why = _why_not_plain(value)
    if why is not None:
        raise CtemError(f"{source}: {what} {_shown(value)} is not a plain name: {why}")
    return value  # type: ignore[return-value]


def relative_name(value: object, what: str, source: str) -> str:
    """``value`` if it is a relative path of plain names joined by ``/`` (``JPEGImages/x.png``), else a CtemError
    as :func:`plain_name`'s."""
    if not isinstance(value, str) or not value:
        why = "empty" if value == "" else f"not a string ({type(value).__name__})"
        raise CtemError(f"{source}: {what} {_shown(value)} is not a relative path: {why}")
    if value.startswith("/") or value.startswith("\\") or _DRIVE.match(value):
        raise CtemError(f"{source}: {what} {_shown(value)} is an absolute path (a path inside the input is needed)")
    for part in value.split("/"):
        why = _why_not_plain(part)
        if why is not None:
            raise CtemError(f"{source}: {what} {_shown(value)} is not a path inside the input: part {_shown(part)} "
                            f"{why}")
    return value


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def inside(path: Path, root: Path, shown: str) -> Path:
    """``path`` with its links resolved, refused (``shown`` names it) unless it lies inside ``root`` (resolved)."""
    try:
        real = path.resolve(strict=False)
        base = root.resolve(strict=False)
    except (OSError, RuntimeError) as e:  # a link loop
        raise CtemError(f"{shown}: cannot resolve the path ({e})") from None
    if real != base and not real.is_relative_to(base):
        raise CtemError(f"{shown}: a symbolic link out of {root} (to {real}): not followed")
    return real


def regular_input(path: Path, root: Path | None, shown: str) -> Path:
    """``path`` if it is (or links, inside ``root``, to) a regular file; a FIFO, device, socket or folder is refused
    without being opened (:func:`ctem.io.inputs.regular_file`). ``root`` None: a file the user named, whose links
    are followed wherever they lead."""
    if root is not None:
        inside(path, root, shown)
    try:
        regular_file(path)
    except CtemError as e:
        raise CtemError(renamed(e, path, shown)) from None
    return path


def renamed(e: CtemError, path: Path, shown: str) -> str:
    """The message of ``e`` with the path ``path`` named as ``shown`` (a member of a zip as ``ZIP:member``)."""
    text = str(e)
    return text.replace(str(path), shown, 1) if str(path) in text else f"{shown}: {text}"


def input_files(root: Path, folder: Path, suffix: str, shown: Callable[[Path], str] = str,
                recursive: bool = False, exclude: tuple[str, ...] = ()) -> list[Path]:
    """The files ``*SUFFIX`` (any case; hidden files and ``exclude`` left out) of ``folder`` inside the input
    ``root`` (below it too where ``recursive``), sorted; each a regular file inside ``root`` (see the module doc:
    linked folders are not descended, a link out of the input or to a FIFO is refused). ``shown`` names a path in
    errors."""
    out = []
    inside(folder, root, shown(folder))
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")) if recursive else []
        for name in sorted(filenames):
            if name.startswith(".") or name in exclude or not name.lower().endswith(suffix):
                continue
            p = Path(dirpath) / name
            out.append(regular_input(p, root, shown(p)))
    return sorted(out)


__all__ = ["MAX_NAME", "input_files", "inside", "plain_name", "regular_input", "relative_name", "renamed"]
