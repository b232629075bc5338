"""Recognise what a folder is by its files: a collection, a dataset, a benchmark, a properties or a maps folder.

* **collection**: ``classes.json`` and ``trials/`` (ctem synth, the importers);
* **dataset**: ``splits.json`` and ``stats.json`` (ctem build-splits);
* **benchmark**: ``benchmark.json`` (ctem benchmark-models);
* **properties**: ``properties.json`` (ctem fit-properties), ``routes.json`` (ctem evaluate-routes) or
  ``maps.h5`` (ctem predict-properties), in the folder itself or in its subfolders (``ctem demo`` writes
  ``properties/{fit,maps,routes}``);
* **maps**: ``<trial>/map.json`` in subfolders (ctem map).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ctem.errors import CtemError

KINDS = ("collection", "dataset", "benchmark", "properties", "maps")
PROPERTY_FILES = ("properties.json", "routes.json", "maps.h5")


@dataclass(frozen=True)
class Source:
    """One input of the report: its kind and folder."""

    kind: str
    path: Path


def _property_folders(path: Path) -> list[Path]:
    """The folders (``path`` or its direct subfolders) that hold a properties output."""
    found = [path] if any((path / f).is_file() for f in PROPERTY_FILES) else []
    if not found:
        found = [p for p in sorted(path.iterdir()) if p.is_dir() and not p.name.startswith(".")
                 and any((p / f).is_file() for f in PROPERTY_FILES)]
    return found


def kind_of(path: Path) -> str | None:
    """The kind of folder ``path`` (one of :data:`KINDS`), or None."""
    if not path.is_dir():
        return None
    if (path / "classes.json").is_file() and (path / "trials").is_dir():
        return "collection"
    if (path / "splits.json").is_file() and (path / "stats.json").is_file():
        return "dataset"
    if (path / "benchmark.json").is_file():
        return "benchmark"
    if _property_folders(path):
        return "properties"
    if any((p / "map.json").is_file() for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")):
        return "maps"
    return None


def discover(path: Path | str) -> Source:
    """The :class:`Source` that ``path`` is; raises CtemError (one line) when it is none of the kinds."""
    path = Path(path)
    if not path.exists():
        raise CtemError(f"{path}: no such folder")
    if not path.is_dir():
        raise CtemError(f"{path}: not a folder (a report reads a collection, dataset, benchmark, properties or maps "
                        "folder)")
    kind = kind_of(path)
    if kind is not None:
        return Source(kind, path)
    inside = [f"{p.name} ({k})" for p in sorted(path.iterdir())
              if p.is_dir() and not p.name.startswith(".") and (k := kind_of(p)) is not None]
    hint = f"; it holds {', '.join(inside)}: pass those" if inside else ""
    raise CtemError(f"{path}: not a collection (classes.json + trials/), a dataset (splits.json + stats.json), a "
                    f"benchmark (benchmark.json), a properties folder (properties.json, routes.json) or a maps folder "
                    f"(<trial>/map.json){hint}")


__all__ = ["KINDS", "PROPERTY_FILES", "Source", "discover", "kind_of"]
