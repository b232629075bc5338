"""Pose CSV files: OptiTrack Motive exports and plain ``stamp,tx,ty,tz,qx,qy,qz,qw`` tables.

Motive export (format 1.2x, rigid bodies, quaternion rotation)::

    Format Version,1.23,Take Name,...,Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global
    <blank>
    ,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,...
    ,Name,rover,rover,rover,rover,rover,rover,rover,...
    ,ID,1,1,1,1,1,1,1,...
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error,...
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,...
    0,0.000000,0.0012,...

Columns are found by their Type / Name / component / axis labels (rotation X, Y, Z, W comes before the
position in Motive's order, but the labels decide), so exports with more bodies or markers work;
``rigid_body`` picks one body by name when there are several. Positions are converted to metres from the
header's ``Length Units`` (Meters, Centimeters, Millimeters). Rows where the body was not tracked (empty
cells) are skipped. Stamps are the export's ``Time (Seconds)``.

Plain CSV: a header naming the eight columns (any order), or no header and that order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.csvfile import is_number, read_csv_rows
from ctem.io.importers.rgbd import normalise_quaternions

PLAIN_COLUMNS = ("stamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
LENGTH_UNITS = {"meters": 1.0, "metres": 1.0, "centimeters": 0.01, "millimeters": 0.001}


def _rows(path: Path) -> list[list[str]]:
    return read_csv_rows(path, "mocap CSV")  # a regular file only, UTF-8, one-line errors


def is_motive(path: Path) -> bool:
    rows = _rows(path)
    return bool(rows) and bool(rows[0]) and rows[0][0] == "Format Version"


def read_pose_csv(path: Path | str, rigid_body: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (M,) seconds and poses (M, 7) tx ty tz qx qy qz qw (metres, unit quaternions), body-to-world."""
    path = Path(path)
    return read_motive(path, rigid_body) if is_motive(path) else read_plain(path)


