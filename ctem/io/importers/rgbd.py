"""Writing an imported RGB-D trial: frames and poses from any source into the recording format.

An importer describes its source as an :class:`RgbdSource` (frame stamps and names, a frame reader,
body-to-world poses, a calibration); :func:`write_rgbd_trial` drops the frames that have no pose (outside
the pose coverage or in a gap, with the calibration's clock offset), writes ``recording.h5`` and the
manifest ``import.json`` into a new trial folder, and renames it into place only when all went well.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from PIL import Image

from ctem.console import track, warn
from ctem.errors import CtemError
from ctem.io.importers.calibration import Calibration
from ctem.io.importers.destination import trial_destination
from ctem.io.importers.manifest import write_manifest
from ctem.io.importers.params import ImportReport
from ctem.io.recording import RecordingWriter

MAX_POSE_GAP = 0.1  # s, as the recording reader's default


def read_color_file(path: Path) -> np.ndarray:
    """Any colour image file -> (H, W, 3) uint8 RGB (grey images are repeated to three channels)."""
    try:
        with Image.open(path) as im:
            if im.mode in ("I;16", "I;16B", "I", "F"):
                raise CtemError(f"{path}: colour image is {im.mode} (16-bit or float), expected 8-bit RGB")
            return np.asarray(im.convert("RGB")).copy()
    except FileNotFoundError:
        raise CtemError(f"{path}: file not found") from None
    except (OSError, SyntaxError) as e:
        raise CtemError(f"{path}: not a readable image ({e})") from None


def read_depth_file(path: Path, invalid: Sequence[int] = ()) -> np.ndarray:
    """A 16-bit single-channel depth PNG -> (H, W) uint16; values in ``invalid`` become 0."""
    if not path.is_file():
        raise CtemError(f"{path}: file not found")
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise CtemError(f"{path}: not a readable depth image")
    if d.ndim != 2 or d.dtype != np.uint16:
        raise CtemError(f"{path}: depth image must be single-channel 16-bit, got {d.dtype} with shape {d.shape}")
    for v in invalid:
        d[d == v] = 0
    return d


def load_pair(color_path: Path, depth_path: Path, invalid: Sequence[int] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Read a colour and a depth image and check that they have the same size."""
    color = read_color_file(color_path)
    depth = read_depth_file(depth_path, invalid)
    if color.shape[:2] != depth.shape:
        raise CtemError(f"{depth_path}: depth is {depth.shape[1]}x{depth.shape[0]} (WxH) but its colour image "
                        f"{color_path} is {color.shape[1]}x{color.shape[0]}")
    return color, depth


@dataclass
class RgbdSource:
    """An RGB-D source ready to write.

    ``stamps`` (n,) camera stamps, strictly increasing; ``names`` n (colour, depth) source names for the
    manifest; ``read(indices)`` yields (index, colour (H, W, 3) uint8, depth (H, W) uint16) for the given
    indices in increasing order; ``pose_stamps`` (M,) and ``poses`` (M, 7) tx ty tz qx qy qz qw body-to-world.
    """

    format: str
    source: Path
    calibration: Calibration
    stamps: np.ndarray
    names: list[tuple[str, str | None]]
    read: Callable[[Sequence[int]], Iterator[tuple[int, np.ndarray, np.ndarray]]]
    pose_stamps: np.ndarray
    poses: np.ndarray
    options: dict[str, Any] = field(default_factory=dict)
    dropped: list[dict[str, str]] = field(default_factory=list)


def is_number(text: str) -> bool:
    """Whether ``text`` reads as a number (``float`` accepts it: also ``nan`` and ``inf``)."""
    try:
        float(text)
        return True
    except ValueError:
        return False


def check_increasing(stamps: np.ndarray, names: Sequence[str], where: str) -> None:
    """Raise CtemError naming the first frame whose stamp does not increase."""
    d = np.diff(stamps)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(f"{where}: {names[i]} has stamp {stamps[i]:.6f}, not after the previous frame's "
                        f"{stamps[i - 1]:.6f} ({names[i - 1]}); stamps must be strictly increasing")


