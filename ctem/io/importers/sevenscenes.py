"""Microsoft 7-Scenes layout.

::

    SRC/frame-NNNNNN.color.png   RGB (any image format the suffix names)
    SRC/frame-NNNNNN.depth.png   16-bit depth in millimetres (0 and 65535 = invalid)
    SRC/frame-NNNNNN.pose.txt    4x4 camera-to-world matrix in metres, row-major text
    SRC/camera-intrinsics.txt    3x3 K (optional; default fx = fy = 585, cx = 320, cy = 240)

There are no stamps: frames are index-synchronous at ``rate`` Hz (stamp = N / rate), and the poses are
camera poses at the same stamps (T_body_camera = identity).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ctem.errors import CtemError
from ctem.geometry.rotation import continuous
from ctem.geometry.se3 import make, to_quat_trans
from ctem.io.csvfile import is_number
from ctem.io.importers import register_reader
from ctem.io.importers.calibration import Calibration, read_calibration
from ctem.io.importers.rgbd import RgbdSource, load_pair
from ctem.io.inputs import read_text
from ctem.stage import ParamError

DEFAULT_K = np.array([[585.0, 0, 320.0], [0, 585.0, 240.0], [0, 0, 1.0]])
FRAME = re.compile(r"^frame-(\d+)\.color\.[A-Za-z0-9]+$")


def _matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    rows = [ln.split() for ln in read_text(path, "matrix file").splitlines() if ln.strip()]  # regular file, UTF-8
    if len(rows) != shape[0] or any(len(r) != shape[1] for r in rows):
        raise CtemError(f"{path}: expected a {shape[0]}x{shape[1]} matrix of numbers")
    try:
        m = np.array([[float(v) for v in r] for r in rows])
    except ValueError:
        bad = next(k for k, r in enumerate(rows, 1) if not all(is_number(v) for v in r))
        raise CtemError(f"{path}, line {bad}: not a number") from None
    if not np.all(np.isfinite(m)):
        raise CtemError(f"{path}: matrix has non-finite values")
    return m


def read_pose_txt(path: Path) -> np.ndarray:
    """A 4x4 camera-to-world matrix; the rotation is re-orthonormalised (tracking output drifts slightly)."""
    T = _matrix(path, (4, 4))
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise CtemError(f"{path}: last row of the pose must be 0 0 0 1")
    U, S, Vt = np.linalg.svd(T[:3, :3])
    if np.any(np.abs(S - 1) > 1e-2) or np.linalg.det(U @ Vt) < 0:
        raise CtemError(f"{path}: the 3x3 part is not a rotation (singular values {np.round(S, 4).tolist()})")
    return make(U @ Vt, T[:3, 3])


@register_reader('7scenes')
def read_sevenscenes(src: Path | str, rate: float = 30.0, calibration: Path | str | None = None) -> RgbdSource:
    """Describe a 7-Scenes sequence folder (``seq-NN``) as an :class:`RgbdSource`."""
    src = Path(src)
    if not src.is_dir():
        raise CtemError(f"{src}: no such folder")
    if not rate > 0:
        raise ParamError("rate", f"must be > 0, got {rate}")
    found = sorted((int(m.group(1)), p.name) for p in src.iterdir() if (m := FRAME.match(p.name)))
    if not found:
        raise CtemError(f"{src}: no frame-NNNNNN.color.* files (7-Scenes layout)")
    numbers = [n for n, _ in found]
    if len(set(numbers)) != len(numbers):
        dup = next(n for n in numbers if numbers.count(n) > 1)
        raise CtemError(f"{src}: frame {dup:06d} has more than one colour image")
    names = []
    poses = []
    for _, cname in found:
        stem = cname.split(".color.")[0]
        dname = f"{stem}.depth.png"
        if not (src / dname).exists():
            raise CtemError(f"{src / dname}: file not found (depth of {cname})")
        names.append((cname, dname))
        poses.append(read_pose_txt(src / f"{stem}.pose.txt"))
    stamps = np.asarray(numbers, np.float64) / rate
    T = np.stack(poses)
    pose7 = to_quat_trans(T)
    pose7[:, 3:7] = continuous(pose7[:, 3:7])
    if calibration is not None:
        calib = read_calibration(calibration)
    else:
        kfile = src / "camera-intrinsics.txt"
        K = _matrix(kfile, (3, 3)) if kfile.exists() else DEFAULT_K  # a pipe there is refused, not skipped
        calib = Calibration(K=K, depth_scale=1000.0, where=str(kfile) if kfile.exists() else "7-Scenes default K")

    def read(indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for i in indices:
            c, d = names[i]
            color, depth = load_pair(src / c, src / d, invalid=(65535,))
            yield i, color, depth

    return RgbdSource("7scenes", src, calib, stamps, names, read, stamps.copy(), pose7, {"rate": rate})
