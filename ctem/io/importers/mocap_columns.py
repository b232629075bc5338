"""Pose CSVs with columns of their own, read through a column mapping (schema ``mocap_columns``).

A motion-capture tool's export names its columns its own way; a small JSON file says which column is which::

    {"version": 1, "stamp": "timestamp",
     "tx": "camera_Position_X", "ty": "camera_Position_Y", "tz": "camera_Position_Z",
     "qx": "camera_Rotation_X", "qy": "camera_Rotation_Y", "qz": "camera_Rotation_Z", "qw": "camera_Rotation_W",
     "frame": "Frame", "length_unit": "m", "stamp_unit": "s"}

The CSV's first non-empty line is its header; the mapping names header cells exactly (a column the header lacks is
an error naming the mapping's field, the column and the CSV). ``frame`` (optional) names a column of frame
indices: the folder reader then takes each image's number (the last number in its file name) as its frame index
and its stamp from that row (poses one per frame, as DTTD's ``synchronized_camera_poses.csv``). ``length_unit``
(m, cm, mm; default m) scales positions to metres, ``stamp_unit`` (s, ms, us, ns; default s) stamps to seconds.
Rows with an empty pose cell (the body not tracked) are skipped; stamps must increase row after row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.csvfile import read_csv_rows
from ctem.io.importers.rgbd import normalise_quaternions
from ctem.io.importers.stamps import UNITS
from ctem.io.schema import read_json

SCHEMA = "mocap_columns"
POSE_FIELDS = ("stamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
LENGTH = {"m": 1.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class ColumnMapping:
    """Which CSV column holds each of :data:`POSE_FIELDS` (and the optional frame index), and the units."""

    columns: dict[str, str]
    frame: str | None = None
    length_unit: str = "m"
    stamp_unit: str = "s"
    where: str = "mapping"


def read_mapping(path: Path | str) -> ColumnMapping:
    """Read a column-mapping file (schema ``mocap_columns``)."""
    obj = read_json(path, SCHEMA)
    return ColumnMapping({k: obj[k] for k in POSE_FIELDS}, obj.get("frame"), obj.get("length_unit", "m"),
                         obj.get("stamp_unit", "s"), str(path))


@dataclass
class MappedPoses:
    """Poses read through a mapping: ``stamps`` (M,) s, ``poses`` (M, 7) tx ty tz qx qy qz qw (metres, unit
    quaternions), ``frames`` (M,) int frame indices (None without a frame column), ``lines`` (M,) CSV lines."""

    stamps: np.ndarray
    poses: np.ndarray
    frames: np.ndarray | None
    lines: list[int]


def read_mapped_csv(path: Path | str, mapping: ColumnMapping) -> MappedPoses:
    """Read the pose CSV ``path`` through ``mapping``; every failure is one CtemError naming the file and line."""
    path = Path(path)
    rows = [(n, r) for n, r in enumerate(read_csv_rows(path, "mocap CSV"), 1) if r and any(r)]
    if not rows:
        raise CtemError(f"{path}: no poses")
    n0, head = rows[0]
    wanted = dict(mapping.columns)
    if mapping.frame is not None:
        wanted["frame"] = mapping.frame
    idx = {}
    for field, name in wanted.items():
        if name not in head:
            shown = ", ".join(repr(h) for h in head[:16]) + (", ..." if len(head) > 16 else "")
            raise CtemError(f"{path}, line {n0}: no column {name!r} (field {field} of the mapping {mapping.where}); "
                            f"the header has {shown}")
        if head.count(name) > 1:
            raise CtemError(f"{path}, line {n0}: column {name!r} (field {field} of {mapping.where}) appears twice")
        idx[field] = head.index(name)
    scale, unit = LENGTH[mapping.length_unit], UNITS[mapping.stamp_unit]
    pose_cols = [idx[f] for f in POSE_FIELDS]
    out, frames, lines = [], [], []
    for n, r in rows[1:]:
        cells = [r[k] if k < len(r) else "" for k in pose_cols]
        if any(c == "" for c in cells[1:]):
            continue  # body not tracked in this row
        vals = []
        for field, c in zip(POSE_FIELDS, cells, strict=True):
            try:
                v = float(c)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise CtemError(f"{path}, line {n}: column {mapping.columns[field]!r} (field {field}): "
                                f"{c[:40]!r} is not a finite number")
            vals.append(v)
        if mapping.frame is not None:
            c = r[idx["frame"]] if idx["frame"] < len(r) else ""
            try:
                frames.append(int(c))
            except ValueError:
                raise CtemError(f"{path}, line {n}: column {mapping.frame!r} (field frame): {c[:40]!r} is not a "
                                "whole frame index") from None
        out.append([vals[0] * unit, *(v * scale for v in vals[1:4]), *vals[4:]])
        lines.append(n)
    if not out:
        raise CtemError(f"{path}: no poses (every row lacks a pose cell)")
    a = np.asarray(out, np.float64)
    stamps = a[:, 0]
    d = np.diff(stamps)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        what = "repeats" if d[i - 1] == 0 else "is before"
        raise CtemError(f"{path}, line {lines[i]}: stamp {stamps[i]:.6f} {what} the previous row's {stamps[i - 1]:.6f} "
                        f"(line {lines[i - 1]}); stamps must increase")
    f = None
    if mapping.frame is not None:
        f = np.asarray(frames, np.int64)
        _, first, counts = np.unique(f, return_index=True, return_counts=True)
        if np.any(counts > 1):
            k = int(np.sort(first[counts > 1])[0])
            j = int(np.flatnonzero(f == f[k])[1])
            raise CtemError(f"{path}, line {lines[j]}: frame {f[k]} (column {mapping.frame!r}) repeats line "
                            f"{lines[k]}")
    poses = normalise_quaternions(a[:, 1:], lambda i: f"{path}, line {lines[i]}")
    return MappedPoses(stamps, poses, f, lines)


__all__ = ["POSE_FIELDS", "SCHEMA", "ColumnMapping", "MappedPoses", "read_mapped_csv", "read_mapping"]