def read_plain(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = _rows(path)
    data = [(n, r) for n, r in enumerate(rows, 1) if r and any(r) and not r[0].startswith("#")]
    if not data:
        raise CtemError(f"{path}: no poses")
    n0, first = data[0]
    order = list(range(8))
    if not is_number(first[0]):
        names = [c.lower() for c in first]
        missing = [c for c in PLAIN_COLUMNS if c not in names]
        if missing:
            raise CtemError(f"{path}, line {n0}: header lacks column(s) {', '.join(missing)} "
                            f"(expected {','.join(PLAIN_COLUMNS)})")
        order = [names.index(c) for c in PLAIN_COLUMNS]
        data = data[1:]
    width = max(order) + 1
    out, lines = [], []
    for n, r in data:
        if len(r) < width:
            raise CtemError(f"{path}, line {n}: expected {width} fields, got {len(r)}")
        try:
            out.append([float(r[k]) for k in order])
        except ValueError:
            bad = next(k for k in order if not is_number(r[k]))
            raise CtemError(f"{path}, line {n}: field {bad + 1} ({r[bad][:40]!r}) is not a number") from None
        lines.append(n)
    if not out:
        raise CtemError(f"{path}: no poses")
    a = np.asarray(out)
    with np.errstate(over="ignore", invalid="ignore"):  # 1e308 in a cell: the norm's error says so, no warning
        poses = normalise_quaternions(a[:, 1:], lambda i: f"{path}, line {lines[i]}")
    return _sorted(path, a[:, 0], poses, lines)


def _sorted(path: Path, stamps: np.ndarray, poses: np.ndarray, lines: list[int]):
    bad = ~np.isfinite(stamps)  # float() reads "nan", "inf" and "1e400" (inf)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise CtemError(f"{path}, line {lines[i]}: stamp {stamps[i]} is not a finite number")
    d = np.diff(stamps)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(f"{path}, line {lines[i]}: stamp {stamps[i]} is not after the previous row's "
                        f"{stamps[i - 1]}; stamps must increase")
    return stamps, poses


def read_motive(path: Path, rigid_body: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    rows = _rows(path)
    head = rows[0]
    meta = {head[k]: head[k + 1] for k in range(0, len(head) - 1, 2)}
    rot_type = meta.get("Rotation Type", "Quaternion")
    if rot_type.lower() != "quaternion":
        raise CtemError(f"{path}, line 1: Rotation Type is {rot_type[:40]!r}; export with quaternions")
    units = meta.get("Length Units", "Meters")
    if units.lower() not in LENGTH_UNITS:
        raise CtemError(f"{path}, line 1: unknown Length Units {units[:40]!r} (known: Meters, Centimeters, "
                        "Millimeters)")
    scale = LENGTH_UNITS[units.lower()]
    try:
        axis_row = next(k for k, r in enumerate(rows) if len(r) >= 2 and r[0] == "Frame" and r[1].startswith("Time"))
    except StopIteration:
        raise CtemError(f"{path}: no 'Frame,Time (Seconds),...' header row (not a Motive CSV export?)") from None
    labelled = {}
    for r in rows[1:axis_row]:
        label = next((c for c in r[:2] if c), "")
        labelled[label] = r
    if "Type" not in labelled or "Name" not in labelled or "" not in labelled:
        raise CtemError(f"{path}: Motive header rows Type / Name / component (above line {axis_row + 1}) not found")
    types, names, comps, axes = labelled["Type"], labelled["Name"], labelled[""], rows[axis_row]

    def cell(r: list[str], k: int) -> str:
        return r[k] if k < len(r) else ""

    cols: dict[str, dict[str, int]] = {}
    for k in range(2, len(axes)):
        if cell(types, k) != "Rigid Body":
            continue
        comp, ax = cell(comps, k), cell(axes, k)
        if comp in ("Rotation", "Position") and ax in ("X", "Y", "Z", "W"):
            cols.setdefault(cell(names, k), {})[f"{comp[0]}{ax}"] = k
    bodies = sorted(cols)
    if not bodies:
        raise CtemError(f"{path}: no rigid body with Rotation and Position columns (export rigid bodies)")
    if rigid_body is None:
        if len(bodies) > 1:
            raise CtemError(f"{path}: several rigid bodies ({', '.join(bodies)}); choose one with rigid_body")
        rigid_body = bodies[0]
    if rigid_body not in cols:
        raise CtemError(f"{path}: no rigid body named {rigid_body!r} (has {', '.join(bodies)})")
    c = cols[rigid_body]
    need = ["PX", "PY", "PZ", "RX", "RY", "RZ", "RW"]
    missing = [k for k in need if k not in c]
    if missing:
        raise CtemError(f"{path}: rigid body {rigid_body!r} lacks columns {missing} "
                        "(export quaternion rotation and position)")
    idx = [c[k] for k in need]
    stamps, out, lines = [], [], []
    for n, r in enumerate(rows[axis_row + 1:], axis_row + 2):
        if not r or not any(r):
            continue
        vals = [cell(r, k) for k in idx]
        if any(v == "" for v in vals):
            continue  # body not tracked in this frame
        try:
            t = float(r[1])
            v = [float(x) for x in vals]
        except (ValueError, IndexError):
            bad = next((k for k in [1, *idx] if not is_number(cell(r, k))), 1)
            raise CtemError(f"{path}, line {n}: column {bad + 1} ({cell(r, bad)[:40]!r}) is not a number") from None
        stamps.append(t)
        out.append([v[0] * scale, v[1] * scale, v[2] * scale, v[3], v[4], v[5], v[6]])
        lines.append(n)
    if not out:
        raise CtemError(f"{path}: rigid body {rigid_body!r} is never tracked")
    with np.errstate(over="ignore", invalid="ignore"):
        poses = normalise_quaternions(np.asarray(out), lambda i: f"{path}, line {lines[i]}")
    return _sorted(path, np.asarray(stamps), poses, lines)
