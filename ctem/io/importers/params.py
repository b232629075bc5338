"""The parameters and the report of ``ctem import-rgbd`` (:class:`ImportRgbdParams`) and ``ctem import-images``
(:class:`ImportImagesParams`). A light module: the command line reads its options here."""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ctem.stage import ParamError, Params, Report, not_in_json, param

STAMP_UNITS = ("s", "ms", "us", "ns")
COLOR_STORAGE = ("auto", "lossless")
"""auto: JPEG sources are stored as JPEG (their bytes, or re-encoded once after undistortion); lossless: pixels."""
MAX_LOST = 0.2
"""The default share of a trial's frames that may be left out for want of a pose (more is an error)."""

# the fields of ImportRgbdParams that go to a format's reader (those it takes; None: the reader's default)
READER_OPTIONS = ("calibration", "max_dt", "skip_unmatched", "rate", "mocap", "rigid_body", "mocap_columns",
                  "color_dir", "depth_dir", "color_glob", "depth_glob", "frames_csv", "stamp_unit", "color_topic",
                  "depth_topic", "pose_topic", "camera_info_topic")


@dataclass(frozen=True)
class ImportRgbdParams(Params):
    """``ctem import-rgbd``: the recording's format and the options of its reader (unset: the reader's default;
    a set option the format's reader does not take is an error)."""

    format: str = param(dataclasses.MISSING, "tum, 7scenes, folder or rosbag (see ctem.io.importers).")
    calibration: Path | None = param(None, "Calibration JSON (schema calibration).", optional=True)
    max_dt: float | None = param(None, "Colour-depth association tolerance, s (default 0.02).", gt=0, optional=True)
    skip_unmatched: bool | None = param(None, "Leave out colour frames without depth.", optional=True)
    rate: float | None = param(None, "7scenes: frame rate, Hz (default 30).", gt=0, optional=True)
    mocap: Path | None = param(None, "folder: pose CSV (Motive or plain; default SRC/mocap.csv).", optional=True)
    rigid_body: str | None = param(None, "folder: Motive rigid body name.", optional=True)
    mocap_columns: Path | None = param(None, "folder: JSON column mapping of the pose CSV (schema mocap_columns).",
                                       optional=True)
    color_dir: str | None = param(None, "folder: colour image subfolder (default color).", optional=True)
    depth_dir: str | None = param(None, "folder: depth image subfolder (default depth).", optional=True)
    color_glob: str | None = param(None, "folder: colour file pattern (default: all images).", optional=True)
    depth_glob: str | None = param(None, "folder: depth file pattern (default: all images).", optional=True)
    frames_csv: Path | None = param(None, "folder: stamp,color,depth CSV.", optional=True)
    stamp_unit: str | None = param(None, "folder: unit of stamps in names (s, ms, us, ns).", choices=STAMP_UNITS,
                                   optional=True)
    color_topic: str | None = param(None, "rosbag: colour Image topic.", optional=True)
    depth_topic: str | None = param(None, "rosbag: depth Image topic.", optional=True)
    pose_topic: str | None = param(None, "rosbag: PoseStamped topic.", optional=True)
    camera_info_topic: str | None = param(None, "rosbag: CameraInfo topic.", optional=True)
    max_pose_gap: float | None = param(None, "Longest pose gap to interpolate in, s (default: 3 x the median pose "
                                       "interval, at least 0.1).", gt=0, optional=True)
    max_lost: float = param(MAX_LOST, "Largest share of frames that may lack a pose.", ge=0, le=1)
    color_storage: str = param("auto", "auto: JPEG sources stay JPEG; lossless: decoded pixels.",
                               choices=COLOR_STORAGE)
    workers: int = param(1, "Processes (one source each), with a manifest of sources.", ge=1, record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                      "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    def cross_check(self) -> None:
        from ctem.io.importers import reader, rgbd_formats  # the package imports this module: a cycle at the top

        if self.format not in rgbd_formats():
            raise ParamError("format", f"must be one of {', '.join(rgbd_formats())}, got {self.format!r}")
        takes = set(inspect.signature(reader(self.format)).parameters) - {"src"}
        for name in READER_OPTIONS:
            if getattr(self, name) is not None and name not in takes:
                raise ParamError(name, f"is not an option of format {self.format} (it takes "
                                       f"{', '.join(n for n in READER_OPTIONS if n in takes)})")

    def reader_options(self) -> dict[str, Any]:
        """The options given (not None), as the reader's keyword arguments."""
        return {k: getattr(self, k) for k in READER_OPTIONS if getattr(self, k) is not None}


@dataclass(frozen=True)
class MakeCalibrationParams(Params):
    """``ctem make-calibration``: the text files a dataset ships its calibration in (see
    :func:`ctem.io.importers.calibration.calibration_from_text`)."""

    K: Path = param(dataclasses.MISSING, "Text file: the 3x3 intrinsics.")
    depth_scale: float = param(1000.0, "Depth units per metre (1000: mm).", gt=0)
    distortion: Path | None = param(None, "Text file: OpenCV k1 k2 p1 p2 [k3 [k4 k5 k6]].", optional=True)
    T_body_camera: Path | None = param(None, "Text file: 4x4 camera-to-body transform.", optional=True)
    invert_T: bool = param(False, "The 4x4 file is body-to-camera: invert it.")
    clock_offset: float = param(0.0, "s, mocap = camera + offset.")


@dataclass(frozen=True)
class ImportImagesParams(Params):
    """``ctem import-images``: where the images and masks are, how they are cut, which crops are kept."""

    images_dir: str = param("images", "Subfolder of the images.")
    masks_dir: str = param("labels", "Subfolder of the index masks.")
    images_glob: str | None = param(None, "Import only the images whose file name matches this pattern (e.g. "
                                          "'3[2-4]?_*.png'; default: all).", optional=True)
    tile: tuple[int, int] | None = param(None, "Cut images into HEIGHTxWIDTH crops (e.g. 540x960).", ge=16,
                                         optional=True)
    min_labelled: float = param(0.0, "Leave out crops labelled less than this.", ge=0, lt=1)
    workers: int = param(1, "Processes (one source each), with a manifest of sources.", ge=1, record=False)
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                      "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    def cross_check(self) -> None:
        if self.tile is not None and len(self.tile) != 2:
            raise ParamError("tile", f"must be HEIGHTxWIDTH in pixels (e.g. 540x960), got {self.tile!r}")


def parse_tile(text: str | None) -> tuple[int, int] | None:
    """``"540x960"`` (height x width) -> (540, 960); None stays None."""
    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParamError("tile", f"must be HEIGHTxWIDTH in pixels (e.g. 540x960), got {text!r}") from None
    return h, w


@dataclass
class ImportReport(Report):
    """What an importer wrote: the trial, its frames and how many source frames (or crops) it left out; the
    trial's ``import.json`` lists them one by one."""

    trial: str
    frames: int
    dropped: int
    path: Path = not_in_json()


__all__ = ["COLOR_STORAGE", "MAX_LOST", "READER_OPTIONS", "STAMP_UNITS", "ImportImagesParams", "ImportReport",
           "ImportRgbdParams", "MakeCalibrationParams", "parse_tile"]
