"""Crash-safe outputs: write to a temporary name beside the target, then rename.

A crash (or an exception) leaves the previous state untouched and no half-written output. Existing
outputs are refused unless ``overwrite`` is true.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

from ctem.errors import CtemError


def temp_sibling(final: Path, tag: str | None = None) -> Path:
    """A hidden temporary name beside ``final`` (``.NAME.tmp-PID-RANDOM``; ``tag`` replaces NAME), for outputs
    that are built there and renamed into place; the suffix stays last so that libraries that look at it
    (HDF5, PNG) still can."""
    name = tag if tag is not None else final.stem if final.suffix else final.name
    return final.parent / f".{name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{'' if tag else final.suffix}"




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
    tmp = temp_sibling(final)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    old = None
    if final.exists():
        old = temp_sibling(final)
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
    tmp = temp_sibling(final)
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    os.replace(tmp, final)


@contextlib.contextmanager
def swap_entries(folder: Path, names: Sequence[str], overwrite: bool, tag: str = "build") -> Iterator[Path]:
    """Yield a build folder inside ``folder``; on success its entries ``names`` replace those of ``folder``.

    For a stage whose outputs are several entries of one folder (a trial's ``labels/``, ``confidence/`` and
    report, say). Refuses (before anything is written) when an output exists and ``overwrite`` is false. On
    error the build folder is removed and ``folder`` is left as it was; if a rename fails half way, the old
    outputs are put back.
    """
    for name in names:
        check_overwrite(folder / name, overwrite)
    build = temp_sibling(folder / tag, tag)
    build.mkdir()
    try:
        yield build
        olds: list[tuple[Path, Path]] = []
        done: list[Path] = []
        try:
            for name in names:
                final = folder / name
                if final.exists():
                    old = build / f".old-{name}"
                    os.replace(final, old)
                    olds.append((old, final))
            for name in names:
                os.replace(build / name, folder / name)
                done.append(folder / name)
        except BaseException:
            for path in done:
                _remove(path)
            for old, final in olds:
                os.replace(old, final)
            raise
    finally:
        shutil.rmtree(build, ignore_errors=True)


def write_bytes(final: Path | str, data: bytes) -> None:
    """Write ``data`` to ``final`` atomically (replacing it)."""
    with atomic_file(final) as tmp:
        tmp.write_bytes(data)
