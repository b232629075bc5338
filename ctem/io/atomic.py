"""Crash-safe outputs: write to a temporary name beside the target, then rename.

The promises, as the tests check them:

* a crash (kill -9 included) or an exception leaves the previous state untouched and no half-written output
  under the final name: outputs are built under a hidden temporary name (``.NAME.tmp-PID-RANDOM``) and renamed
  into place at the end;
* an existing output is refused unless ``overwrite`` is true, when the command starts and again at the final
  rename: an output that another process wrote meanwhile is never replaced silently (the rename does not replace,
  ``renameat2(RENAME_NOREPLACE)`` on Linux);
* an operating-system error while writing (no space left, read-only file system, a file where a folder should
  be) becomes one :class:`~ctem.errors.CtemError` line naming the output, and the temporary output is removed;
* temporary outputs left by a killed run (their process no longer alive) are removed by the next run that
  writes the same output, which says so.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import logging
import os
import re
import shutil
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

from ctem.errors import CtemError, os_error_message
from ctem.io.trial_lock import writing

log = logging.getLogger(__name__)


class OutputExists(CtemError):
    """An output exists and overwriting was not asked for. ``path`` is the output; the command line adds how to
    replace it."""

    def __init__(self, path: Path, appeared: bool = False):
        self.path = Path(path)
        self.appeared = appeared
        what = "appeared while this command ran (another process wrote it); it was left as it is" if appeared \
            else "already exists"
        super().__init__(f"{path} {what}; pass --overwrite to replace it")


_TMP = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def clean_stale(final: Path, tag: str | None = None) -> list[Path]:
    """Remove the temporary outputs of ``final`` (``tag``: of a build folder) left by runs whose process is no
    longer alive; say so; return what was removed."""
    name = tag if tag is not None else final.stem if final.suffix else final.name
    removed = []
    try:
        siblings = list(final.parent.glob(f".{glob_escape(name)}.tmp-*"))
    except OSError:
        return []
    for p in siblings:
        m = _TMP.search(p.name)
        if m and not _alive(int(m.group(1))):
            _remove(p)
            removed.append(p)
            log.info(f"removed {p}, left by an interrupted run (process {m.group(1)})")
    return removed


def glob_escape(text: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", text)


def temp_sibling(final: Path, tag: str | None = None) -> Path:
    """A hidden temporary name beside ``final`` (``.NAME.tmp-PID-RANDOM``; ``tag`` replaces NAME), for outputs
    that are built there and renamed into place; the suffix stays last so that libraries that look at it
    (HDF5, PNG) still can."""
    name = tag if tag is not None else final.stem if final.suffix else final.name
    return final.parent / f".{name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{'' if tag else final.suffix}"


def check_overwrite(final: Path, overwrite: bool) -> None:
    """Raise :class:`OutputExists` if ``final`` exists and overwriting was not asked for."""
    if not overwrite and (final.exists() or final.is_symlink()):
        raise OutputExists(final)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        with contextlib.suppress(OSError):
            path.unlink()


_RENAME_NOREPLACE = 1
_AT_FDCWD = -100
_libc = None


def _renameat2(src: Path, dst: Path) -> bool:
    """``renameat2(src, dst, RENAME_NOREPLACE)``; False where the system or file system lacks it."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(None, use_errno=True)
            _libc.renameat2  # noqa: B018 (probe)
        except (OSError, AttributeError):
            _libc = False
    if not _libc:
        return False
    rc = _libc.renameat2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, refusing (:class:`OutputExists`) when ``dst`` exists, atomically where the
    system allows (Linux), else by a check just before the rename."""
    try:
        if _renameat2(src, dst):
            return
    except FileExistsError:
        raise OutputExists(dst, appeared=True) from None
    except OSError as e:
        if e.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise OutputExists(dst, appeared=True) from None
        raise
    if dst.exists() or dst.is_symlink():
        raise OutputExists(dst, appeared=True)
    os.rename(src, dst)


def _commit(tmp: Path, final: Path, overwrite: bool) -> None:
    """Move ``tmp`` onto ``final``: without overwrite, never replacing; with it, replacing in one rename (a
    folder: the old one moved aside first, then removed)."""
    if not overwrite:
        rename_noreplace(tmp, final)
        return
    if final.is_dir() and not final.is_symlink():
        old = temp_sibling(final)
        os.replace(final, old)
        os.replace(tmp, final)
        _remove(old)
    else:
        os.replace(tmp, final)


@contextlib.contextmanager
def _os_errors(final: Path) -> Iterator[None]:
    try:
        yield
    except OSError as e:
        raise CtemError(os_error_message(e, final)) from None


def prepare_parent(final: Path) -> None:
    """Make the folder ``final`` goes in (a clear error where a file stands in the way)."""
    with _os_errors(final):
        for p in (final.parent, *final.parent.parents):
            if p.exists() and not p.is_dir():
                raise CtemError(f"cannot write {final}: {p} is a file, not a folder")
            if p.exists():
                break
        final.parent.mkdir(parents=True, exist_ok=True)


@contextlib.contextmanager
def atomic_dir(final: Path | str, overwrite: bool = False, lock: Path | None = None) -> Iterator[Path]:
    """Yield a fresh temporary directory; on success it becomes ``final`` in one rename.

    On error the temporary directory is removed and ``final`` (if it existed) is left as it was. Without
    ``overwrite`` an existing ``final`` is refused, at the start and at the rename. ``lock``: a trial folder
    whose exclusive lock the rename is made under (:func:`ctem.io.trial_lock.writing`: the trial's readers see
    all old or all new).
    """
    final = Path(final)
    check_overwrite(final, overwrite)
    prepare_parent(final)
    clean_stale(final)
    tmp = temp_sibling(final)
    try:  # made inside the try: a signal just after the mkdir still removes it
        with _os_errors(final):
            tmp.mkdir()
            yield tmp
            with writing(lock) if lock is not None else contextlib.nullcontext():
                _commit(tmp, final, overwrite)
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def atomic_file(final: Path | str, overwrite: bool = True, clean: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success it is renamed onto ``final`` (refused, at the start
    and at the rename, when it exists and ``overwrite`` is false). ``clean``: first remove the temporaries of
    ``final`` that dead runs left (one look at the folder; writers of many files into a fresh build folder, where
    no such temporary can be, pass False)."""
    final = Path(final)
    check_overwrite(final, overwrite)
    prepare_parent(final)
    if clean:
        clean_stale(final)
    tmp = temp_sibling(final)
    try:
        with _os_errors(final):
            yield tmp
            _commit(tmp, final, overwrite)
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def swap_entries(folder: Path, names: Sequence[str], overwrite: bool, tag: str = "build") -> Iterator[Path]:
    """Yield a build folder inside ``folder``; on success its entries ``names`` replace those of ``folder``.

    For a stage whose outputs are several entries of one folder (a trial's ``labels/``, ``confidence/`` and
    report, say). Refuses (before anything is written) when an output exists and ``overwrite`` is false, and
    again at the end if one appeared meanwhile. On error the build folder is removed and ``folder`` is left as
    it was; if a rename fails half way, the old outputs are put back.
    """
    for name in names:
        check_overwrite(folder / name, overwrite)
    clean_stale(folder / tag, tag)
    build = temp_sibling(folder / tag, tag)
    try:  # made inside the try: a signal just after the mkdir still removes it
        with _os_errors(folder / names[0] if names else folder):
            build.mkdir()
            yield build
            with writing(folder):  # the folder's readers see all old or all new entries (ctem.io.trial_lock)
                _swap_in(build, folder, names, overwrite)
    finally:
        shutil.rmtree(build, ignore_errors=True)


