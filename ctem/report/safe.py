"""What keeps a report safe to open when its inputs came from elsewhere: file names made from data, URLs, and
the files copied from the inputs.

* **Names.** A trial id, a picture's or a sample's name becomes a file name of the report through
  :class:`Namer`: a plain name (letters, digits, ``_ . -``, starting with a letter or digit, at most 80
  characters, no Windows device name) is kept as it is; anything else becomes a slug plus a short SHA-256
  (``x"><img src=x>`` -> ``x-img-src-x-1c9d3e5a7b``); distinct names stay distinct, also on a file system that
  ignores case, and the same inputs give the same names.
* **URLs.** :func:`href` percent-encodes every path part, so a name never turns into a scheme
  (``javascript:``), a query or a parent folder.
* **Copies.** :func:`copy_input` copies a file of an input into the report only when it lies inside that
  input (after following links), is a regular file (no FIFO, device or socket) of at most
  :data:`MAX_COPY_BYTES`, and, for a picture, is a PNG whose declared size is within the limit of
  :data:`ctem.io.inputs.MAX_PIXELS` (read from its header, nothing decoded); otherwise a problem line says why.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path
from urllib.parse import quote

from ctem.errors import CtemError
from ctem.io.inputs import image_size, read_bytes, regular_file

MAX_COPY_BYTES = 64 * 1024**2
"""Largest file of an input copied into a report (pictures, the benchmark's table): 64 MiB."""
MAX_TEXT_BYTES = 1024**2
"""Largest text file of an input shown inline in a page (the benchmark's table): 1 MiB."""
PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg")
"""The only pictures copied from an input (no SVG or HTML: opened on their own, those could run script)."""
MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".jpg": b"\xff\xd8\xff", ".jpeg": b"\xff\xd8\xff"}

_PLAIN = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9_.-]{0,78}[A-Za-z0-9_-])?")
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(10)), *(f"LPT{i}" for i in range(10))}


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:10]


def slug(name: str, limit: int = 40) -> str:
    """``name`` reduced to letters, digits, ``_`` and ``-`` (runs of anything else become one ``-``)."""
    out = re.sub(r"[^A-Za-z0-9_]+", "-", name).strip("-_")[:limit].strip("-_")
    return out or "x"


def is_plain(name: str) -> bool:
    """True for a name kept as it is in a file name of the report."""
    return bool(_PLAIN.fullmatch(name)) and name.split(".")[0].upper() not in _RESERVED


class Namer:
    """Safe, distinct file names (stems) for the names of one folder of the report."""

    def __init__(self, reserved: tuple[str, ...] = ()) -> None:
        """``reserved``: names (stems) taken already; a name equal to one (ignoring case) gets a hash."""
        self._names: dict[str, str] = {}
        self._used: set[str] = {r.casefold() for r in reserved}

    def __call__(self, name: str, suffix: str = "") -> str:
        """The file name for ``name`` (``suffix``, e.g. ``.png``, appended); the same name gives the same result."""
        key = f"{name}\0{suffix}"
        if key in self._names:
            return self._names[key]
        stem = name if is_plain(name) else f"{slug(name)}-{_digest(name)}"
        k = 0
        while {stem.casefold(), (stem + suffix).casefold()} & self._used:
            k += 1
            stem = f"{slug(name)}-{_digest(f'{name}/{k}')}"
        self._used |= {stem.casefold(), (stem + suffix).casefold()}
        self._names[key] = stem + suffix
        return stem + suffix


def href(*parts: str, fragment: str = "") -> str:
    """A relative URL of path ``parts``, each percent-encoded (``/`` inside a part too), plus ``#fragment``."""
    url = "/".join(quote(str(p), safe="") for p in parts)
    return url + (f"#{quote(fragment, safe='=')}" if fragment else "")


def inside(path: Path, root: Path) -> bool:
    """True when ``path``, links followed, lies inside ``root`` (links followed)."""
    try:
        Path(os.path.realpath(path)).relative_to(os.path.realpath(root))
    except ValueError:
        return False
    return True


def input_file(path: Path, root: Path, problems: list[str], *, what: str = "file",
               limit: int = MAX_COPY_BYTES, done: str = "copied") -> bool:
    """True when ``path`` may be read as a file of the input ``root``; else False and a line in ``problems``
    (``<path>: <what> not <done>: why``)."""
    if not inside(path, root):
        kind = "a link that leads" if os.path.islink(path) else "a path that lies"
        problems.append(f"{path}: {what} not {done}: {kind} outside the input {root}")
        return False
    try:
        regular_file(path, what)
        size = os.stat(path).st_size
    except (CtemError, OSError) as e:
        problems.append(f"{str(e).splitlines()[0][:300]}: not {done}")
        return False
    if size > limit:
        problems.append(f"{path}: {what} not {done}: {size:,} bytes, more than the limit of {limit:,}")
        return False
    return True


def read_input(path: Path, root: Path, problems: list[str], *, what: str = "file",
               limit: int = MAX_COPY_BYTES) -> bytes | None:
    """The bytes of the input file ``path`` (:func:`input_file`), a PNG's header checked; None and a problem
    line when it may not be used."""
    if not input_file(path, root, problems, what=what, limit=limit):
        return None
    try:
        data = read_bytes(path, what)
        if len(data) > limit:  # it grew since it was checked
            raise CtemError(f"{path}: {what} is more than {limit:,} bytes")
        suffix = path.suffix.lower()
        if suffix in MAGIC:  # a picture: its kind by its first bytes, its declared size by its header
            if not data.startswith(MAGIC[suffix]):
                raise CtemError(f"{path}: {what} is not a {suffix[1:].upper()} file (its first bytes)")
            image_size(path, what)
    except CtemError as e:
        problems.append(f"{str(e).splitlines()[0][:300]}: not copied")
        return None
    return data


def copy_input(path: Path, root: Path, dst: Path, problems: list[str], *, what: str = "picture") -> bool:
    """Copy the input file ``path`` (of the input folder ``root``) to ``dst`` after :func:`read_input`'s
    checks; False (and a problem line) when it was not copied."""
    data = read_input(path, root, problems, what=what)
    if data is None:
        return False
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(data)
    return True


__all__ = ["MAX_COPY_BYTES", "MAX_TEXT_BYTES", "PICTURE_SUFFIXES", "Namer", "copy_input", "href", "input_file",
           "inside", "is_plain", "read_input", "slug"]
