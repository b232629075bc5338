"""Console output and progress bars.

Progress bars are off under ``--quiet`` and in CI (``CI`` set in the environment); informational messages and
tables are off under ``--quiet`` (or ``CTEM_QUIET`` set); warnings and errors always show.

Everything is printed literally: the console parses no Rich markup and no emoji codes, so a path, trial id or
value with ``[`` or ``:`` in it shows as it is (in messages, tables and progress descriptions alike). Colour is
given as a style (``info(text, style="bold")``), never inside the text.
"""

from __future__ import annotations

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
    """Silence (or re-enable) progress bars and informational messages."""
    global _quiet
    _quiet = bool(quiet) or _QUIET_DEFAULT


def progress_disabled() -> bool:
    """Progress bars are off when quiet or in CI."""
    return _quiet or bool(os.environ.get("CI"))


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


def error(message: str) -> None:
    """Print an error line (``error: ...``); errors always show."""
    console.print(labelled("error:", "red", message), soft_wrap=True)


def make_progress(*extra_columns) -> Progress:
    """A rich progress bar (disabled when quiet). Use as a context manager."""
    return Progress(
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


def track(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar (silent when quiet)."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with make_progress() as progress:
        task = progress.add_task(description, total=total)
        for item in items:
            yield item
            progress.advance(task)
