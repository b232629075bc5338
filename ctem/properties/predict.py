"""``ctem predict-properties``: dense maps of the mean and standard deviation of N and phi (eq. 7-9 with the
corrected variance) from a segmentation network's class probabilities and ``properties.json``.

Input: a dataset (``ctem build-splits`` layout: ``img_dir/<split>/*.png``) or a collection (frames of the
trials' recordings). Output folder ``OUT``:

* ``maps.h5``: one group per image (``<split>/<stem>`` or ``<trial>/<frame>``) with (H, W) float32 datasets
  ``N_mean``, ``N_std``, ``phi_mean``, ``phi_std`` (deg) and ``class`` (uint8 arg-max class); root attributes
  name the checkpoint, the properties file and the definitions;
* ``pictures/<name>.png``: Fig. 13-style panels for up to ``pictures`` images, evenly spaced.

With ``params.cluster`` (or ``CTEM_CLUSTER``) the images go to a Dask cluster in chunks of
:data:`CLUSTER_CHUNK_IMAGES`, one task each; a worker reads its own images (the items are paths and frame
indices) and writes its maps to a file of its own in the temporary output, copied into ``maps.h5`` in order by
this process: the files are those of a local run.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap
from ctem.io.hdf5 import h5_writer, write_dataset
from ctem.io.labels import read_rgb
from ctem.io.layout import Collection, frame_name
from ctem.io.recording import Recording
from ctem.parallel import Task, resolve_cluster, run_tasks
from ctem.properties.mixture import mixture
from ctem.properties.network import class_probabilities, load_network
from ctem.properties.params import PredictParams
from ctem.properties.plots import plot_property_maps
from ctem.properties.routes import PROPERTIES
from ctem.properties.table import PropertyTable, load_properties
from ctem.stage import Report

log = logging.getLogger(__name__)

MAPS_FILE = "maps.h5"
PICTURES = "pictures"
MAP_NAMES = tuple(f"{prop}_{stat}" for prop in PROPERTIES for stat in ("mean", "std"))
"""The maps of every image: ``N_mean``, ``N_std``, ``phi_mean``, ``phi_std``."""
CLUSTER_CHUNK_IMAGES = 64
"""Images per task on a Dask cluster."""
CHUNKS = ".chunks"
"""The folder, inside the temporary output, of the tasks' maps until they are copied into ``maps.h5``."""


