"""Importers: real recordings and annotations into a ctem collection.

* :func:`import_rgbd` - an RGB-D recording with poses (TUM RGB-D, 7-Scenes, a generic folder with a mocap
  CSV and calibration file, ROS 1 / ROS 2 bags) becomes ``trials/<trial>/recording.h5`` plus the manifest
  ``trials/<trial>/import.json`` (where every frame came from);
* :func:`ctem.io.importers.annotations.import_annotations` - index PNGs, CVAT "Segmentation mask 1.1" or
  LabelMe polygons become ``trials/<trial>/annotations/<frame>.png``, through a class-map file;
* :func:`ctem.io.importers.images.import_images` - labelled image sets without depth (image + mask pairs,
  optionally tiled) become image-only trials (``images/`` + ``annotations/``).

Outputs appear complete or not at all; a new collection gets the default class map unless a class file
is given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ctem.errors import CtemError

RGBD_FORMATS = ("tum", "7scenes", "folder", "rosbag")


def read_rgbd_source(src: Path | str, fmt: str, **options: Any):
    """The :class:`ctem.io.importers.rgbd.RgbdSource` of ``src`` in format ``fmt`` (options as the readers')."""
    options = {k: v for k, v in options.items() if v is not None}
    if fmt == "tum":
        from ctem.io.importers.tum import read_tum as reader
    elif fmt == "7scenes":
        from ctem.io.importers.sevenscenes import read_sevenscenes as reader
    elif fmt == "folder":
        from ctem.io.importers.folder import read_folder as reader
    elif fmt == "rosbag":
        from ctem.io.importers.rosbag import read_rosbag as reader
    else:
        raise CtemError(f"unknown --format {fmt!r} (one of {', '.join(RGBD_FORMATS)})")
    import inspect

    allowed = set(inspect.signature(reader).parameters) - {"src"}
    extra = sorted(set(options) - allowed)
    if extra:
        flags = ", ".join("--" + e.replace("_", "-") for e in extra)
        raise CtemError(f"--format {fmt} does not take option(s) {flags}")
    return reader(src, **options)


def import_rgbd(
    src: Path | str,
    collection: Path | str,
    trial: str,
    fmt: str,
    *,
    classes: Path | str | None = None,
    overwrite: bool = False,
    **options: Any,
) -> Path:
    """Import the RGB-D recording ``src`` (format ``fmt``: tum, 7scenes, folder, rosbag) as trial ``trial`` of
    ``collection`` (created with ``classes`` or the default class map if absent). Returns the trial folder.

    ``options`` go to the format's reader (None values are dropped): ``calibration`` (all), ``max_dt`` and
    ``skip_unmatched`` (tum, folder, rosbag), ``rate`` (7scenes), ``mocap``, ``color_dir``, ``depth_dir``,
    ``frames_csv``, ``stamp_unit``, ``rigid_body`` (folder), ``color_topic``, ``depth_topic``, ``pose_topic``,
    ``camera_info_topic`` (rosbag).
    """
    from ctem.io.importers.destination import check_trial_id
    from ctem.io.importers.rgbd import write_rgbd_trial

    check_trial_id(trial)
    source = read_rgbd_source(src, fmt, **options)
    return write_rgbd_trial(source, collection, trial, classes, overwrite)


__all__ = ["RGBD_FORMATS", "import_rgbd", "read_rgbd_source"]
