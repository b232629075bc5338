"""Ctrl-C and ``kill``: SIGINT and SIGTERM end a command as an error does, in one line.

On SIGINT (Ctrl-C) or SIGTERM the handler

1. kills this process's worker processes (local pools, torch's data loaders: every live ``multiprocessing``
   child), so that none goes on writing into a temporary output after the command has given up (their outputs
   are temporaries that the command removes; a kill needs no cooperation from a worker that is still starting);
2. ignores further SIGINT and SIGTERM while the command cleans up (a second Ctrl-C does not cut the removal of
   the temporary outputs short; ``kill -9`` still ends the process at once, leaving temporaries that the next run
   removes, see :mod:`ctem.io.atomic`);
3. raises :class:`Interrupted` in the main thread, which unwinds every ``with`` block: each output under a
   temporary name is removed, every lock released.

The command line turns :class:`Interrupted` into ``error: interrupted`` and exit code 130 (SIGINT) or 143
(SIGTERM), 128 + the signal's number as shells report it. :class:`Interrupted` is a :class:`BaseException`, not an
:class:`Exception`, so that no ``except Exception`` in the library (or a library it calls) swallows it; and not a
:class:`KeyboardInterrupt`, so that the command-line framework (click) does not turn it into its own exit.

Worker processes ignore SIGINT (:func:`ignore_in_worker`, their pool's initializer): a Ctrl-C reaches the whole
process group, and the main process alone decides what becomes of it.

This module imports only small parts of the standard library, so that the entry point installs the handlers a
few milliseconds after Python has started, before it imports anything heavy (start-up takes seconds: torch,
Open3D). A signal during Python's own start-up, before any of ctem runs, still ends the way Python ends it.
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import sys
import threading
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """The command was interrupted by ``signum``; ``code`` is its exit status (128 + signum)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.code = 128 + self.signum
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")


def _stop_children() -> None:
    multiprocessing = sys.modules.get("multiprocessing")  # not imported here: start-up stays short before install()
    if multiprocessing is None:
        return  # no worker was ever started
    for child in multiprocessing.active_children():  # SIGKILL: a worker still starting has the signals held back
        with contextlib.suppress(Exception):
            child.kill()
    for child in multiprocessing.active_children():
        with contextlib.suppress(Exception):
            child.join(timeout=5)


_deferring = 0  # depth of deferred() blocks
_pending: int | None = None  # a signal that arrived during one


def _interrupt(signum: int) -> None:
    for s in SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    _stop_children()
    raise Interrupted(signum)


def _handler(signum, frame) -> None:
    global _pending
    if _deferring:
        _pending = _pending or signum
        return
    _interrupt(signum)


def _raise_again(signum, frame) -> None:
    signal.signal(signum, signal.SIG_IGN)
    raise Interrupted(signum)


def _unraisable(args) -> None:
    """``sys.unraisablehook``: a signal that came while Python ran a weakref callback or a finaliser raised there,
    where Python only prints the exception and goes on (and the signals are ignored by then): deliver it again to
    the main thread, at its next instruction, instead of printing a traceback and finishing the command."""
    if isinstance(args.exc_value, Interrupted):
        signal.signal(args.exc_value.signum, _raise_again)
        # from another thread: the main thread takes it at its next instruction, after this hook has returned
        later = threading.Timer(0.05, _thread.interrupt_main, (args.exc_value.signum,))
        later.daemon = True
        later.start()
        return
    _previous_unraisable(args)


_previous_unraisable = sys.unraisablehook


def install() -> dict[int, object] | None:
    """Install the handlers (in the main thread only; elsewhere nothing happens and None is returned). Returns
    the previous handlers, for :func:`restore`."""
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    sys.unraisablehook = _unraisable
    for s in SIGNALS:
        if previous[s] is not signal.SIG_IGN:  # an inherited "ignore" (nohup, a script's background job) stays
            signal.signal(s, _handler)
    return previous


def restore(previous: dict[int, object] | None) -> None:
    """Put back the handlers :func:`install` replaced."""
    if previous is None or threading.current_thread() is not threading.main_thread():
        return
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """The handlers installed for the ``with`` block, the previous ones put back after it."""
    previous = install()
    try:
        yield
    finally:
        restore(previous)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the ``with`` block and acted on after it: around starting worker
    processes, so that the handler never runs while a worker is half started (not yet among the children it
    stops: such a worker would outlive the command and print a traceback when its parent's pipe closes).

    Held back twice: the handler only notes a signal while a block is open (another thread of the process may
    take the signal from the system: a thread's mask alone cannot hold it back), and the signals are blocked in
    this thread while workers start, so that the workers start with them blocked and a Ctrl-C meant for the
    whole process group reaches no worker half started (:func:`ignore_in_worker` then ignores SIGINT and
    unblocks)."""
    global _deferring, _pending
    main = threading.current_thread() is threading.main_thread()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS) if main and hasattr(signal, "pthread_sigmask") else None
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        if not _deferring and _pending is not None:
            signum, _pending = _pending, None
            _interrupt(signum)


def ignore_in_worker() -> None:
    """A worker process's initializer: SIGINT ignored (the main process handles Ctrl-C and stops its workers);
    SIGTERM at its default, so that terminating a worker ends it; both no longer held back (a worker started
    within :func:`deferred` inherits the parent's mask)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)


__all__ = ["Interrupted", "deferred", "handled", "ignore_in_worker", "install", "restore"]
