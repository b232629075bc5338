"""Writing an imported RGB-D trial: frames and poses from any source into the recording format.

An importer describes its source as an :class:`RgbdSource` (frame stamps and names, a frame reader,
body-to-world poses, a calibration); :func:`write_rgbd_trial` drops the frames that have no pose (outside
the pose coverage or in a gap, with the calibration's clock offset), writes ``recording.h5`` and the
manifest ``import.json`` into a new trial folder, and renames it into place only when all went well.

Poses: the allowed pose gap is ``max_pose_gap``, by default the stream's rule (3 x its median interval, at least
0.1 s: :func:`ctem.geometry.trajectory.pose_gap_limit`); each frame left out is a warning naming it, the gap and
the option, and more than ``max_lost`` (20 %) of a trial's frames left out is an error.

Colour: JPEG sources are stored as JPEG (``/camera/color_jpeg``): their own bytes, unchanged, or, when the
calibration has lens distortion and the frame is undistorted, the undistorted frame encoded once at quality 95
without chroma subsampling; other sources, and ``color_storage="lossless"``, store the decoded pixels (gzip).
Distortion (the calibration's ``distortion``): colour is resampled bilinearly, depth by nearest neighbour.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.geometry.trajectory import gap_rule_text, pose_gap_limit
from ctem.io.importers.calibration import Calibration
from ctem.io.importers.destination import trial_destination
from ctem.io.importers.manifest import write_manifest
from ctem.io.importers.params import MAX_LOST, ImportReport, ImportRgbdParams
from ctem.io.inputs import decode_image, image_size, read_bytes
from ctem.io.recording import RecordingWriter

log = logging.getLogger(__name__)

MAX_POSE_GAP = 0.1  # s, the least allowed pose gap (ctem.geometry.trajectory.MIN_POSE_GAP)
JPEG_SUFFIXES = (".jpg", ".jpeg")
JPEG_QUALITY = 95
"""Quality of the JPEG a JPEG source is stored as after undistortion (without: its own bytes, unchanged)."""
# 8-bit colour and grey modes (16-bit "I;16" and float "F" images are not colour images)
COLOR_MODES = ("RGB", "RGBA", "RGBX", "RGBa", "L", "LA", "La", "P", "PA", "CMYK", "YCbCr", "LAB", "HSV", "1")


def read_color_file(path: Path) -> np.ndarray:
    """Any colour image file -> (H, W, 3) uint8 RGB (grey images are repeated to three channels); the declared
    size is checked before decoding (:func:`ctem.io.inputs.decode_image`)."""
    return decode_image(path, "colour image", modes=COLOR_MODES, convert="RGB")


def read_depth_file(path: Path, invalid: Sequence[int] = ()) -> np.ndarray:
    """A 16-bit single-channel depth PNG -> (H, W) uint16; values in ``invalid`` become 0. The header's size is
    checked (:func:`ctem.io.inputs.image_size`) before OpenCV decodes it."""
    h, w = image_size(path, "depth image")
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise CtemError(f"{path}: not a readable depth image")
    if d.ndim != 2 or d.dtype != np.uint16:
        raise CtemError(f"{path}: depth image must be single-channel 16-bit, got {d.dtype} with shape {d.shape}")
    if d.shape != (h, w):
        raise CtemError(f"{path}: depth image decodes to {d.shape[1]}x{d.shape[0]}, not its declared {w}x{h}")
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


def check_increasing(stamps: np.ndarray, names: Sequence[str], where: str) -> None:
    """Raise CtemError naming the first frame whose stamp does not increase."""
    d = np.diff(stamps)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(f"{where}: {names[i]} has stamp {stamps[i]:.6f}, not after the previous frame's "
                        f"{stamps[i - 1]:.6f} ({names[i - 1]}); stamps must be strictly increasing")


def pose_losses(pose_stamps: np.ndarray, t: np.ndarray, max_gap: float, rule: str) -> list[str | None]:
    """Per mocap-clock stamp of (n,) ``t``: None where a pose can be interpolated, else why not (outside the
    coverage, or the gap it falls in and the allowed gap ``max_gap``, described by ``rule``)."""
    s = np.asarray(pose_stamps, np.float64)
    t = np.asarray(t, np.float64)
    i = np.clip(np.searchsorted(s, t, side="right"), 1, len(s) - 1)
    gap = s[i] - s[i - 1]
    exact = (t == s[i - 1]) | (t == s[i])
    out: list[str | None] = []
    for k in range(len(t)):
        if not (s[0] <= t[k] <= s[-1]):
            out.append(f"mocap time {t[k]:.6f} s is outside the pose coverage [{s[0]:.6f}, {s[-1]:.6f}] s (the "
                       "calibration's clock_offset moves it)")
        elif gap[k] > max_gap and not exact[k]:
            out.append(f"mocap time {t[k]:.6f} s falls in a pose gap of {gap[k]:.3f} s ({s[i[k] - 1]:.6f} to "
                       f"{s[i[k]]:.6f}), longer than {rule} (option max_pose_gap)")
        else:
            out.append(None)
    return out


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


def frames_with_poses(src: RgbdSource, ps: np.ndarray, max_pose_gap: float | None, max_lost: float
                      ) -> tuple[np.ndarray, list[dict[str, str]]]:
    """The frames of ``src`` that have a pose at their stamp plus the clock offset (the allowed gap: ``max_pose_gap``,
    None: the stream's rule, :func:`ctem.geometry.trajectory.pose_gap_limit`), and the others as dropped entries.
    Each one left out is a warning naming the frame, why and the option that changes it; more than ``max_lost``
    of the frames left out is a CtemError."""
    offset = src.calibration.clock_offset
    gap = pose_gap_limit(ps) if max_pose_gap is None else float(max_pose_gap)
    rule = f"max_pose_gap {gap_rule_text(ps)}" if max_pose_gap is None else f"max_pose_gap {gap:.3f} s"
    why = pose_losses(ps, src.stamps + offset, gap, rule)
    lost = [i for i, w in enumerate(why) if w is not None]
    if lost:
        i = lost[0]
        first = f"{src.names[i][0]} (frame stamp {src.stamps[i]:.6f} s, clock offset {offset:+.3f} s): {why[i]}"
        if len(lost) > max_lost * len(src.stamps):
            raise CtemError(f"{src.source}: {len(lost)} of {len(src.stamps)} frames have no pose, more than max_lost "
                            f"{max_lost:.0%} of the trial; the first, {first}")
        for i in lost[:5]:
            log.warning(f"{src.source}: {src.names[i][0]} left out: {why[i]}")
        if len(lost) > 5:
            log.warning(f"{src.source}: {len(lost) - 5} more frames left out for want of a pose "
                        "(import.json lists them)")
        log.warning(f"{src.source}: {len(lost)} of {len(src.stamps)} frames have no pose and are left out")
    dropped = [{"name": src.names[i][0], "reason": f"no pose: {why[i]}"} for i in lost]
    return np.array([i for i, w in enumerate(why) if w is None], int), dropped


def _jpeg_bytes(src: RgbdSource, cname: str) -> bytes | None:
    """The source file of colour image ``cname`` when it is a JPEG file, else None."""
    path = Path(src.source) / cname
    if path.suffix.lower() not in JPEG_SUFFIXES or not path.is_file():
        return None
    data = read_bytes(path, "colour image")
    return data if data[:3] == b"\xff\xd8\xff" else None


def encode_jpeg(color: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes at ``JPEG_QUALITY``, no chroma subsampling (deterministic)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(color).save(buf, format="JPEG", quality=JPEG_QUALITY, subsampling=0)
    return buf.getvalue()


def write_rgbd_trial(src: RgbdSource, collection: Path | str, trial: str, classes_file: Path | str | None = None,
                     overwrite: bool = False, params: ImportRgbdParams | None = None) -> ImportReport:
    """Write ``src`` as trial ``trial`` of ``collection`` (created if absent); ``params``: the pose gap, the share
    of frames that may be lost and the colour storage (default :class:`ImportRgbdParams` values)."""
    max_pose_gap = None if params is None else params.max_pose_gap
    max_lost = MAX_LOST if params is None else params.max_lost
    storage = "auto" if params is None else params.color_storage
    if len(src.pose_stamps) < 2:
        raise CtemError(f"{src.source}: at least two poses are needed, found {len(src.pose_stamps)}")
    order = np.argsort(src.pose_stamps, kind="stable")
    ps, poses = src.pose_stamps[order], src.poses[order]
    dup = np.diff(ps) <= 0
    if np.any(dup):
        raise CtemError(f"{src.source}: two poses share the stamp {ps[int(np.argmax(dup))]:.6f}")
    keep, lost = frames_with_poses(src, ps, max_pose_gap, max_lost)
    dropped = list(src.dropped) + lost
    if len(keep) == 0:
        raise CtemError(f"{src.source}: no frame has a pose: frame stamps {src.stamps[0]:.3f}-{src.stamps[-1]:.3f} s, "
                        f"poses {ps[0]:.3f}-{ps[-1]:.3f} s (clock offset {src.calibration.clock_offset} s)")
    jpeg = storage == "auto" and all(Path(src.names[i][0]).suffix.lower() in JPEG_SUFFIXES for i in keep)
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
                    und = src.calibration.undistortion(shape[1], shape[0], where=cname)
                    writer = RecordingWriter(out / "recording.h5", trial, info, source=source, color_jpeg=jpeg)
                if color.shape[:2] != shape or depth.shape != shape:
                    raise CtemError(f"{cname}: frame is {color.shape[1]}x{color.shape[0]} (WxH), the first frame "
                                    f"was {shape[1]}x{shape[0]}; all frames must have one size")
                data = _jpeg_bytes(src, cname) if jpeg and und is None else None
                if und is not None:
                    color, depth = und.color(color), und.nearest(depth)
                if jpeg and data is None:
                    data = encode_jpeg(color)
                writer.add_frame(color, depth, float(src.stamps[i]), jpeg=data)
                frames_json.append({"frame": k, "stamp": float(src.stamps[i]), "color": cname, "depth": dname})
            assert writer is not None
            writer.set_mocap(ps, poses, max_gap=max_pose_gap)
            writer.close()
        except BaseException as e:
            if writer is not None:
                writer.abort(e)
            raise
        options = dict(src.options, max_lost=max_lost, color_storage="jpeg" if jpeg else "lossless")
        if max_pose_gap is not None:
            options["max_pose_gap"] = float(max_pose_gap)
        write_manifest(out, "rgbd", src.format, src.source, frames_json, options, dropped)
    return ImportReport(trial, len(frames_json), len(dropped), Path(collection) / "trials" / trial)
