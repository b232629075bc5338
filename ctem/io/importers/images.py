"""Labelled image sets without depth (image + mask pairs of any size) as image-only trials.

::

    SRC/images/NAME.(png|jpg|...)   colour images
    SRC/labels/NAME.png             index masks of the same size (values through ``class_map``, 255 = unlabelled)

become ``trials/<trial>/images/<frame>.png`` (RGB) and ``trials/<trial>/annotations/<frame>.png`` plus the
manifest ``import.json`` (source image, mask and crop of every frame). Frames are numbered in name order.

With ``tile = (h, w)`` every image is cut into crops of h x w: along each axis ``ceil(size / tile)`` crops
spread evenly from the first to the last pixel (neighbours overlap a little, none is cut short); an image
smaller than the tile along an axis is padded (black image, unlabelled mask). Crops with no labelled
pixel, or a labelled fraction below ``min_labelled``, are left out and listed in the manifest.
"""

from __future__ import annotations

import fnmatch
import logging
from pathlib import Path

import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.importers.annotations import ClassMapping, decode_index_png
from ctem.io.importers.destination import collection_classes, trial_destination, trial_id_from_name
from ctem.io.importers.folder import IMAGE_SUFFIXES
from ctem.io.importers.manifest import write_manifest
from ctem.io.importers.params import ImportImagesParams, ImportReport
from ctem.io.importers.rgbd import read_color_file
from ctem.io.labels import write_label, write_rgb
from ctem.io.layout import frame_name

log = logging.getLogger(__name__)


def tile_origins(size: int, tile: int) -> list[int]:
    """Start offsets of crops of length ``tile`` covering ``size`` pixels (one crop at 0 if it fits)."""
    if size <= tile:
        return [0]
    n = -(-size // tile)
    return [int(round(k * (size - tile) / (n - 1))) for k in range(n)]


def crop(arr: np.ndarray, x: int, y: int, w: int, h: int, fill: int) -> np.ndarray:
    """arr[y:y+h, x:x+w], padded with ``fill`` where the crop extends past the array."""
    out = np.full((h, w) + arr.shape[2:], fill, arr.dtype)
    part = arr[y : y + h, x : x + w]
    out[: part.shape[0], : part.shape[1]] = part
    return out


def import_images(
    src: Path | str,
    collection: Path | str,
    trial: str | None = None,
    *,
    params: ImportImagesParams | None = None,
    class_map: Path | str | None = None,
    classes: Path | str | None = None,
    overwrite: bool = False,
) -> ImportReport:
    """Import an image set as an image-only trial (``trial`` defaults to the name of ``src``); ``class_map``: the
    mapping of mask values to the collection's classes; ``classes``: the class map of a new collection."""
    p = params if params is not None else ImportImagesParams()
    images_dir, masks_dir, tile, min_labelled = p.images_dir, p.masks_dir, p.tile, p.min_labelled
    src = Path(src)
    if not src.is_dir():
        raise CtemError(f"{src}: no such folder")
    trial = trial or trial_id_from_name(src.resolve().name)
    cmap = collection_classes(collection, classes)
    mapping = ClassMapping.read(class_map) if class_map is not None else None
    if mapping is not None:
        mapping.check(cmap, str(collection))
    folder = src / images_dir
    if not folder.is_dir():
        raise CtemError(f"{folder}: no such folder (images of the set; images_dir)")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))
    if p.images_glob is not None:
        images = [i for i in images if fnmatch.fnmatchcase(i.name, p.images_glob)]
    if not images:
        raise CtemError(f"{folder}: no images" + (f" named {p.images_glob} (images_glob)" if p.images_glob else ""))
    stems = [p.name[: -len(p.suffix)] for p in images]
    dup = {s for s in stems if stems.count(s) > 1}
    if dup:
        raise CtemError(f"{folder}: several images named {sorted(dup)[0]!r} (different suffixes)")
    masks = [src / masks_dir / f"{s}.png" for s in stems]
    missing = [m for m in masks if not m.exists()]  # a pipe or folder is refused by name when read
    if missing:
        raise CtemError(f"{missing[0]}: file not found (mask of {images[stems.index(missing[0].stem)]}; "
                        f"{len(missing)} mask(s) missing)")
    frames, dropped = [], []
    with trial_destination(collection, trial, classes, overwrite) as out:
        (out / "images").mkdir()
        (out / "annotations").mkdir()
        k = 0
        for img_path, mask_path in track(list(zip(images, masks, strict=True)), f"import {trial}"):
            image = read_color_file(img_path)
            label = decode_index_png(mask_path, cmap, mapping)
            if label.shape != image.shape[:2]:
                raise CtemError(f"{mask_path}: mask is {label.shape[1]}x{label.shape[0]} (WxH) but its image "
                                f"{img_path} is {image.shape[1]}x{image.shape[0]}")
            H, W = label.shape
            th, tw = tile if tile is not None else (H, W)
            for y in tile_origins(H, th):
                for x in tile_origins(W, tw):
                    lab = crop(label, x, y, tw, th, cmap.ignore_index)
                    frac = float(np.mean(lab != cmap.ignore_index))
                    rect = [x, y, tw, th]
                    name = f"{images_dir}/{img_path.name}"
                    if frac == 0.0 or frac < min_labelled:
                        dropped.append({"name": f"{name} crop {rect}" if tile else name,
                                        "reason": f"labelled fraction {frac:.3f} (need > 0 and >= {min_labelled})"})
                        continue
                    write_rgb(out / "images" / f"{frame_name(k)}.png", crop(image, x, y, tw, th, 0))
                    write_label(out / "annotations" / f"{frame_name(k)}.png", lab)
                    frames.append({"frame": k, "stamp": None, "color": name, "depth": None,
                                   "mask": f"{masks_dir}/{mask_path.name}", "tile": rect if tile else None})
                    k += 1
        if not frames:
            raise CtemError(f"{src}: no image (or crop) has labelled pixels; nothing to import")
        if dropped:
            log.warning(f"{src}: {len(dropped)} image(s)/crop(s) without enough labelled pixels left out")
        options = {"images_dir": images_dir, "masks_dir": masks_dir, "min_labelled": min_labelled}
        if tile:
            options["tile"] = [tile[0], tile[1]]
        if class_map is not None:
            options["class_map"] = str(class_map)
        write_manifest(out, "images", "images", src, frames, options, dropped)
    return ImportReport(trial, len(frames), len(dropped), Path(collection) / "trials" / trial)
