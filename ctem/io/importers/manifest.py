"""The import manifest ``trials/<trial>/import.json`` (schema ``import``): the source of every frame."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ctem.io.schema import read_json, write_json

SCHEMA = "import"
NAME = "import.json"


def write_manifest(trial_dir: Path, kind: str, fmt: str, source: Path | str, frames: list[dict[str, Any]],
                   options: dict[str, Any] | None = None, dropped: list[dict[str, str]] | None = None) -> None:
    obj: dict[str, Any] = {"version": 1, "kind": kind, "format": fmt, "source": str(source)}
    if options:
        obj["options"] = options
    if dropped:
        obj["dropped"] = dropped
    obj["frames"] = frames
    write_json(Path(trial_dir) / NAME, obj, SCHEMA)


def read_manifest(trial_dir: Path) -> dict[str, Any] | None:
    """The manifest of a trial, or None when the trial was not imported (e.g. synthetic)."""
    path = Path(trial_dir) / NAME
    return read_json(path, SCHEMA) if path.is_file() else None
