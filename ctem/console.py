"""Console output and progress bars.

Progress bars are off under ``--quiet``, in CI (``CI`` set in the environment) and when stderr is not a terminal
(a pipe, a log file); on a terminal, a bar still running when an error is printed is erased first, so the error
line stands alone. Informational messages and tables are off under ``--quiet`` (or ``CTEM_QUIET`` set); warnings
and errors always show.

Everything is printed literally: the console parses no Rich markup and no emoji codes, so a path, trial id or
value with ``[`` or ``:`` in it shows as it is (in messages, tables and progress descriptions alike). Colour is
given as a style (``info(text, style="bold")``), never inside the text.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterable, Iterator
from typing import TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

T = TypeVar("T")

console = Console(stderr=True, highlight=False, markup=False, emoji=False)
_QUIET_DEFAULT = bool(os.environ.get("CTEM_QUIET"))
_quiet = _QUIET_DEFAULT


def set_quiet(quiet: bool) -> None:
    """Silence (or re-enable) progress bars and informational messages: the command line's ``-q``. The library
    reports through :mod:`logging` (a logger per module, under ``ctem``); this also routes those loggers to the
    console, at INFO, or WARNING when quiet (:class:`ConsoleHandler`)."""
    global _quiet
    _quiet = bool(quiet) or _QUIET_DEFAULT
    logger = logging.getLogger("ctem")
    if not any(isinstance(h, ConsoleHandler) for h in logger.handlers):
        logger.addHandler(ConsoleHandler())
    logger.setLevel(logging.WARNING if _quiet else logging.INFO)


class ConsoleHandler(logging.Handler):
    """Log records of ctem's library printed as the console prints: a warning as ``warning: ...`` (yellow), an
    error as ``error: ...``, anything else as a plain line; literally (no markup)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            message = record.getMessage()
            if record.levelno >= logging.ERROR:
                error(message)
            elif record.levelno >= logging.WARNING:
                warn(message)
            else:
                console.print(Text(message), soft_wrap=True)
        except Exception:
            self.handleError(record)


def progress_disabled() -> bool:
    """Progress bars are off when quiet, in CI, and when stderr is not a terminal (a pipe or a log file would
    keep every bar's last frame, before an error line too)."""
    return _quiet or bool(os.environ.get("CI")) or not console.is_terminal


def is_quiet() -> bool:
    return _quiet


def info(message: str, style: str | None = None) -> None:
    """Print an informational line unless quiet (literally; ``style`` colours it)."""
    if not _quiet:
        console.print(Text(message, style=style or ""), soft_wrap=True)


def labelled(label: str, style: str, message: str) -> Text:
    """``label`` in ``style``, then ``message``, both literal."""
    return Text.assemble((label, style), " ", message)


def warn(message: str) -> None:
    """Print a warning; warnings show even when quiet."""
    console.print(labelled("warning:", "yellow", message), soft_wrap=True)


def _drop_progress() -> None:
    """Stop every live progress bar without printing its last frame (the error line that follows stands alone,
    on a terminal and on a pipe)."""
    for progress in reversed(list(_active)):
        progress.abandon()


def error(message: str) -> None:
    """Print an error line (``error: ...``); errors always show, and any progress bar still on screen goes first,
    leaving nothing behind."""
    _drop_progress()
    console.print(labelled("error:", "red", message), soft_wrap=True)


class _Progress(Progress):
    """A progress bar that leaves nothing behind when it ends in an error or an interrupt (its ``with`` block
    raising, or :func:`error` printing): neither its last frame nor the blank line that rich adds on a pipe, so
    that the error line stands alone."""

    def start(self) -> None:
        _active.append(self)
        super().start()

    def abandon(self) -> None:
        """Stop without a trace."""
        self.live.transient = True
        with contextlib.suppress(Exception):
            self.live.stop()
        self._forget()

    def stop(self) -> None:
        if self in _active:
            super().stop()
        self._forget()

    def _forget(self) -> None:
        with contextlib.suppress(ValueError):
            _active.remove(self)

    def __exit__(self, exc_type, exc_val, exc_tb) -> None:
        if exc_type is not None:
            self.abandon()
        else:
            self.stop()


_active: list[_Progress] = []


def make_progress(*extra_columns) -> Progress:
    """A rich progress bar (disabled when quiet). Use as a context manager; an error inside leaves no bar
    behind."""
    return _Progress(
        TextColumn("{task.description}", style="bold", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        *extra_columns,
        console=console,
        disable=progress_disabled(),
        transient=False,
    )


def field_column(template: str) -> TextColumn:
    """A progress-bar column showing a task's fields, e.g. ``field_column("loss {task.fields[loss]:.4f}")``."""
    return TextColumn(template, markup=False)


def track(items: Iterable[T], description: str, total: int | None = None, show: bool = True) -> Iterator[T]:
    """Iterate with a progress bar (silent when quiet; none at all with ``show`` false: a task whose caller
    shows one bar for all tasks)."""
    if not show:
        yield from items
        return
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with make_progress() as progress:
        task = progress.add_task(description, total=total)
        for item in items:
            yield item
            progress.advance(task)
