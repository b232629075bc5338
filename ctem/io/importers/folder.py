"""A generic RGB-D folder with a mocap CSV and a calibration file.

::

    SRC/calibration.json   K, depth scale, T_body_camera, clock offset (schema calibration; or the calibration option)
    SRC/mocap.csv          body poses: an OptiTrack Motive export or stamp,tx,ty,tz,qx,qy,qz,qw (or the mocap option)
    SRC/color/*            colour images (png, jpg, ...)
    SRC/depth/*.png        16-bit depth images in 1/depth_scale metres, 0 = invalid
    SRC/frames.csv         optional: stamp,color,depth rows (paths relative to SRC) instead of stamps in names

Without ``frames.csv`` the stamp of an image is the last number in its file name (``stamp_unit``: s, ms,
us or ns), and colour and depth are associated one-to-one by nearest stamp within ``max_dt``; a colour
image without a depth partner is an error naming it, unless ``skip_unmatched``.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.importers import register_reader
from ctem.io.importers.calibration import read_calibration
from ctem.io.importers.mocap_csv import read_pose_csv
from ctem.io.importers.rgbd import RgbdSource, check_increasing, load_pair
from ctem.io.importers.stamps import pair_colour_depth, stamp_from_name

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def _images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise CtemError(f"{folder}: no such folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))
    if not files:
        raise CtemError(f"{folder}: no images")
    return files


def read_frames_csv(path: Path, src: Path) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Rows ``stamp,color,depth`` (a header line naming them first) -> stamps (n,), (colour, depth) names."""
    with path.open(newline="", encoding="utf-8-sig") as f:
        rows = [(n, [c.strip() for c in r]) for n, r in enumerate(csv.reader(f), 1)]
    rows = [(n, r) for n, r in rows if r and any(r) and not r[0].startswith("#")]
    if not rows:
        raise CtemError(f"{path}: no frames")
    n0, head = rows[0]
    if [h.lower() for h in head[:3]] != ["stamp", "color", "depth"]:
        raise CtemError(f"{path}, line {n0}: header must be stamp,color,depth")
    stamps, names = [], []
    for n, r in rows[1:]:
        if len(r) < 3:
            raise CtemError(f"{path}, line {n}: expected 3 fields stamp,color,depth, got {len(r)}")
        try:
            stamps.append(float(r[0]))
        except ValueError:
            raise CtemError(f"{path}, line {n}: stamp {r[0]!r} is not a number") from None
        for name in r[1:3]:
            if not (src / name).is_file():
                raise CtemError(f"{path}, line {n}: {src / name}: file not found")
        names.append((r[1], r[2]))
    if not stamps:
        raise CtemError(f"{path}: no frames")
    return np.asarray(stamps), names


@register_reader('folder')
def read_folder(
    src: Path | str,
    calibration: Path | str | None = None,
    mocap: Path | str | None = None,
    color_dir: str = "color",
    depth_dir: str = "depth",
    frames_csv: Path | str | None = None,
    stamp_unit: str = "s",
    max_dt: float = 0.02,
    skip_unmatched: bool = False,
    rigid_body: str | None = None,
) -> RgbdSource:
    """Describe a generic RGB-D folder as an :class:`RgbdSource`."""
    src = Path(src)
    if not src.is_dir():
        raise CtemError(f"{src}: no such folder")
    calib_path = Path(calibration) if calibration is not None else src / "calibration.json"
    if not calib_path.is_file():
        raise CtemError(f"{calib_path}: calibration file not found (give one with calibration; schema calibration)")
    calib = read_calibration(calib_path)
    mocap_path = Path(mocap) if mocap is not None else src / "mocap.csv"
    pose_stamps, poses = read_pose_csv(mocap_path, rigid_body)
    dropped = []
    frames_path = Path(frames_csv) if frames_csv is not None else src / "frames.csv"
    if frames_csv is not None or frames_path.is_file():
        if not frames_path.is_file():
            raise CtemError(f"{frames_path}: file not found")
        stamps, names = read_frames_csv(frames_path, src)
        check_increasing(stamps, [c for c, _ in names], str(frames_path))
    else:
        colors = _images(src / color_dir)
        depths = _images(src / depth_dir)
        c_st = np.array([stamp_from_name(p.stem, stamp_unit, str(p)) for p in colors])
        d_st = np.array([stamp_from_name(p.stem, stamp_unit, str(p)) for p in depths])
        keep, _, names, dropped = pair_colour_depth(
            c_st, d_st, max_dt, skip_unmatched, lambda i: f"{color_dir}/{colors[i].name}",
            lambda j: f"{depth_dir}/{depths[j].name}",
            lambda i, n: (f"{colors[i]}: colour image (stamp {c_st[i]:.6f}) has no depth image within {max_dt} s "
                          f"in {src / depth_dir} ({n} such images)"))
        stamps = c_st[keep]
        check_increasing(stamps, [c for c, _ in names], str(src / color_dir))

    def read(indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for i in indices:
            c, d = names[i]
            color, depth = load_pair(src / c, src / d)
            yield i, color, depth

    options = {"stamp_unit": stamp_unit, "max_dt": max_dt, "skip_unmatched": skip_unmatched,
               "calibration": str(calib_path), "mocap": str(mocap_path)}
    if rigid_body:
        options["rigid_body"] = rigid_body
    return RgbdSource("folder", src, calib, stamps, names, read, pose_stamps, poses, options, dropped)
