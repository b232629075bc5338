"""HDF5 pack of one split (``DATASET/pack/<split>.h5``) for fast loading: one file instead of many PNGs.

Layout::

    /                attrs: the pack metadata as JSON text in attribute "meta" (schema "pack")
    /image           (N, H, W, 3) uint8 RGB, chunk = one sample, gzip (lossless)
    /annotation      (N, H, W) uint8 label used for training / evaluation (255 = ignore), chunk = one sample
    /stem            (N,) UTF-8 strings, the samples' stems in splits.json order

A pack needs one image size per split. It holds the same pixels as ``img_dir/<split>`` and
``ann_dir/<split>`` (``ctem validate`` checks that).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import atomic_file
from ctem.io.hdf5 import h5_writer, write_dataset
from ctem.io.schema import dumps, validate

SCHEMA = "pack"
FORMAT = "ctem-pack"
_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def write_pack(
    path: Path | str,
    split: str,
    stems: Sequence[str],
    samples: Iterable[tuple[np.ndarray, np.ndarray]],
    classes: Sequence[str],
    ignore_index: int,
) -> None:
    """Write a pack of the ``stems``; ``samples`` yields their ((H, W, 3) uint8 image, (H, W) uint8 annotation)
    in the same order (read one at a time, so a pack may exceed memory)."""
    path = Path(path)
    if not stems:
        raise CtemError(f"{path}: split {split} has no samples to pack")
    it = iter(samples)
    first = next(it)
    h, w = first[0].shape[:2]
    meta = {"format": FORMAT, "version": 1, "split": split, "num_samples": len(stems), "height": int(h),
            "width": int(w), "ignore_index": int(ignore_index), "classes": list(classes)}
    validate(meta, SCHEMA, str(path))
    with atomic_file(path) as tmp, h5_writer(tmp, track_order=True) as f:
        f.attrs["meta"] = dumps(meta)
        di = f.create_dataset("image", (len(stems), h, w, 3), np.uint8, chunks=(1, h, w, 3), **_COMPRESSION)
        da = f.create_dataset("annotation", (len(stems), h, w), np.uint8, chunks=(1, h, w), **_COMPRESSION)
        i = -1
        for i, (im, an) in enumerate(itertools.chain([first], it)):
            if i >= len(stems):
                raise CtemError(f"{path}: more samples than the {len(stems)} stems")
            if im.shape != (h, w, 3) or an.shape != (h, w):
                raise CtemError(f"{path}: sample {stems[i]}: size {im.shape[1]}x{im.shape[0]} differs from "
                                f"{w}x{h}; a pack needs one image size per split")
            di[i] = im
            da[i] = an
        if i + 1 != len(stems):
            raise CtemError(f"{path}: {i + 1} samples for {len(stems)} stems")
        write_dataset(f, "stem", np.array([s.encode() for s in stems], dtype=h5py.string_dtype()))


class PackedSplit:
    """Lazy reader of a pack: ``len(pack)``, ``pack[i] -> (image, annotation)``, ``pack.stems``, ``pack.meta``."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise CtemError(f"{self.path}: pack not found")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise CtemError(f"{self.path}: not a readable HDF5 pack ({e})") from None
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

    def _open(self) -> None:
        raw = self._f.attrs.get("meta")
        if raw is None:
            raise CtemError(f"{self.path}: not a ctem pack (no meta attribute)")
        try:
            meta: dict[str, Any] = json.loads(raw)
        except json.JSONDecodeError as e:
            raise CtemError(f"{self.path}: attribute meta is not JSON ({e.msg})") from None
        validate(meta, SCHEMA, f"{self.path}: attribute meta")
        self.meta = meta
        n, h, w = meta["num_samples"], meta["height"], meta["width"]
        for name, shape in (("image", (n, h, w, 3)), ("annotation", (n, h, w)), ("stem", (n,))):
            ds = self._f.get(name)
            if not isinstance(ds, h5py.Dataset) or ds.shape != shape:
                got = None if not isinstance(ds, h5py.Dataset) else ds.shape
                raise CtemError(f"{self.path}: dataset /{name}: expected shape {shape}, got {got}")
        self.stems = [s.decode() if isinstance(s, bytes) else str(s) for s in self._f["stem"][()]]

    def __len__(self) -> int:
        return int(self.meta["num_samples"])

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if not 0 <= int(i) < len(self):
            raise CtemError(f"{self.path}: sample {i} out of range (0..{len(self) - 1})")
        return self._f["image"][int(i)], self._f["annotation"][int(i)]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> PackedSplit:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
