"""Readers beside writers: a trial is read whole-old or whole-new, never a mix.

A stage that replaces a trial's outputs (``labels/``, ``confidence/``, ``partial/``, ``annotations/`` and their
reports) builds them under temporary names and renames them into place at the end (:mod:`ctem.io.atomic`). A
stage that reads those outputs frame after frame would, without more, see the old frames before such a rename and
the new ones after it. So:

* a **reader** holds a shared lock on each trial it reads, for as long as it reads (:func:`reading`);
* a **writer** holds an exclusive lock on the trial while it renames its outputs into place (:func:`writing`,
  taken by :func:`ctem.io.atomic.swap_entries`): it waits for the trial's readers to finish, and a reader that
  starts meanwhile waits for the renames (they take milliseconds).

Neither waits for ever: after :data:`WAIT_S` seconds the command that waits refuses in one line, naming the
trial, and leaves its outputs as they were. A process that reads a trial and then writes it (make-partial reads
the labels and writes the partial masks) turns its shared lock into the exclusive one for the renames and back.
Two writers of one trial do not interleave their renames: one finishes first; the other then finds the outputs
there and is refused without ``--overwrite`` (with it, it replaces them whole).

The lock is ``flock`` on the trial's folder itself (opened read-only): nothing is written into the collection, so
a read-only collection can be read, and the lock goes with the process (a killed process holds none). On a file
system without ``flock`` on folders (some network file systems) no lock is taken and this says so once in the
log: run one writer of a trial at a time there.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from ctem.errors import CtemError

log = logging.getLogger(__name__)

WAIT_S = 60.0  #: how long a reader waits for a writer's renames, or a writer for the readers, before refusing
_POLL_S = 0.02


@dataclass
class _Held:
    fd: int
    shared: int = 0  # nesting depth of reading()
    exclusive: int = 0  # nesting depth of writing()


_held: dict[tuple[int, int], _Held] = {}
_unsupported_said = False


def _flock(fd: int, op: int, trial: Path, what: str, wait_s: float) -> bool:
    """Take ``op`` (LOCK_SH or LOCK_EX) on ``fd``, waiting up to ``wait_s``; False where locks are unsupported."""
    global _unsupported_said
    deadline = time.monotonic() + wait_s
    said = False
    while True:
        try:
            fcntl.flock(fd, op | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            pass
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                pass
            elif e.errno in (errno.ENOLCK, errno.EBADF, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
                if not _unsupported_said:
                    log.warning("%s: this file system does not lock folders (%s); readers and writers of one trial "
                                "are not kept apart", trial, os.strerror(e.errno))
                    _unsupported_said = True
                return False
            else:
                raise
        now = time.monotonic()
        if now >= deadline:
            other = "written" if op == fcntl.LOCK_SH else "read or written"
            raise CtemError(f"{trial}: trial is being {other} by another ctem command; {what} waited {wait_s:g} s "
                            "and gave up (nothing was changed): run it again when the other command has finished")
        if not said:
            log.info("%s: waiting for another ctem command using this trial", trial)
            said = True
        time.sleep(_POLL_S)


def _open(trial: Path) -> tuple[tuple[int, int], _Held] | None:
    try:
        fd = os.open(trial, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None  # no such folder (yet): nothing to keep apart
    st = os.fstat(fd)
    key = (st.st_dev, st.st_ino)
    held = _held.get(key)
    if held is not None:
        os.close(fd)
        return key, held
    held = _Held(fd)
    _held[key] = held
    return key, held


def _release(key: tuple[int, int], held: _Held) -> None:
    if held.shared == 0 and held.exclusive == 0:
        _held.pop(key, None)
        with contextlib.suppress(OSError):
            fcntl.flock(held.fd, fcntl.LOCK_UN)
        os.close(held.fd)


@contextlib.contextmanager
def reading(trial: Path | str, what: str = "this command", wait_s: float | None = None) -> Iterator[None]:
    """Hold a shared lock on the trial folder ``trial`` for the ``with`` block (re-entrant)."""
    opened = _open(Path(trial))
    if opened is None:
        yield
        return
    key, held = opened
    if held.shared == 0 and held.exclusive == 0:
        try:
            _flock(held.fd, fcntl.LOCK_SH, Path(trial), what, WAIT_S if wait_s is None else wait_s)
        except BaseException:
            _release(key, held)
            raise
    held.shared += 1
    try:
        yield
    finally:
        held.shared -= 1
        _release(key, held)


@contextlib.contextmanager
def reading_trials(trials: Iterable[Path | str], what: str = "this command") -> Iterator[None]:
    """:func:`reading` of every folder in ``trials`` (in sorted order) for the ``with`` block."""
    with contextlib.ExitStack() as stack:
        for t in sorted({str(Path(t)) for t in trials}):
            stack.enter_context(reading(t, what))
        yield


@contextlib.contextmanager
def writing(trial: Path | str, what: str = "this command", wait_s: float | None = None) -> Iterator[None]:
    """Hold the exclusive lock on the trial folder ``trial`` for the ``with`` block; a shared lock this process
    holds on it becomes exclusive meanwhile and shared again after."""
    opened = _open(Path(trial))
    if opened is None:
        yield
        return
    key, held = opened
    wait = WAIT_S if wait_s is None else wait_s
    if held.exclusive == 0:
        try:
            _flock(held.fd, fcntl.LOCK_EX, Path(trial), what, wait)
        except BaseException:
            if held.shared:  # flock gives up the shared lock on the way to the exclusive one: take it back
                _flock(held.fd, fcntl.LOCK_SH, Path(trial), what, wait)
            _release(key, held)
            raise
    held.exclusive += 1
    try:
        yield
    finally:
        held.exclusive -= 1
        if held.exclusive == 0 and held.shared:
            _flock(held.fd, fcntl.LOCK_SH, Path(trial), what, wait)
        _release(key, held)


__all__ = ["WAIT_S", "reading", "reading_trials", "writing"]
