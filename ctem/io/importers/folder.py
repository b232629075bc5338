"""A generic RGB-D folder with a mocap CSV and a calibration file.

::

    SRC/calibration.json   K, depth scale, T_body_camera, clock offset (schema calibration; or the calibration option)
    SRC/mocap.csv          body poses: an OptiTrack Motive export or stamp,tx,ty,tz,qx,qy,qz,qw (or the mocap option)
    SRC/color/*            colour images (png, jpg, ...)
    SRC/depth/*.png        16-bit depth images in 1/depth_scale metres, 0 = invalid
    SRC/frames.csv         optional: stamp,color,depth rows (paths relative to SRC) instead of stamps in names

Without ``frames.csv`` the stamp of an image is the last number in its file name (``stamp_unit``: s, ms,
us or ns), and colour and depth are associated one-to-one by nearest stamp within ``max_dt``; a colour
image without a depth partner is an error naming it, unless ``skip_unmatched``. ``color_glob`` /
``depth_glob`` pick the files of each folder (``*_color.jpg``: colour and depth may share one folder).

``mocap_columns``: a column mapping of the pose CSV (:mod:`ctem.io.importers.mocap_columns`). When it names a
``frame`` column, the last number in an image's name is its frame index, colour and depth pair by equal index,
and a frame's stamp is its CSV row's stamp; an image whose index has no row is an error (the frame column does
not match the images). See docs/recording-and-import.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.csvfile import read_csv_rows
from ctem.io.importers import register_reader
from ctem.io.importers.calibration import read_calibration
from ctem.io.importers.mocap_columns import MappedPoses, read_mapped_csv, read_mapping
from ctem.io.importers.mocap_csv import read_pose_csv
from ctem.io.importers.rgbd import RgbdSource, check_increasing, load_pair
from ctem.io.importers.stamps import frame_from_name, pair_colour_depth, stamp_from_name
from ctem.io.inputs import regular_file

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def _images(folder: Path, pattern: str | None = None) -> list[Path]:
    if not folder.is_dir():
        raise CtemError(f"{folder}: no such folder")
    found = folder.iterdir() if pattern is None else folder.glob(pattern)
    files = sorted(p for p in found if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
                   and p.parent == folder and p.is_file())
    if not files:
        raise CtemError(f"{folder}: no images" + (f" named {pattern}" if pattern else ""))
    return files


def frames_by_index(colors: list[Path], depths: list[Path], mapped: MappedPoses, csv_path: Path, frame_col: str,
                    color_dir: str, depth_dir: str, skip_unmatched: bool
                    ) -> tuple[np.ndarray, list[tuple[str, str]], list[dict[str, str]]]:
    """Pair images by the frame index in their names and stamp them from the pose CSV's frame column: stamps (n,),
    (colour, depth) names, dropped colour frames (no depth image, with ``skip_unmatched``)."""
    by_depth = {}
    for p in depths:
        by_depth.setdefault(frame_from_name(p.stem, str(p)), p)
    row = {int(f): k for k, f in enumerate(mapped.frames)}
    stamps, names, dropped = [], [], []
    for p in colors:
        f = frame_from_name(p.stem, str(p))
        if f not in row:
            lo, hi = int(mapped.frames.min()), int(mapped.frames.max())
            raise CtemError(f"{p}: frame {f} has no row in {csv_path} (column {frame_col!r} holds frames {lo}..{hi}); "
                            "the frame index column does not match the images")
        if f not in by_depth:
            if not skip_unmatched:
                raise CtemError(f"{p}: colour frame {f} has no depth image of the same frame index in "
                                f"{depths[0].parent}; set skip_unmatched to leave such frames out")
            dropped.append({"name": f"{color_dir}/{p.name}", "reason": f"no depth image of frame {f}"})
            continue
        stamps.append(float(mapped.stamps[row[f]]))
        names.append((f"{color_dir}/{p.name}", f"{depth_dir}/{by_depth[f].name}"))
    if not names:
        raise CtemError(f"{colors[0].parent}: no colour image has a depth image of the same frame index")
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps)[order], [names[k] for k in order], dropped


def read_frames_csv(path: Path, src: Path) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Rows ``stamp,color,depth`` (a header line naming them first) -> stamps (n,), (colour, depth) names."""
    rows = list(enumerate(read_csv_rows(path, "frames CSV"), 1))  # a regular file only, UTF-8, one-line errors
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
            raise CtemError(f"{path}, line {n}: stamp {r[0][:40]!r} is not a number") from None
        if not math.isfinite(stamps[-1]):  # float() reads "nan", "inf" and "1e400" (inf)
            raise CtemError(f"{path}, line {n}: stamp {r[0][:40]!r} is not a finite number")
        for name in r[1:3]:
            try:
                regular_file(src / name, "image")  # not a pipe; a name too long or with NUL is refused too
            except CtemError as e:
                raise CtemError(f"{path}, line {n}: {e}") from None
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
    mocap_columns: Path | str | None = None,
    color_glob: str | None = None,
    depth_glob: str | None = None,
) -> RgbdSource:
    """Describe a generic RGB-D folder as an :class:`RgbdSource`."""
    src = Path(src)
    if not src.is_dir():
        raise CtemError(f"{src}: no such folder")
    calib_path = Path(calibration) if calibration is not None else src / "calibration.json"
    if not calib_path.exists():  # a pipe or folder is refused by name when read
        raise CtemError(f"{calib_path}: calibration file not found (give one with calibration; schema calibration)")
    calib = read_calibration(calib_path)
    mocap_path = Path(mocap) if mocap is not None else src / "mocap.csv"
    mapping = mapped = None
    if mocap_columns is not None:
        if rigid_body is not None:
            raise CtemError(f"{mocap_columns}: rigid_body picks a body of a Motive export; a column mapping names "
                            "its columns itself (give one of them)")
        mapping = read_mapping(mocap_columns)
        mapped = read_mapped_csv(mocap_path, mapping)
        pose_stamps, poses = mapped.stamps, mapped.poses
    else:
        pose_stamps, poses = read_pose_csv(mocap_path, rigid_body)
    dropped = []
    frames_path = Path(frames_csv) if frames_csv is not None else src / "frames.csv"
    if frames_csv is not None or frames_path.exists():
        if not frames_path.exists():
            raise CtemError(f"{frames_path}: file not found")
        stamps, names = read_frames_csv(frames_path, src)
        check_increasing(stamps, [c for c, _ in names], str(frames_path))
    elif mapping is not None and mapping.frame is not None:
        stamps, names, dropped = frames_by_index(
            _images(src / color_dir, color_glob), _images(src / depth_dir, depth_glob), mapped, mocap_path,
            mapping.frame, color_dir, depth_dir, skip_unmatched)
        check_increasing(stamps, [c for c, _ in names], str(mocap_path))
    else:
        colors = _images(src / color_dir, color_glob)
        depths = _images(src / depth_dir, depth_glob)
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
    for k, v in (("mocap_columns", mocap_columns), ("color_glob", color_glob), ("depth_glob", depth_glob)):
        if v is not None:
            options[k] = str(v)
    return RgbdSource("folder", src, calib, stamps, names, read, pose_stamps, poses, options, dropped)
