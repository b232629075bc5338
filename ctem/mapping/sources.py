"""Where a map's per-pixel classes come from, checked before anything is fused (files from elsewhere are hostile:
shapes, types and the class map are checked before a frame is decoded).

* ``labels``: ``trials/<t>/labels/<frame>.png`` with ``confidence/<frame>.png``: each pixel votes with its
  confidence (0-1);
* ``ground_truth``: ``trials/<t>/ground_truth/<frame>.png``, weight 1;
* ``predictions``: the ``maps.h5`` of ``ctem predict-properties`` run on the collection: group ``<trial>/<frame>``,
  dataset ``class`` (H, W) uint8, the network's arg-max channel (= class id: a network's class ids are 0..K-1),
  weight 1 (the file keeps no probabilities); its attribute ``classes`` must be the collection's class names.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label
from ctem.io.layout import Trial, frame_index, frame_name

MAPS_FILE = "maps.h5"


def channel_lut(classes: ClassMap) -> np.ndarray:
    """(256,) uint8: class id -> its channel (position in ``classes.ids``), 255 for the ignore index and unused ids."""
    lut = np.full(256, 255, np.uint8)
    for i, c in enumerate(classes.ids):
        lut[c] = i
    return lut


def predictions_file(path: Path) -> Path:
    """The ``maps.h5`` of a predict-properties output folder (or the file itself)."""
    path = Path(path)
    return path / MAPS_FILE if path.is_dir() else path


def _open_maps(path: Path) -> h5py.File:
    if not path.is_file():
        raise CtemError(f"{path}: predictions not found (the maps.h5 of ctem predict-properties)")
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise CtemError(f"{path}: not a readable HDF5 file of predictions (corrupt or truncated?): {e}") from None


def check_predictions_classes(path: Path, classes: ClassMap) -> None:
    """The predictions' class map must be the collection's (attribute ``classes``)."""
    with _open_maps(path) as f:
        names = f.attrs.get("classes")
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in np.atleast_1d(names)] \
            if names is not None else None
        if names != classes.names:
            raise CtemError(f"{path}: attribute classes: the predictions are for classes {names}, the collection "
                            f"has {classes.names} (predictions of another class map)")


def source_frames(trial: Trial, source: str, shape: tuple[int, int], num_frames: int,
                  maps: Path | None = None) -> list[int]:
    """The frames of ``trial`` that ``source`` labels (sorted), checked: every propagated label has its
    confidence PNG; every prediction is an (H, W) uint8 ``class`` dataset of a frame of the recording."""
    if source in ("labels", "ground_truth"):
        if not trial.folder(source).is_dir():
            raise CtemError(f"trial {trial.id}: no {source}/ folder ({trial.folder(source)})")
        frames = trial.frames_in(source)
        if source == "labels":
            for i in frames:
                p = trial.frame_path("confidence", i)
                if not p.is_file():
                    raise CtemError(f"{p}: frame {frame_name(i)} of labels/ has no confidence PNG")
    elif source == "predictions":
        if maps is None:
            raise CtemError("predictions: no file given")
        H, W = shape
        with _open_maps(maps) as f:
            g = f.get(trial.id)
            if not isinstance(g, h5py.Group):
                raise CtemError(f"{maps}: no predictions of trial {trial.id} (group /{trial.id})")
            frames = []
            for name in g:
                try:
                    i = frame_index(name)
                except CtemError:
                    raise CtemError(f"{maps}: /{trial.id}/{name}: not a frame name (6 digits)") from None
                ds = g[name].get("class") if isinstance(g[name], h5py.Group) else None
                where = f"{maps}: /{trial.id}/{name}/class"
                if not isinstance(ds, h5py.Dataset):
                    raise CtemError(f"{where}: missing")
                if ds.shape != (H, W) or ds.dtype != np.uint8:
                    raise CtemError(f"{where}: frame {name}: expected ({H}, {W}) uint8 like the recording's frames, "
                                    f"got {ds.shape} {ds.dtype} (predictions of another size)")
                frames.append(i)
            frames.sort()
    else:
        raise CtemError(f"unknown source {source!r}")
    bad = [i for i in frames if not 0 <= i < num_frames]
    if bad:
        raise CtemError(f"trial {trial.id}: {source} frame {frame_name(bad[0])} is not a frame of its recording "
                        f"(0..{num_frames - 1})")
    if not frames:
        raise CtemError(f"trial {trial.id}: no frames in {source}")
    return frames


class FrameReader:
    """Reads one frame's class channels (H, W) uint8 (255 = unlabelled) and weights (H, W) float or None."""

    def __init__(self, trial: Trial, source: str, classes: ClassMap, shape: tuple[int, int],
                 maps: Path | None = None) -> None:
        self.trial, self.source, self.classes, self.shape = trial, source, classes, tuple(shape)
        self.lut = channel_lut(classes)
        self.maps = maps
        self._f = _open_maps(maps) if source == "predictions" else None

    def close(self) -> None:
        if self._f is not None:
            self._f.close()

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def read(self, frame: int) -> tuple[np.ndarray, np.ndarray | None]:
        if self.source == "predictions":
            where = f"{self.maps}: /{self.trial.id}/{frame_name(frame)}/class"
            try:
                cls = np.asarray(self._f[f"{self.trial.id}/{frame_name(frame)}/class"][()])
            except (OSError, KeyError, RuntimeError) as e:
                raise CtemError(f"{where}: cannot be read (corrupt?): {e}") from None
            k = self.classes.num_classes
            if cls.shape != self.shape or cls.dtype != np.uint8:
                raise CtemError(f"{where}: expected {self.shape} uint8, got {cls.shape} {cls.dtype}")
            if (cls >= k).any():
                raise CtemError(f"{where}: frame {frame_name(frame)}: class {int(cls.max())} outside the "
                                f"{k} classes of the class map")
            return cls, None
        label = read_label(self.trial.frame_path(self.source, frame), shape=self.shape, classes=self.classes)
        weight = None
        if self.source == "labels":
            conf = read_label(self.trial.frame_path("confidence", frame), shape=self.shape)
            weight = conf.astype(np.float32) / np.float32(255.0)
        return self.lut[label], weight


__all__ = ["FrameReader", "MAPS_FILE", "channel_lut", "check_predictions_classes", "predictions_file",
           "source_frames"]