def property_maps(probabilities: np.ndarray, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """(H, W, K) probabilities and per-class arrays (K,) -> {N_mean, N_std, phi_mean, phi_std} (H, W) float64."""
    out = {}
    for prop in PROPERTIES:
        out[f"{prop}_mean"], out[f"{prop}_std"] = mixture(probabilities, arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"])
    return out


@dataclass(frozen=True)
class ImageSource:
    """Where one image is: a PNG (``frame`` None) or frame ``frame`` of a recording. Picklable, so that a cluster
    worker reads its own inputs; calling it reads the (H, W, 3) uint8 RGB image."""

    path: str
    frame: int | None = None

    def __call__(self) -> np.ndarray:
        if self.frame is None:
            return read_rgb(Path(self.path))
        with Recording(Path(self.path)) as r:
            return r.color(self.frame)


def _source_items(source: Path, trials: list[str] | None, splits: list[str] | None, every: int):
    """(classes, [(name, ImageSource)]) for a dataset or a collection."""
    if (source / "trials").is_dir():
        coll = Collection.open(source)
        items: list[tuple[str, ImageSource]] = []
        for trial in coll.recorded_trials(trials, stage="predict-properties"):
            with Recording(trial.recording_path) as rec:
                n = rec.num_frames
            for k in range(0, n, every):
                items.append((f"{trial.id}/{frame_name(k)}", ImageSource(str(trial.recording_path), k)))
        return coll.classes, items
    if (source / "img_dir").is_dir() and (source / "classes.json").is_file():
        classes = ClassMap.load(source / "classes.json")
        items = []
        names = splits or sorted(p.name for p in (source / "img_dir").iterdir() if p.is_dir())
        for split in names:
            folder = source / "img_dir" / split
            if not folder.is_dir():
                raise CtemError(f"{source}: no split {split!r} in img_dir/")
            for k, p in enumerate(sorted(folder.glob("*.png"))):
                if k % every == 0:
                    items.append((f"{split}/{p.stem}", ImageSource(str(p))))
        return classes, items
    raise CtemError(f"{source}: neither a collection (trials/, classes.json) nor a dataset (img_dir/, classes.json)")


def iter_predictions(
    model, ckpt: dict, items, arrays: dict[str, np.ndarray], device: str = "cpu"
) -> Iterator[tuple[str, np.ndarray, np.ndarray, dict[str, np.ndarray]]]:
    """Yield (name, image, probabilities (H, W, K), maps) per item."""
    size = ckpt.get("size")
    for name, load in items:
        image = load()
        prob = class_probabilities(model, image, tuple(size) if size else None, device)
        yield name, image, prob, property_maps(prob, arrays)


@dataclass
class PredictReport(Report):
    """What ``ctem predict-properties`` wrote: how many images, and the mean of every map over all pixels."""

    images: int
    out: str
    N_mean: float
    N_std: float
    phi_mean: float
    phi_std: float


def predict_properties(
    source: Path | str,
    checkpoint: Path | str,
    properties: Path | str,
    out: Path | str,
    *,
    params: PredictParams | None = None,
    trials: list[str] | None = None,
    splits: list[str] | None = None,
    overwrite: bool = False,
) -> PredictReport:
    """Write dense property maps (see module doc); returns a summary (images, mean maps per property)."""
    p = params if params is not None else PredictParams()
    source = Path(source)
    classes, items = _source_items(source, trials, splits, p.every)
    if not items:
        raise CtemError(f"{source}: no images to predict")
    table: PropertyTable = load_properties(properties, classes)
    arrays = table.arrays(classes, str(properties))
    cluster = resolve_cluster(p.cluster)
    # on a cluster the workers load the network (on their device); here it is only checked against the classes
    model, ckpt = load_network(checkpoint, classes, "cpu" if cluster is not None else p.device)
    show = set(np.unique(np.linspace(0, len(items) - 1, min(p.pictures, len(items))).round().astype(int)).tolist()) \
        if p.pictures else set()
    out = Path(out)
    sums = dict.fromkeys(MAP_NAMES, 0.0)
    pixels = 0
    with atomic_dir(out, overwrite) as tmp:
        with h5_writer(tmp / MAPS_FILE) as f:
            f.attrs["checkpoint"] = str(checkpoint)
            f.attrs["properties"] = str(properties)
            f.attrs["classes"] = classes.names
            f.attrs["definitions"] = (
                "per pixel: mean = sum_i p_i mu_i, variance = sum_i p_i (mu_i^2 + sigma_i^2) - mean^2 "
                "(law of total variance; the paper's eq. 9 with its typo corrected); phi in degrees"
            )
            if cluster is None:
                for i, (name, image, prob, maps) in enumerate(
                    track(iter_predictions(model, ckpt, items, arrays, p.device), "property maps", total=len(items))
                ):
                    _write_maps(f.create_group(name), name, prob, maps, sums)
                    pixels += prob.shape[0] * prob.shape[1]
                    if i in show:
                        _picture(tmp, name, image, maps)
            else:
                pixels = _predict_on_cluster(f, tmp, cluster, str(checkpoint), classes, arrays, p.device, items,
                                             show, sums)
    log.info(f"wrote property maps of {len(items)} image(s) to {out}")
    return PredictReport(len(items), str(out), **{k: v / pixels for k, v in sums.items()})


def _picture(folder: Path, name: str, image: np.ndarray, maps: dict[str, np.ndarray]) -> None:
    plot_property_maps(image, maps, folder / PICTURES / f"{name.replace('/', '_')}.png",
                       title=f"{name}: terrain properties predicted from sight (Fig. 13)")


def _predict_chunk(checkpoint: str, classes: ClassMap, arrays: dict[str, np.ndarray], device: str,
                   items: list[tuple[str, ImageSource]], show: list[int], folder: str, chunk: str,
                   threads: int) -> list[tuple[str, dict[str, float], int]]:
    """A cluster task: the maps of ``items`` into the HDF5 file ``chunk`` (groups in item order, datasets as in
    ``maps.h5``), the pictures of the items at the positions ``show`` into ``folder``; per item its name, the
    sum of each map and its pixel count."""
    model, ckpt = load_network(checkpoint, classes, device, threads)
    done = []
    with h5_writer(Path(chunk)) as f:
        for i, (name, image, prob, maps) in enumerate(iter_predictions(model, ckpt, items, arrays, device)):
            sums = dict.fromkeys(MAP_NAMES, 0.0)
            _write_maps(f.create_group(name), name, prob, maps, sums)
            done.append((name, sums, prob.shape[0] * prob.shape[1]))
            if i in show:
                _picture(Path(folder), name, image, maps)
    return done


def _predict_on_cluster(f: h5py.File, tmp: Path, cluster, checkpoint: str, classes: ClassMap,
                        arrays: dict[str, np.ndarray], device: str, items: list[tuple[str, ImageSource]],
                        show: set[int], sums: dict[str, float]) -> int:
    """One task per :data:`CLUSTER_CHUNK_IMAGES` images; each writes its maps to a file of its own in ``tmp``,
    copied here into ``f`` in item order (so ``maps.h5`` holds the bytes of a local run) and removed. The
    workers use this process's torch thread count (capped by their cores). Returns the pixels predicted."""
    import torch

    chunks = tmp / CHUNKS
    chunks.mkdir()
    n = CLUSTER_CHUNK_IMAGES
    gpu = {"GPU": 1} if device.startswith("cuda") else None
    tasks = []
    for a in range(0, len(items), n):
        part = items[a:a + n]
        tasks.append(Task(f"images {part[0][0]} to {part[-1][0]}",
                          (checkpoint, classes, arrays, device, part, [i - a for i in sorted(show) if a <= i < a + n],
                           str(tmp), str(chunks / f"{a:09d}.h5"), torch.get_num_threads()),
                          weight=len(part), resources=gpu))
    pixels = 0
    for task, done in zip(tasks, run_tasks(_predict_chunk, tasks, cluster=cluster, description="property maps",
                                           shared=[tmp]), strict=True):
        chunk = Path(task.args[7])
        with h5py.File(chunk, "r") as c:
            for name, image_sums, image_pixels in done:
                src, dst = c[name], f.create_group(name)
                for key in (*MAP_NAMES, "class"):
                    write_dataset(dst, key, src[key][()], compression="gzip", compression_opts=1)
                for k, v in image_sums.items():
                    sums[k] += v
                pixels += image_pixels
        chunk.unlink()
    chunks.rmdir()
    return pixels


def _write_maps(g: h5py.Group, name: str, prob: np.ndarray, maps: dict[str, np.ndarray], sums: dict[str, float]):
    """One image's maps into group ``g`` (float32) and the arg-max class; add each map's sum to ``sums``."""
    for k, v in maps.items():
        if not np.isfinite(v).all():
            raise CtemError(f"{name}: non-finite {k} in the property map")
        write_dataset(g, k, v.astype(np.float32), compression="gzip", compression_opts=1)
        sums[k] += float(v.sum())
    write_dataset(g, "class", prob.argmax(-1).astype(np.uint8), compression="gzip", compression_opts=1)


__all__ = ["CLUSTER_CHUNK_IMAGES", "MAPS_FILE", "MAP_NAMES", "PICTURES", "ImageSource", "PredictReport",
           "iter_predictions", "predict_properties", "property_maps"]
