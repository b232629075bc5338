"""Zip files from elsewhere (annotation tasks, CVAT exports): checked whole before anything is unpacked, then
unpacked streaming with a byte limit.

Before a single byte is unpacked, :func:`check_zip` reads the zip's directory and refuses (one line naming the
zip and the member) an archive that:

* is larger than :data:`MAX_ARCHIVE_BYTES`, or has more than :data:`MAX_MEMBERS` members;
* has a member whose name is not a relative path of plain names (:func:`ctem.io.names.relative_name`: no ``..``,
  no absolute path or drive letter, no ``\\``, NUL or control character), or a name twice;
* has a member that is a symbolic link (or another special file), is encrypted, or uses a compression method
  other than stored, deflate, bzip2 or LZMA;
* declares a member larger than :data:`MAX_MEMBER_BYTES`, members larger than :data:`MAX_TOTAL_BYTES` together,
  or a member over :data:`RATIO_FLOOR_BYTES` that would grow more than :data:`MAX_RATIO` times when unpacked.

:func:`unpack_zip` then copies each member in chunks, counting the bytes it actually writes: a member that turns
out larger than it declared, or a total over :data:`MAX_TOTAL_BYTES`, stops the copy at the limit (the partial
output is in a temporary folder its caller removes). A zip bomb is thus refused from its directory in
milliseconds, and a lying directory cannot write more than the limits.
"""

from __future__ import annotations

import stat
import struct
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

from ctem.errors import CtemError
from ctem.io.atomic import os_error_message
from ctem.io.names import relative_name

MAX_ARCHIVE_BYTES = 8 << 30
"""Largest zip accepted (8 GiB on disk)."""
MAX_MEMBERS = 50_000
"""Most members (files and folders) of one zip: a task of 10,000 frames has about 30,000."""
MAX_MEMBER_BYTES = 512 << 20
"""Largest declared (and actual) unpacked size of one member: 512 MiB (an 8K RGB PNG is under 100 MiB)."""
MAX_TOTAL_BYTES = 16 << 30
"""Largest total unpacked size of a zip's members: 16 GiB."""
MAX_RATIO = 200
"""Largest unpacked / packed size of one member over :data:`RATIO_FLOOR_BYTES` (PNGs are compressed already and
do not grow; JSON and text grow 5-20 times; a zip bomb of zeros grows about 1,000 times)."""
RATIO_FLOOR_BYTES = 1 << 20
"""Members smaller than this (1 MiB unpacked) are not held to :data:`MAX_RATIO`: small files of one repeated
byte compress well and are harmless."""
CHUNK = 1 << 20
"""Bytes copied at a time while unpacking."""

_METHODS = {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA}
#: what zipfile and its decompressors raise on a malformed member (NotImplementedError: a compression method
#: zipfile cannot decode), each turned into one line naming the archive
_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError, struct.error,
           NotImplementedError, RuntimeError, KeyError, IndexError, OverflowError, UnicodeError)


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB"