def pose_covered(pose_stamps: np.ndarray, t: np.ndarray, max_gap: float = MAX_POSE_GAP) -> np.ndarray:
    """(n,) bool: stamp t lies inside the pose coverage and not inside a gap longer than ``max_gap``."""
    s = np.asarray(pose_stamps, np.float64)
    t = np.asarray(t, np.float64)
    ok = (t >= s[0]) & (t <= s[-1])
    i = np.clip(np.searchsorted(s, t, side="right"), 1, len(s) - 1)
    gap = s[i] - s[i - 1]
    exact = (t == s[i - 1]) | (t == s[i])
    return ok & ((gap <= max_gap) | exact)


def normalise_quaternions(poses: np.ndarray, where: Callable[[int], str], tol: float = 1e-2) -> np.ndarray:
    """Scale (M, 7) poses' quaternions to unit norm; a norm off by more than ``tol`` is an error."""
    poses = np.asarray(poses, np.float64).copy()
    bad = ~np.all(np.isfinite(poses), axis=1)
    if np.any(bad):
        raise CtemError(f"{where(int(np.argmax(bad)))}: pose is not finite")
    n = np.linalg.norm(poses[:, 3:7], axis=1)
    bad = np.abs(n - 1) > tol
    if np.any(bad):
        i = int(np.argmax(bad))
        raise CtemError(f"{where(i)}: quaternion norm {n[i]:.4f} is not 1 (is the column order qx qy qz qw?)")
    poses[:, 3:7] /= n[:, None]
    return poses


def write_rgbd_trial(src: RgbdSource, collection: Path | str, trial: str, classes_file: Path | str | None = None,
                     overwrite: bool = False) -> ImportReport:
    """Write ``src`` as trial ``trial`` of ``collection`` (created if absent)."""
    if len(src.pose_stamps) < 2:
        raise CtemError(f"{src.source}: at least two poses are needed, found {len(src.pose_stamps)}")
    order = np.argsort(src.pose_stamps, kind="stable")
    ps, poses = src.pose_stamps[order], src.poses[order]
    dup = np.diff(ps) <= 0
    if np.any(dup):
        raise CtemError(f"{src.source}: two poses share the stamp {ps[int(np.argmax(dup))]:.6f}")
    ok = pose_covered(ps, src.stamps + src.calibration.clock_offset)
    dropped = list(src.dropped)
    for i in np.flatnonzero(~ok):
        dropped.append({"name": src.names[i][0], "reason": "no pose at its stamp (outside the pose coverage "
                                                          "or in a gap longer than 0.1 s)"})
    keep = np.flatnonzero(ok)
    if len(keep) == 0:
        raise CtemError(f"{src.source}: no frame has a pose: frame stamps {src.stamps[0]:.3f}-{src.stamps[-1]:.3f} s, "
                        f"poses {ps[0]:.3f}-{ps[-1]:.3f} s (clock offset {src.calibration.clock_offset} s)")
    if len(keep) < len(src.stamps):
        warn(f"{src.source}: {len(src.stamps) - len(keep)} of {len(src.stamps)} frames have no pose and are left out")
    source = json.dumps({"importer": src.format, "source": str(src.source)})
    frames_json = []
    with trial_destination(collection, trial, classes_file, overwrite) as out:
        writer: RecordingWriter | None = None
        try:
            shape = None
            for k, (i, color, depth) in enumerate(track(src.read(keep.tolist()), f"import {trial}", total=len(keep))):
                cname, dname = src.names[i]
                if shape is None:
                    shape = depth.shape
                    info = src.calibration.camera_info(shape[1], shape[0], where=cname)
                    writer = RecordingWriter(out / "recording.h5", trial, info, source=source)
                if color.shape[:2] != shape or depth.shape != shape:
                    raise CtemError(f"{cname}: frame is {color.shape[1]}x{color.shape[0]} (WxH), the first frame "
                                    f"was {shape[1]}x{shape[0]}; all frames must have one size")
                writer.add_frame(color, depth, float(src.stamps[i]))
                frames_json.append({"frame": k, "stamp": float(src.stamps[i]), "color": cname, "depth": dname})
            assert writer is not None
            writer.set_mocap(ps, poses)
            writer.close()
        except BaseException as e:
            if writer is not None:
                writer.abort(e)
            raise
        write_manifest(out, "rgbd", src.format, src.source, frames_json, src.options, dropped)
    return ImportReport(trial, len(frames_json), len(dropped), Path(collection) / "trials" / trial)
