"""The ctem recording: one HDF5 file per trial (``trials/<trial>/recording.h5``).

Layout (all stamps float64 seconds)::

    /                    attrs: format="ctem-recording", format_version=1, trial, ctem_version, source,
                                yard_seed (synthetic data; -1 in the file = none)
    /camera/color        (N, H, W, 3) uint8 RGB, chunk = one frame, gzip (lossless)
    /camera/color_jpeg   instead of /camera/color: (N,) JPEG files (variable-length uint8), decoded on read
                         (an import from JPEG sources keeps them so: the source bytes, see ctem.io.importers.rgbd)
    /camera/depth        (N, H, W) uint16 z-depth in 1/depth_scale metres, 0 = invalid, chunk = one frame
    /camera/stamp        (N,) float64, camera clock, strictly increasing
    /camera              attrs: K (3, 3), width, height, depth_scale (units per metre),
                                T_body_camera (4, 4) camera-to-body, clock_offset (s; mocap = camera + offset)
    /mocap/stamp         (M,) float64, mocap clock, strictly increasing
    /mocap/pose          (M, 7) float64 tx ty tz qx qy qz qw, body-to-world T_world_body, unit quaternions
    /mocap               attrs: max_gap (s, optional): the allowed pose gap the import used; absent: the pose-gap
                                rule of the stream (ctem.geometry.trajectory.pose_gap_limit)
    /wheels/...          wheel logs (see ctem.io.wheels), optional

The attributes, read as a JSON object ``{"root": {...}, "camera": {...}}``, are validated against the
``recording`` schema on write and read. The reader opens frames lazily: a frame is read when asked for.
The writer writes to a temporary file and renames it into place when closed without error.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ctem import __version__
from ctem.errors import CtemError
from ctem.geometry.camera import PinholeCamera
from ctem.geometry.trajectory import PoseTrajectory, camera_poses
from ctem.io.atomic import atomic_file, check_overwrite, clean_stale, temp_sibling
from ctem.io.hdf5 import abandon, check_attrs, check_frames, check_local, check_table, flush_then_close, write_dataset
from ctem.io.inputs import check_frame_count, check_size, regular_file
from ctem.io.schema import validate
from ctem.io.wheels import read_wheels, write_wheels

SCHEMA = "recording"
FORMAT = "ctem-recording"
FORMAT_VERSION = 1
_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


@dataclass(frozen=True)
class CameraInfo:
    """Camera calibration as stored in ``/camera`` attributes."""

    K: np.ndarray
    width: int
    height: int
    depth_scale: float = 1000.0
    T_body_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    clock_offset: float = 0.0

    @property
    def camera(self) -> PinholeCamera:
        return PinholeCamera(np.asarray(self.K, np.float64), int(self.width), int(self.height))

    def attrs(self) -> dict[str, Any]:
        return {
            "K": np.asarray(self.K, np.float64).tolist(),
            "width": int(self.width),
            "height": int(self.height),
            "depth_scale": float(self.depth_scale),
            "T_body_camera": np.asarray(self.T_body_camera, np.float64).tolist(),
            "clock_offset": float(self.clock_offset),
        }


def _check_stamps(stamps: np.ndarray, where: str) -> None:
    if stamps.ndim != 1:
        raise CtemError(f"{where}: expected shape (N,), got {stamps.shape}")
    bad = ~np.isfinite(stamps)
    if np.any(bad):
        raise CtemError(f"{where}: non-finite stamp at index {int(np.argmax(bad))}")
    d = np.diff(stamps)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise CtemError(f"{where}: stamps must be strictly increasing; index {i} ({stamps[i]:.6f}) "
                        f"follows {stamps[i - 1]:.6f}")


def _check_poses(poses: np.ndarray, n: int, where: str) -> None:
    if poses.shape != (n, 7):
        raise CtemError(f"{where}: expected shape ({n}, 7) (tx ty tz qx qy qz qw), got {poses.shape}")
    bad = ~np.all(np.isfinite(poses), axis=1)
    if np.any(bad):
        raise CtemError(f"{where}: non-finite pose at index {int(np.argmax(bad))}")
    norm = np.linalg.norm(poses[:, 3:7], axis=1)
    bad = np.abs(norm - 1.0) > 1e-6
    if np.any(bad):
        i = int(np.argmax(bad))
        raise CtemError(f"{where}: quaternion at index {i} is not unit (norm {norm[i]:.6f})")


def _check_transform(T: np.ndarray, where: str) -> None:
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CtemError(f"{where}: expected a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise CtemError(f"{where}: not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")


class RecordingWriter:
    """Write a recording frame by frame; the file appears at ``path`` only when closed without error.

    Use as a context manager::

        with RecordingWriter(path, "trial_000", camera_info) as w:
            w.add_frame(color, depth, stamp)
            w.set_mocap(stamps, poses)
    """

    def __init__(
        self,
        path: Path | str,
        trial: str,
        camera: CameraInfo,
        *,
        source: str = "",
        yard_seed: int | None = None,
        overwrite: bool = False,
        color_jpeg: bool = False,
    ) -> None:
        self.path = Path(path)
        check_overwrite(self.path, overwrite)
        self.camera = camera
        _check_transform(camera.T_body_camera, f"{self.path}: /camera attribute T_body_camera")
        _ = camera.camera  # validates K and size
        self.path.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(self.path)  # a killed writer's .recording.tmp-PID-*.h5
        self._tmp = temp_sibling(self.path)
        try:  # an error or a signal before the caller's ``with`` holds the writer: the file is removed here
            self._start(trial, source, yard_seed, color_jpeg)
        except BaseException as e:
            if hasattr(self, "_f"):
                self.abort(e)
            else:
                self._tmp.unlink(missing_ok=True)
            raise

    def _start(self, trial: str, source: str, yard_seed: int | None, color_jpeg: bool) -> None:
        camera = self.camera
        self._f = h5py.File(self._tmp, "w", track_order=True)
        root = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "trial": trial,
            "ctem_version": __version__,
            "source": source,
            "yard_seed": yard_seed,
        }
        validate({"root": root, "camera": camera.attrs()}, SCHEMA, str(self.path))
        for k, v in root.items():
            self._f.attrs[k] = -1 if v is None else v
        g = self._f.create_group("camera")
        for k, v in camera.attrs().items():
            g.attrs[k] = v
        H, W = int(camera.height), int(camera.width)
        self._jpeg = color_jpeg
        if color_jpeg:
            self._color = g.create_dataset("color_jpeg", (0,), h5py.vlen_dtype(np.uint8), maxshape=(None,))
        else:
            self._color = g.create_dataset("color", (0, H, W, 3), np.uint8, maxshape=(None, H, W, 3),
                                           chunks=(1, H, W, 3), **_COMPRESSION)
        self._depth = g.create_dataset("depth", (0, H, W), np.uint16, maxshape=(None, H, W),
                                       chunks=(1, H, W), **_COMPRESSION)
        self._stamps: list[float] = []
        self._mocap: tuple[np.ndarray, np.ndarray] | None = None
        self._max_gap: float | None = None
        self._wheels = None

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(exc)

    def add_frame(self, color: np.ndarray, depth: np.ndarray, stamp: float, jpeg: bytes | None = None) -> None:
        """Append one frame: (H, W, 3) uint8 RGB, (H, W) uint16 depth, camera stamp in seconds; a writer made with
        ``color_jpeg`` stores ``jpeg`` (a JPEG file that decodes to ``color``) instead of the pixels."""
        i = len(self._stamps)
        if self._jpeg and not jpeg:
            raise CtemError(f"{self.path}: /camera/color_jpeg[{i}]: the JPEG file of the frame is missing")
        H, W = int(self.camera.height), int(self.camera.width)
        if color.shape != (H, W, 3) or color.dtype != np.uint8:
            raise CtemError(f"{self.path}: /camera/color[{i}]: expected ({H}, {W}, 3) uint8, "
                            f"got {color.shape} {color.dtype}")
        if depth.shape != (H, W) or depth.dtype != np.uint16:
            raise CtemError(f"{self.path}: /camera/depth[{i}]: expected ({H}, {W}) uint16, "
                            f"got {depth.shape} {depth.dtype}")
        if not np.isfinite(stamp) or (self._stamps and stamp <= self._stamps[-1]):
            raise CtemError(f"{self.path}: /camera/stamp[{i}]: stamp {stamp} is not finite and after "
                            f"the previous one")
        self._color.resize(i + 1, axis=0)
        self._depth.resize(i + 1, axis=0)
        self._color[i] = np.frombuffer(jpeg, np.uint8) if self._jpeg else color
        self._depth[i] = depth
        self._stamps.append(float(stamp))

    def set_mocap(self, stamps: np.ndarray, poses: np.ndarray, max_gap: float | None = None) -> None:
        """Body-to-world poses (M, 7) tx ty tz qx qy qz qw at mocap stamps (M,); ``max_gap``: the allowed pose gap
        that readers use (None: the stream's pose-gap rule)."""
        if max_gap is not None and not max_gap > 0:
            raise CtemError(f"{self.path}: /mocap attribute max_gap must be positive, got {max_gap}")
        self._max_gap = max_gap
        stamps = np.asarray(stamps, np.float64)
        poses = np.asarray(poses, np.float64)
        _check_stamps(stamps, f"{self.path}: /mocap/stamp")
        _check_poses(poses, len(stamps), f"{self.path}: /mocap/pose")
        self._mocap = (stamps, poses)

    def set_wheels(self, log) -> None:
        """Wheel logs (a :class:`ctem.io.wheels.WheelLog`), written to ``/wheels``."""
        self._wheels = log

    def close(self) -> None:
        try:
            if not self._stamps:
                raise CtemError(f"{self.path}: a recording needs at least one frame")
            if self._mocap is None:
                raise CtemError(f"{self.path}: a recording needs mocap poses (/mocap)")
            write_dataset(self._f["camera"], "stamp", np.asarray(self._stamps, np.float64))
            m = self._f.create_group("mocap")
            write_dataset(m, "stamp", self._mocap[0])
            write_dataset(m, "pose", self._mocap[1])
            if self._max_gap is not None:
                m.attrs["max_gap"] = float(self._max_gap)
            if self._wheels is not None:
                write_wheels(self._f, self._wheels)
            flush_then_close(self._f, self._tmp)
            os.replace(self._tmp, self.path)
        except BaseException as e:
            self.abort(e)
            raise

    def abort(self, error: BaseException | None = None) -> None:
        """Discard everything written so far; ``error`` is what went wrong. Where it is the disk's (an
        ``OSError``, or HDF5's ``RuntimeError``), the file is abandoned, not closed (:mod:`ctem.io.hdf5`)."""
        if isinstance(error, (OSError, RuntimeError)):
            abandon(self._f, self._tmp)
            return
        try:
            self._f.close()
        except Exception:  # noqa: BLE001 - already closed or broken
            pass
        if self._tmp.exists():
            self._tmp.unlink()


class Recording:
    """Lazy reader of a recording. Frames are read on demand; metadata and poses are validated on open."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise CtemError(f"{self.path}: recording not found")
        regular_file(self.path, "recording")  # a named pipe is never opened
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise CtemError(f"{self.path}: not a readable HDF5 recording (corrupt or truncated?): {e}") from None
        try:
            self._validate()
        except BaseException:
            self._f.close()
            raise

    # --- context manager ---------------------------------------------------------------------
    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._f.close()

    # --- validation --------------------------------------------------------------------------
    def _dataset(self, name: str) -> h5py.Dataset:
        check_local(self._f, name, str(self.path))  # before h5py follows a link to another file
        obj = self._f.get(name)
        if not isinstance(obj, h5py.Dataset):
            raise CtemError(f"{self.path}: missing dataset /{name}")
        return obj

    def _read_whole(self, ds: h5py.Dataset, name: str) -> np.ndarray:
        try:
            return ds[()]
        except (OSError, RuntimeError, KeyError, ValueError) as e:
            raise CtemError(f"{self.path}: /{name} cannot be read (corrupt?): {e}") from None

    def _validate(self) -> None:
        f = self._f
        for group in ("camera", "mocap", "wheels"):
            check_local(f, group, str(self.path))
        if "camera" not in f:
            raise CtemError(f"{self.path}: missing group /camera")
        check_attrs(f, f"{self.path}: /")
        check_attrs(f["camera"], f"{self.path}: /camera")
        attrs = {"root": _attrs_to_json(f.attrs), "camera": _attrs_to_json(f["camera"].attrs)}
        validate(attrs, SCHEMA, str(self.path))
        self.attrs = attrs
        cam = attrs["camera"]
        self.info = CameraInfo(
            K=np.asarray(cam["K"], np.float64),
            width=int(cam["width"]),
            height=int(cam["height"]),
            depth_scale=float(cam["depth_scale"]),
            T_body_camera=np.asarray(cam["T_body_camera"], np.float64),
            clock_offset=float(cam["clock_offset"]),
        )
        _check_transform(self.info.T_body_camera, f"{self.path}: /camera attribute T_body_camera")
        try:
            self.camera = self.info.camera
        except CtemError as e:  # "camera: K must be ...": name the file and the attribute
            raise CtemError(f"{self.path}: /camera attribute {str(e).removeprefix('camera: ')}") from None
        H, W = self.info.height, self.info.width
        self.color_jpeg = "camera/color_jpeg" in f
        color = self._dataset("camera/color_jpeg" if self.color_jpeg else "camera/color")
        depth = self._dataset("camera/depth")
        # every declared shape is checked before anything is read (a small file may declare terabytes)
        check_size(self.path, (W, H), "recording (/camera attributes width, height)")
        stamp = self._dataset("camera/stamp")
        check_table(stamp, f"{self.path}: /camera/stamp")
        check_frame_count(stamp.shape[0], f"{self.path}: /camera/stamp")
        n = stamp.shape[0]
        check_frames(depth, f"{self.path}: /camera/depth", (n, H, W), np.uint16)
        if not self.color_jpeg:
            check_frames(color, f"{self.path}: /camera/color", (n, H, W, 3), np.uint8)
        mocap_stamp, mocap_pose = self._dataset("mocap/stamp"), self._dataset("mocap/pose")
        check_table(mocap_stamp, f"{self.path}: /mocap/stamp")
        check_table(mocap_pose, f"{self.path}: /mocap/pose", 2, 7)
        self.stamps = np.asarray(self._read_whole(stamp, "camera/stamp"), np.float64)
        _check_stamps(self.stamps, f"{self.path}: /camera/stamp")
        if self.color_jpeg:
            if color.shape != (n,) or h5py.check_vlen_dtype(color.dtype) != np.uint8:
                raise CtemError(f"{self.path}: /camera/color_jpeg: expected ({n},) variable-length uint8 (JPEG "
                                f"files), got {color.shape} {color.dtype}")
        elif color.shape != (n, H, W, 3) or color.dtype != np.uint8:
            raise CtemError(f"{self.path}: /camera/color: expected ({n}, {H}, {W}, 3) uint8, "
                            f"got {color.shape} {color.dtype}")
        if depth.shape != (n, H, W) or depth.dtype != np.uint16:
            raise CtemError(f"{self.path}: /camera/depth: expected ({n}, {H}, {W}) uint16, "
                            f"got {depth.shape} {depth.dtype}")
        self.mocap_stamps = np.asarray(self._read_whole(mocap_stamp, "mocap/stamp"), np.float64)
        _check_stamps(self.mocap_stamps, f"{self.path}: /mocap/stamp")
        self.mocap_poses = np.asarray(self._read_whole(mocap_pose, "mocap/pose"), np.float64)
        _check_poses(self.mocap_poses, len(self.mocap_stamps), f"{self.path}: /mocap/pose")
        gap = f["mocap"].attrs.get("max_gap")
        if gap is not None:
            value = float(gap) if isinstance(gap, (float, np.floating)) and np.ndim(gap) == 0 else float("nan")
            if not value > 0:
                raise CtemError(f"{self.path}: /mocap attribute max_gap must be a positive number of seconds, "
                                f"got {str(gap)[:40]!r}")
            gap = value
        self.max_gap = gap
        self._color, self._depth = color, depth

    # --- metadata ----------------------------------------------------------------------------
    @property
    def trial(self) -> str:
        return self.attrs["root"]["trial"]

    @property
    def num_frames(self) -> int:
        return len(self.stamps)

    def __len__(self) -> int:
        return self.num_frames

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.info.height, self.info.width

    @property
    def depth_scale(self) -> float:
        return self.info.depth_scale

    # --- frames ------------------------------------------------------------------------------
    def _check_index(self, i: int) -> int:
        if not 0 <= int(i) < self.num_frames:
            raise CtemError(f"{self.path}: frame {i} out of range (0..{self.num_frames - 1})")
        return int(i)

    def _read(self, ds: h5py.Dataset, name: str, i: int) -> np.ndarray:
        i = self._check_index(i)
        try:
            return ds[i]
        except (OSError, RuntimeError, KeyError) as e:
            raise CtemError(f"{self.path}: /camera/{name}[{i}] cannot be read (corrupt?): {e}") from None

    def color(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame i (a stored JPEG is decoded)."""
        if self.color_jpeg:
            return decode_jpeg(self._read(self._color, "color_jpeg", i), self.shape,
                               f"{self.path}: /camera/color_jpeg[{int(i)}]")
        return self._read(self._color, "color", i)

    def depth_raw(self, i: int) -> np.ndarray:
        """(H, W) uint16 depth of frame i in 1/depth_scale metres (0 = invalid)."""
        return self._read(self._depth, "depth", i)

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 z-depth of frame i in metres; invalid pixels are 0."""
        return self.depth_raw(i).astype(np.float32) / np.float32(self.depth_scale)

    # --- poses -------------------------------------------------------------------------------
    def trajectory(self, max_gap: float | None = None) -> PoseTrajectory:
        """Body-to-world mocap trajectory; ``max_gap`` None: the recording's (``/mocap`` attribute), else the
        stream's pose-gap rule (:func:`ctem.geometry.trajectory.pose_gap_limit`)."""
        gap = self.max_gap if max_gap is None else max_gap
        return PoseTrajectory(self.mocap_stamps, self.mocap_poses, max_gap=gap, name=f"{self.path}: /mocap")

    def camera_poses(
        self, frames: np.ndarray | None = None, clock_offset: float | None = None, max_gap: float | None = None
    ) -> np.ndarray:
        """(n, 4, 4) camera-to-world poses of the given frames (all by default).

        ``T_world_camera = T_world_body(stamp + clock_offset) @ T_body_camera``; the clock offset defaults to
        the recording's. A frame outside mocap coverage is an error naming the frame.
        """
        idx = np.arange(self.num_frames) if frames is None else np.atleast_1d(np.asarray(frames, int))
        offset = self.info.clock_offset if clock_offset is None else float(clock_offset)
        traj = self.trajectory(max_gap)
        try:
            traj.check(self.stamps[idx] + offset)
        except CtemError:
            for k in idx:  # name the first frame at fault
                try:
                    traj.check(self.stamps[k] + offset)
                except CtemError as e:
                    raise CtemError(f"frame {int(k)}: {e}") from None
            raise
        return camera_poses(traj, self.stamps[idx], self.info.T_body_camera, offset)

    def wheels(self):
        """The wheel logs (:class:`ctem.io.wheels.WheelLog`), or None if the recording has none."""
        return read_wheels(self._f)


def rewrite_recording(path: Path | str, edit: Callable[[Path], None]) -> None:
    """Change the recording at ``path`` atomically: it is copied to a temporary sibling, ``edit(copy)`` changes
    the copy (an HDF5 file opened by ``edit`` itself), the copy is checked by opening it as a recording, and only
    then renamed onto ``path``: a failure at any point leaves the original untouched."""
    path = Path(path)
    Recording(path).close()  # the original must be a valid recording
    with atomic_file(path, overwrite=True) as tmp:
        with open(path, "rb") as src, open(tmp, "wb") as dst:
            while chunk := src.read(1 << 22):
                dst.write(chunk)
            dst.flush()
            os.fsync(dst.fileno())
        edit(tmp)
        Recording(tmp).close()


def decode_jpeg(buf: np.ndarray, shape: tuple[int, int], where: str) -> np.ndarray:
    """A stored JPEG file (uint8 array) -> (H, W, 3) uint8 RGB; its header must say ``shape`` (H, W) before it is
    decoded (a hostile file cannot make the reader allocate more)."""
    import io

    from PIL import Image

    try:
        with Image.open(io.BytesIO(np.asarray(buf, np.uint8).tobytes())) as im:
            if im.format != "JPEG" or im.size != (shape[1], shape[0]):
                raise CtemError(f"{where}: expected a {shape[1]}x{shape[0]} (WxH) JPEG, got {im.format} "
                                f"{im.size[0]}x{im.size[1]}")
            return np.asarray(im.convert("RGB")).copy()
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombError) as e:  # the bomb: Pillow's own check
        raise CtemError(f"{where}: not a readable JPEG ({e})") from None


def _attrs_to_json(attrs: h5py.AttributeManager) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    if out.get("yard_seed") == -1:
        out["yard_seed"] = None
    return out
