"""What every page builder shares: the section being built and where its files go."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ctem.errors import CtemError
from ctem.io.schema import read_json
from ctem.report.safe import input_file

MAX_JSON_BYTES = 256 * 1024**2
"""Largest JSON file of an input that a report reads: 256 MiB."""


@dataclass
class Section:
    """One input of the report (a collection, dataset, benchmark or properties folder) and its pages.

    ``slug`` is its folder in OUT; ``pages`` the pages written (relative to OUT), the first being the
    section's own page; ``summary`` (label, HTML) pairs for the index; ``problems`` lines the index lists
    (missing files, unreadable reports)."""

    kind: str
    source: Path
    slug: str
    title: str
    shown: str
    pages: list[str] = field(default_factory=list)
    summary: list[tuple[str, str]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    frames: int = 0
    frames_shown: int = 0


def try_read_json(path: Path, schema: str | None, problems: list[str], *, root: Path | None = None) -> Any:
    """The JSON file ``path`` (validated against ``schema`` if given), or None with a line in ``problems``
    when it is unreadable: a report shows what there is instead of failing. Absent: None, no line. With
    ``root`` (the input folder) a file that leads out of it is not read; a FIFO or device never is; nor a file
    over :data:`MAX_JSON_BYTES`."""
    if not os.path.lexists(path):
        return None
    if not input_file(path, root if root is not None else path.parent, problems, what="JSON file",
                      limit=MAX_JSON_BYTES, done="read"):
        return None
    try:
        if schema is None:
            return json.loads(path.read_text(encoding="utf-8"))
        return read_json(path, schema)
    except CtemError as e:  # names the file already
        problems.append(str(e).splitlines()[0][:300])
    except (ValueError, OSError, RecursionError) as e:  # JSONDecodeError, UnicodeDecodeError are ValueErrors
        problems.append(f"{path}: unreadable ({(str(e).splitlines() or [type(e).__name__])[0][:300]})")
    return None


__all__ = ["MAX_JSON_BYTES", "Section", "try_read_json"]
