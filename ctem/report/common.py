"""What every page builder shares: the section being built and where its files go."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ctem.errors import CtemError
from ctem.io.schema import read_json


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


def try_read_json(path: Path, schema: str | None, problems: list[str]) -> Any:
    """The JSON file ``path`` (validated against ``schema`` if given), or None with a line in ``problems``
    when it is absent or unreadable: a report shows what there is instead of failing."""
    if not path.is_file():
        return None
    try:
        if schema is None:
            return json.loads(path.read_text())
        return read_json(path, schema)
    except CtemError as e:  # names the file already
        problems.append(str(e).splitlines()[0][:300])
    except (json.JSONDecodeError, OSError) as e:
        problems.append(f"{path}: unreadable ({str(e).splitlines()[0][:300]})")
    return None


def copy_file(src: Path, dst: Path) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    return dst


__all__ = ["Section", "copy_file", "try_read_json"]
