"""What the fuzz tests share: a time bound per case, so that a hang fails the case instead of blocking the
suite."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


class CaseTimeout(Exception):
    """A fuzz case ran past its bound."""


@contextlib.contextmanager
def time_bound(seconds: float) -> Iterator[None]:
    """Fail (not hang) when the block runs longer than ``seconds`` (SIGALRM: the main thread, POSIX)."""
    def _raise(signum, frame):
        raise CaseTimeout(f"a case ran past {seconds} s (a hang?)")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