def _swap_in(build: Path, folder: Path, names: Sequence[str], overwrite: bool) -> None:
    """Rename the entries ``names`` of ``build`` into ``folder``; on a failure half way, put the old ones back."""
    if not overwrite:
        for name in names:
            check_overwrite_appeared(folder / name)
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
            if overwrite:
                os.replace(build / name, folder / name)
            else:
                rename_noreplace(build / name, folder / name)
            done.append(folder / name)
    except BaseException:
        for path in done:
            _remove(path)
        for old, final in olds:
            os.replace(old, final)
        raise


def check_overwrite_appeared(final: Path) -> None:
    """Raise :class:`OutputExists` (as having appeared meanwhile) if ``final`` exists now."""
    if final.exists() or final.is_symlink():
        raise OutputExists(final, appeared=True)


def write_bytes(final: Path | str, data: bytes, clean: bool = True) -> None:
    """Write ``data`` to ``final`` atomically (replacing it); ``clean`` as for :func:`atomic_file`."""
    with atomic_file(final, clean=clean) as tmp:
        tmp.write_bytes(data)


__all__ = [
    "OutputExists", "atomic_dir", "atomic_file", "check_overwrite", "clean_stale", "os_error_message",
    "prepare_parent", "rename_noreplace", "swap_entries", "temp_sibling", "write_bytes",
]
