"""Crash-safe outputs: write to a temporary name beside the target, then rename.

A crash (or an exception) leaves the previous state untouched and no half-written output. Existing
outputs are refused unless ``overwrite`` is true.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

from ctem.errors import CtemError


def _temp_sibling(final: Path) -> Path:
    return final.parent / f".{final.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def check_overwrite(final: Path, overwrite: bool) -> None:
    """Raise a clear error if ``final`` exists and overwriting was not asked for."""
    if final.exists() and not overwrite:
        raise CtemError(f"{final} already exists; pass --overwrite to replace it")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextlib.contextmanager
def atomic_dir(final: Path | str, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temporary directory; on success it replaces ``final`` in one rename.

    On error the temporary directory is removed and ``final`` (if it existed) is left as it was.
    """
    final = Path(final)
    check_overwrite(final, overwrite)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_sibling(final)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    old = None
    if final.exists():
        old = _temp_sibling(final)
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        _remove(old)


@contextlib.contextmanager
def atomic_file(final: Path | str, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success it is renamed onto ``final``."""
    final = Path(final)
    check_overwrite(final, overwrite)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{final.suffix}"
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    os.replace(tmp, final)


def write_bytes(final: Path | str, data: bytes) -> None:
    """Write ``data`` to ``final`` atomically (replacing it)."""
    with atomic_file(final) as tmp:
        tmp.write_bytes(data)
