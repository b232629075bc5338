"""Importers: real recordings and annotations into a ctem collection.

* :func:`import_rgbd` - an RGB-D recording with poses (TUM RGB-D, 7-Scenes, a generic folder with a mocap
  CSV and calibration file, ROS 1 / ROS 2 bags) becomes ``trials/<trial>/recording.h5`` plus the manifest
  ``trials/<trial>/import.json`` (where every frame came from);
* :func:`ctem.io.importers.annotations.import_annotations` - index PNGs, CVAT "Segmentation mask 1.1" or
  LabelMe polygons become ``trials/<trial>/annotations/<frame>.png``, through a class-map file;
* :func:`ctem.io.importers.images.import_images` - labelled image sets without depth (image + mask pairs,
  optionally tiled) become image-only trials (``images/`` + ``annotations/``).

RGB-D formats are a registry, like the segmentation models (:mod:`ctem.seg.models`): each reader lives in its own
module of this package and registers itself under its format name::

    @register_reader("tum")
    def read_tum(src, calibration=None, max_dt=0.02, skip_unmatched=False) -> RgbdSource: ...

Its keyword arguments are the options of :class:`ctem.io.importers.params.ImportRgbdParams` it takes. Adding a
format: one new module here, named in ``_MODULES``, and its options (if new) in ``ImportRgbdParams``.

Outputs appear complete or not at all; a new collection gets the default class map unless a class file
is given.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from ctem.errors import CtemError
from ctem.io.importers.destination import check_trial_id
from ctem.io.importers.params import ImportReport, ImportRgbdParams
from ctem.io.importers.rgbd import write_rgbd_trial

if TYPE_CHECKING:
    from ctem.io.importers.rgbd import RgbdSource

Reader = Callable[..., "RgbdSource"]
_READERS: dict[str, Reader] = {}

# One module per RGB-D format; importing it registers its reader. Add new reader modules here.
_MODULES: tuple[str, ...] = ("tum", "sevenscenes", "folder", "rosbag")


def register_reader(name: str) -> Callable[[Reader], Reader]:
    """Decorator: register ``reader(src, **options) -> RgbdSource`` as RGB-D format ``name``."""

    def deco(reader: Reader) -> Reader:
        if name in _READERS:
            raise ValueError(f"RGB-D format {name!r} registered twice")
        _READERS[name] = reader
        return reader

    return deco


def _load_all() -> None:
    for mod in _MODULES:
        importlib.import_module(f"{__name__}.{mod}")


def rgbd_formats() -> list[str]:
    """Registered RGB-D formats, in the order of their modules in ``_MODULES`` (others after them)."""
    _load_all()

    def rank(name: str) -> int:
        module = _READERS[name].__module__.rsplit(".", 1)[-1]
        return _MODULES.index(module) if module in _MODULES else len(_MODULES)

    return sorted(_READERS, key=rank)


def reader(fmt: str) -> Reader:
    """The reader of RGB-D format ``fmt``; an unknown format is a CtemError listing the known ones."""
    _load_all()
    try:
        return _READERS[fmt]
    except KeyError:
        raise CtemError(f"unknown RGB-D format {fmt!r}; known formats: {', '.join(rgbd_formats())}") from None


def read_rgbd_source(src: Path | str, params: ImportRgbdParams):
    """The :class:`ctem.io.importers.rgbd.RgbdSource` of ``src`` in format ``params.format``."""
    return reader(params.format)(src, **params.reader_options())


def import_rgbd(
    src: Path | str,
    collection: Path | str,
    trial: str,
    *,
    params: ImportRgbdParams,
    classes: Path | str | None = None,
    overwrite: bool = False,
) -> ImportReport:
    """Import the RGB-D recording ``src`` (format and reader options in ``params``) as trial ``trial`` of
    ``collection`` (created with ``classes`` or the default class map if absent)."""
    check_trial_id(trial)
    return write_rgbd_trial(read_rgbd_source(src, params), collection, trial, classes, overwrite, params=params)


__all__ = ["import_rgbd", "read_rgbd_source", "reader", "register_reader", "rgbd_formats"]
