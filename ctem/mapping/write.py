"""The files of a map: ``map.h5`` (grids and their attributes, schema ``map``), ``terrain.ply`` (the labelled
cells as a coloured point cloud) and reading ``map.h5`` back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.hdf5 import h5_writer, write_dataset
from ctem.io.schema import validate

SCHEMA = "map"
FORMAT = "ctem-map"
FORMAT_VERSION = 1
MAP_FILE = "map.h5"
PLY_FILE = "terrain.ply"
GRIDS = ("class", "class_probability", "vote_weight", "entropy", "height_mean", "height_std", "points", "frames")
PROPERTY_GRIDS = ("N_mean", "N_std", "phi_mean", "phi_std")
_DTYPES = {"class": np.uint8, "points": np.uint32, "frames": np.uint32, "route": np.float64,
           "route_frames": np.int64}


def _json_attrs(attrs: h5py.AttributeManager) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.ndarray):
            v = [x.decode() if isinstance(x, bytes) else x for x in v.tolist()] if v.dtype.kind in "OSU" \
                else v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def write_map(path: Path, attrs: dict[str, Any], grids: dict[str, np.ndarray]) -> None:
    """Write ``map.h5``: root attributes ``attrs`` (validated against schema ``map``) and one gzip dataset per
    grid (float grids as float32, counts as uint32, ``class`` uint8, ``route`` float64)."""
    validate(attrs, SCHEMA, str(path))
    with h5_writer(path, track_order=True) as f:
        for k, v in attrs.items():
            f.attrs[k] = v
        for name, arr in grids.items():
            dtype = _DTYPES.get(name, np.float32)
            data = np.ascontiguousarray(np.asarray(arr).astype(dtype))
            write_dataset(f, name, data, compression="gzip", compression_opts=1, shuffle=True)


def read_map_attrs(path: Path | str) -> dict[str, Any]:
    """The validated root attributes of a ``map.h5`` (no grid is read)."""
    path = Path(path)
    if not path.is_file():
        raise CtemError(f"{path}: map not found")
    try:
        with h5py.File(path, "r") as f:
            attrs = _json_attrs(f.attrs)
    except OSError as e:
        raise CtemError(f"{path}: not a readable HDF5 map (corrupt or truncated?): {e}") from None
    validate(attrs, SCHEMA, str(path))
    return attrs


def read_map(path: Path | str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(attributes, grids) of a ``map.h5``, the attributes validated and every grid's shape checked."""
    path = Path(path)
    if not path.is_file():
        raise CtemError(f"{path}: map not found")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise CtemError(f"{path}: not a readable HDF5 map (corrupt or truncated?): {e}") from None
    with f:
        attrs = _json_attrs(f.attrs)
        validate(attrs, SCHEMA, str(path))
        rows, cols = attrs["shape"]
        k = len(attrs["classes"])
        grids = {}
        for name in f:
            ds = f[name]
            if not isinstance(ds, h5py.Dataset):
                continue
            want = {"class_probability": (rows, cols, k), "route": (None, 3), "route_frames": (None,)}.get(
                name, (rows, cols))
            if len(ds.shape) != len(want) or any(w is not None and w != s for w, s in zip(want, ds.shape, strict=True)):
                raise CtemError(f"{path}: /{name}: expected shape {want}, got {ds.shape}")
            grids[name] = ds[()]
    return attrs, grids


def write_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray, comment: str = "") -> None:
    """A binary little-endian PLY of points (n, 3) float32 x y z with (n, 3) uint8 red green blue."""
    xyz = np.asarray(xyz, np.float32)
    rgb = np.asarray(rgb, np.uint8)
    n = len(xyz)
    rec = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                             ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    lines = ["ply", "format binary_little_endian 1.0"]
    if comment:
        lines.append("comment " + " ".join(comment.split()))
    lines += [f"element vertex {n}", "property float x", "property float y", "property float z",
              "property uchar red", "property uchar green", "property uchar blue", "end_header"]
    path.write_bytes(("\n".join(lines) + "\n").encode("ascii") + rec.tobytes())


__all__ = ["FORMAT", "FORMAT_VERSION", "GRIDS", "MAP_FILE", "PLY_FILE", "PROPERTY_GRIDS", "SCHEMA", "read_map",
           "read_map_attrs", "write_map", "write_ply"]