def check_zip(src: Path, z: zipfile.ZipFile) -> list[zipfile.ZipInfo]:
    """The members of the open zip ``z`` (read from ``src``), every one checked against the limits of the module
    doc; raises CtemError naming ``src`` and the member."""
    infos = z.infolist()
    if len(infos) > MAX_MEMBERS:
        raise CtemError(f"{src}: {len(infos)} members, more than the limit of {MAX_MEMBERS} (not unpacked)")
    seen: set[str] = set()
    total = 0
    for info in infos:
        name = info.filename
        where = f"{src}: member {name!r}"
        relative_name(name[:-1] if name.endswith("/") else name, "member name", str(src))
        if name in seen:
            raise CtemError(f"{where}: appears twice in the zip (not unpacked)")
        seen.add(name)
        kind = stat.S_IFMT(info.external_attr >> 16)
        if kind == stat.S_IFLNK:
            raise CtemError(f"{where}: a symbolic link (links in zips are refused; not unpacked)")
        if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise CtemError(f"{where}: a special file (mode {kind:o}), not a file or folder (not unpacked)")
        if info.flag_bits & 0x1:
            raise CtemError(f"{where}: encrypted (not unpacked)")
        if info.compress_type not in _METHODS:
            raise CtemError(f"{where}: compression method {info.compress_type} is not stored, deflate, bzip2 or "
                            "LZMA (not unpacked)")
        size = info.file_size
        if size > MAX_MEMBER_BYTES:
            raise CtemError(f"{where}: declares {_mib(size)} unpacked, more than the limit of "
                            f"{_mib(MAX_MEMBER_BYTES)} per member (a zip bomb?; not unpacked)")
        if size > RATIO_FLOOR_BYTES and size > MAX_RATIO * max(info.compress_size, 1):
            raise CtemError(f"{where}: would grow {size / max(info.compress_size, 1):.0f} times when unpacked "
                            f"({_mib(info.compress_size)} -> {_mib(size)}), more than the limit of {MAX_RATIO} "
                            "(a zip bomb?; not unpacked)")
        total += size
        if total > MAX_TOTAL_BYTES:
            raise CtemError(f"{src}: the members declare more than {_mib(MAX_TOTAL_BYTES)} unpacked together, "
                            "the limit (not unpacked)")
    return infos


def unpack_zip(src: Path, dest: Path) -> None:
    """Unpack the zip ``src`` into the (empty, temporary) folder ``dest``, after :func:`check_zip`, streaming with
    byte limits (see the module doc). Any fault of the file is one CtemError line naming it."""
    try:
        size = src.stat().st_size
    except OSError as e:
        raise CtemError(f"{src}: cannot read ({e.strerror or e})") from None
    if not src.is_file():
        raise CtemError(f"{src}: not a regular file (only regular files are read as inputs)")
    if size > MAX_ARCHIVE_BYTES:
        raise CtemError(f"{src}: {_mib(size)}, more than the limit of {_mib(MAX_ARCHIVE_BYTES)} for a zip")
    member = None
    try:
        with zipfile.ZipFile(src) as z:
            infos = check_zip(src, z)
            total = 0
            for info in infos:
                member = info.filename
                target = dest.joinpath(*member.rstrip("/").split("/"))
                if member.endswith("/"):
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                limit = min(info.file_size, MAX_MEMBER_BYTES)
                written = 0
                with z.open(info) as fin, _create(target) as fout:
                    while True:
                        chunk = fin.read(CHUNK)
                        if not chunk:
                            break
                        written += len(chunk)
                        total += len(chunk)
                        if written > limit:
                            raise CtemError(f"{src}: member {member!r}: unpacks to more than the {info.file_size} "
                                            "bytes it declares (stopped at the limit)")
                        if total > MAX_TOTAL_BYTES:
                            raise CtemError(f"{src}: unpacks to more than {_mib(MAX_TOTAL_BYTES)}, the limit "
                                            "(stopped)")
                        _write(fout, chunk, target)
            member = None
    except CtemError:
        raise
    except _ERRORS as e:
        at = f": member {member!r}" if member is not None else ""
        text = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
        raise CtemError(f"{src}{at}: not a readable zip file ({text})") from None


def _create(target: Path) -> BinaryIO:
    try:
        return open(target, "xb")  # noqa: SIM115 (closed by the caller's with)
    except FileExistsError:
        raise CtemError(f"{target}: two members of the zip unpack to this path") from None
    except OSError as e:
        raise CtemError(os_error_message(e, target)) from None


def _write(fout: BinaryIO, chunk: bytes, target: Path) -> None:
    try:
        fout.write(chunk)
    except OSError as e:
        raise CtemError(os_error_message(e, target)) from None


__all__ = ["CHUNK", "MAX_ARCHIVE_BYTES", "MAX_MEMBERS", "MAX_MEMBER_BYTES", "MAX_RATIO", "MAX_TOTAL_BYTES",
           "RATIO_FLOOR_BYTES", "check_zip", "unpack_zip"]
