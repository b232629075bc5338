"""TUM RGB-D benchmark layout.

::

    SRC/rgb.txt           "stamp filename" per line (# comments), e.g. 1305031102.175304 rgb/1305031102.175304.png
    SRC/depth.txt         the same for the depth images (16-bit PNG, 5000 units per metre, 0 = invalid)
    SRC/groundtruth.txt   "stamp tx ty tz qx qy qz qw": the colour camera's optical centre in the world

Colour and depth are associated one-to-one by nearest stamp within ``max_dt`` (TUM's ``associate.py``
rule). A colour frame without a depth partner is an error naming its line, unless ``skip_unmatched``.
Poses are camera poses, so T_body_camera is the identity. Intrinsics: ``calibration`` if given, otherwise
the published values of the Freiburg camera named in the folder name (``freiburg1/2/3``), otherwise the
ROS defaults (fx = fy = 525, cx = 319.5, cy = 239.5), as the benchmark recommends.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.io.importers import register_reader
from ctem.io.importers.calibration import Calibration, read_calibration
from ctem.io.importers.rgbd import RgbdSource, check_increasing, load_pair, normalise_quaternions
from ctem.io.importers.stamps import pair_colour_depth
from ctem.io.inputs import read_text

log = logging.getLogger(__name__)

DEPTH_SCALE = 5000.0
# published intrinsics of the benchmark's cameras (fx, fy, cx, cy)
FREIBURG = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}
ROS_DEFAULT = (525.0, 525.0, 319.5, 239.5)


def _lines(path: Path) -> Iterator[tuple[int, list[str]]]:
    if not path.exists():  # a pipe or folder is refused by name when read
        raise CtemError(f"{path}: file not found (TUM RGB-D layout needs rgb.txt, depth.txt, groundtruth.txt)")
    for n, line in enumerate(read_text(path, "TUM list").splitlines(), 1):  # a regular file only, UTF-8
        line = line.strip()
        if line and not line.startswith("#"):
            yield n, line.replace(",", " ").split()


def read_list(path: Path) -> tuple[np.ndarray, list[str], list[int]]:
    """An image list: stamps (n,), file names, line numbers."""
    stamps, names, lines = [], [], []
    for n, parts in _lines(path):
        if len(parts) != 2:
            raise CtemError(f"{path}, line {n}: expected 'stamp filename', got {len(parts)} fields")
        try:
            stamps.append(float(parts[0]))
        except ValueError:
            raise CtemError(f"{path}, line {n}: stamp {parts[0][:40]!r} is not a number") from None
        if not np.isfinite(stamps[-1]):  # float() reads "nan", "inf" and "1e400" (inf)
            raise CtemError(f"{path}, line {n}: stamp {parts[0][:40]!r} is not a finite number")
        names.append(parts[1])
        lines.append(n)
    if not stamps:
        raise CtemError(f"{path}: no entries")
    return np.asarray(stamps), names, lines


def read_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (M,) and poses (M, 7) tx ty tz qx qy qz qw (unit quaternions) of a groundtruth.txt."""
    rows, lines = [], []
    for n, parts in _lines(path):
        if len(parts) != 8:
            raise CtemError(f"{path}, line {n}: expected 8 fields 'stamp tx ty tz qx qy qz qw', got {len(parts)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise CtemError(f"{path}, line {n}: a field is not a number") from None
        lines.append(n)
    if not rows:
        raise CtemError(f"{path}: no poses")
    a = np.asarray(rows)
    bad = ~np.isfinite(a[:, 0])
    if np.any(bad):
        raise CtemError(f"{path}, line {lines[int(np.argmax(bad))]}: stamp is not a finite number")
    poses = normalise_quaternions(a[:, 1:], lambda i: f"{path}, line {lines[i]}")
    return a[:, 0], poses


def default_calibration(src: Path) -> Calibration:
    m = re.search(r"freiburg[123]", str(src.resolve()))
    if m:
        fx, fy, cx, cy = FREIBURG[m.group(0)]
    else:
        fx, fy, cx, cy = ROS_DEFAULT
        log.warning(f"{src}: no freiburg1/2/3 in the path; using the ROS default intrinsics (fx = fy = 525, "
                    "cx = 319.5, cy = 239.5); give a calibration file (calibration) for others")
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    return Calibration(K=K, depth_scale=DEPTH_SCALE, where=f"{src} (TUM intrinsics)")


@register_reader('tum')
def read_tum(src: Path | str, calibration: Path | str | None = None, max_dt: float = 0.02,
             skip_unmatched: bool = False) -> RgbdSource:
    """Describe a TUM RGB-D sequence folder as an :class:`RgbdSource`."""
    src = Path(src)
    if not src.is_dir():
        raise CtemError(f"{src}: no such folder")
    c_stamps, c_names, c_lines = read_list(src / "rgb.txt")
    d_stamps, d_names, _ = read_list(src / "depth.txt")
    gt_stamps, gt_poses = read_groundtruth(src / "groundtruth.txt")
    order, _, names, dropped = pair_colour_depth(
        c_stamps, d_stamps, max_dt, skip_unmatched, lambda i: c_names[i], lambda j: d_names[j],
        lambda i, n: (f"{src / 'rgb.txt'}, line {c_lines[i]}: colour frame {c_names[i]} (stamp {c_stamps[i]:.6f}) "
                      f"has no depth image within {max_dt} s in depth.txt ({n} such frames)"))
    stamps = c_stamps[order]
    check_increasing(stamps, [n for n, _ in names], str(src / "rgb.txt"))
    calib = read_calibration(calibration) if calibration is not None else default_calibration(src)
    if calibration is not None and calib.depth_scale != DEPTH_SCALE:
        log.warning(f"{calibration}: depth_scale {calib.depth_scale} differs from TUM's {DEPTH_SCALE}")
    if np.any(calib.T_body_camera != np.eye(4)):
        raise CtemError(f"{calibration}: TUM poses are camera poses; T_body_camera must be the identity")

    def read(indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for i in indices:
            c, d = names[i]
            color, depth = load_pair(src / c, src / d)
            yield i, color, depth

    return RgbdSource("tum", src, calib, stamps, names, read, gt_stamps, gt_poses,
                      {"max_dt": max_dt, "skip_unmatched": skip_unmatched}, dropped)
