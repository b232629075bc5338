"""Writing HDF5 files so that a failing disk ends in an error message, not a crash.

HDF5 (1.14 and 2.0 alike) crashes the process (SIGSEGV) when a file whose write failed (no space left, an I/O
error) is closed, whether explicitly, when its object is collected or when the library shuts down. So a file
whose write failed is *abandoned*: it is never closed, a reference keeps it from being collected, its temporary
name is unlinked (the space comes back when the process ends), and the command line ends the process with
``os._exit`` after printing its error (:func:`abandoned_files`), skipping the library's shutdown.

Reading a file from elsewhere, every dataset's declared shape, type and chunk size is checked before anything is
read or allocated (:func:`check_table`, :func:`check_frames`, :func:`check_attrs`): a file of a few kilobytes
may declare terabytes.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.inputs import MAX_ARRAY_BYTES

_ABANDONED: list[Any] = []

MAX_ATTRIBUTE_BYTES = 1024**2
"""Most bytes of one HDF5 attribute ctem reads (its calibration matrices and names need a few hundred)."""
MAX_CHUNK_BYTES = 64 * 1024**2
"""Most bytes of one chunk of a frame dataset beyond one frame (a reader of one frame decompresses its whole
chunk)."""


def abandon(f: Any, path: Path | None = None) -> None:
    """Never close ``f`` (an ``h5py.File`` whose write failed) nor anything open in it (its datasets: closing one
    flushes it, which crashes too): each gets one more HDF5 reference, so the Python objects may go while the
    library keeps them open; unlink ``path``, its temporary name."""
    import h5py

    with contextlib.suppress(Exception):
        for oid in h5py.h5f.get_obj_ids(f.id, types=h5py.h5f.OBJ_ALL):
            h5py.h5i.inc_ref(oid)
    _ABANDONED.append(f)
    if path is not None:
        with contextlib.suppress(OSError):
            os.unlink(path)


def abandoned_files() -> int:
    """How many files were abandoned: if any, the process must end with ``os._exit``."""
    return len(_ABANDONED)


@contextlib.contextmanager
def h5_writer(path: Path, **kwargs: Any) -> Iterator[Any]:
    """``h5py.File(path, "w", **kwargs)``, flushed and closed on success, closed on an error that is not the
    disk's; abandoned (see the module) when an ``OSError`` escapes or the final flush fails, and the error
    re-raised."""
    import h5py

    f = h5py.File(path, "w", **kwargs)
    try:
        yield f
    except (OSError, RuntimeError) as e:
        abandon(f, path)
        raise as_os_error(e, path) from None
    except BaseException:
        with contextlib.suppress(Exception):
            f.close()
        raise
    flush_then_close(f, path)  # the writes that can fail happen in the flush: a failed close crashes


def write_dataset(group: Any, name: str, data: Any, **kwargs: Any) -> Any:
    """``group.create_dataset(name, data=data, **kwargs)``, flushed at once, and returned.

    A chunked dataset's compressed chunks wait in its cache and get their place in the file when the dataset is
    flushed or closed, and h5py closes it when Python frees its last reference. That moment is not the program's
    to choose: a sampling profiler that holds a frame for a few milliseconds (Dask's workers run one) keeps the
    dataset open past the next write, its chunks land after the next dataset's, and the same data gives a file
    of other bytes. Flushing here ties the layout to the order of the writes, so the same input gives the same
    bytes wherever it runs."""
    ds = group.create_dataset(name, data=data, **kwargs)
    ds.flush()
    return ds


def as_os_error(e: Exception, path: Path | None = None) -> OSError:
    """An HDF5 failure (h5py raises ``OSError`` or ``RuntimeError``) as an ``OSError`` with the system's errno
    where HDF5's text gives one (``errno = 28``: no space left on device), else EIO."""
    m = re.search(r"errno = (\d+)", str(e))
    code = int(m.group(1)) if m else errno.EIO
    return OSError(code, os.strerror(code), str(path) if path is not None else None)


def flush_then_close(f: Any, path: Path | None = None) -> None:
    """Close ``f``, flushing it first: where the flush fails, abandon it and raise an ``OSError``."""
    try:
        f.flush()
    except (OSError, RuntimeError) as e:
        abandon(f, path)
        raise as_os_error(e, path) from None
    f.close()


def _declared(ds: Any) -> str:
    return f"declared shape {tuple(ds.shape)} {ds.dtype}"


def check_table(ds: Any, where: str, ndim: int | tuple[int, ...] = 1, columns: int | None = None) -> None:
    """Before a dataset is read whole: a numeric (or boolean) array of ``ndim`` dimensions (``columns`` wide when
    given) of at most :data:`ctem.io.inputs.MAX_ARRAY_BYTES`; else a CtemError naming ``where`` (file and
    dataset) and the declared shape."""
    dims = (ndim,) if isinstance(ndim, int) else ndim
    if ds.dtype.kind not in "fiub" or ds.ndim not in dims or (columns is not None and ds.shape[-1] != columns):
        want = f"{dims[0]}-dimensional" if len(dims) == 1 else f"{' or '.join(map(str, dims))}-dimensional"
        want += f" with {columns} columns" if columns is not None else ""
        raise CtemError(f"{where}: expected a {want} numeric array, {_declared(ds)}")
    nbytes = int(np.prod(ds.shape, dtype=object)) * ds.dtype.itemsize
    if nbytes > MAX_ARRAY_BYTES:
        raise CtemError(f"{where}: {_declared(ds)} ({nbytes / 1024**3:.1f} GiB) is more than the limit of "
                        f"{MAX_ARRAY_BYTES / 1024**3:.0f} GiB")


def check_frames(ds: Any, where: str, shape: tuple[int, ...], dtype: Any) -> None:
    """Before a frame of a frame dataset is read: its declared ``shape`` (n, H, W[, 3]) and ``dtype`` as the
    recording's frame size and count say, and chunks of at most one frame or :data:`MAX_CHUNK_BYTES`."""
    if tuple(ds.shape) != tuple(shape) or ds.dtype != np.dtype(dtype):
        raise CtemError(f"{where}: expected {tuple(shape)} {np.dtype(dtype)}, {_declared(ds)}")
    if ds.chunks is not None:
        chunk = int(np.prod(ds.chunks, dtype=object)) * ds.dtype.itemsize
        frame = int(np.prod(shape[1:], dtype=object)) * ds.dtype.itemsize
        if chunk > max(frame, MAX_CHUNK_BYTES):
            raise CtemError(f"{where}: chunks of {tuple(ds.chunks)} ({chunk / 1024**2:.0f} MiB) are more than one "
                            f"frame and the limit of {MAX_CHUNK_BYTES // 1024**2} MiB ({_declared(ds)})")


def check_local(f: Any, name: str, where: str) -> None:
    """Before ``f[name]`` is read: no link on its path leads to another file (an external link), and a dataset
    keeps its data in this file (no external raw storage, no virtual dataset mapping other files): a hostile file
    could otherwise make ctem read ``/dev/zero``, a named pipe or a file outside the input."""
    import h5py

    parts = name.strip("/").split("/")
    for k in range(1, len(parts) + 1):
        sub = "/".join(parts[:k])
        link = f.get(sub, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            raise CtemError(f"{where}: /{sub} is a link to another file ({link.filename}); ctem reads data from the "
                            "recording itself only")
    obj = f.get(name)
    if isinstance(obj, h5py.Dataset) and (obj.external or obj.is_virtual):
        raise CtemError(f"{where}: /{name} keeps its data outside the file (external storage or a virtual "
                        "dataset); ctem reads data from the recording itself only")


def check_attrs(obj: Any, where: str) -> None:
    """Before the attributes of ``obj`` (a group or dataset) are read: each at most :data:`MAX_ATTRIBUTE_BYTES`."""
    for name in obj.attrs:
        try:
            size = obj.attrs.get_id(name).get_storage_size()
        except (OSError, RuntimeError, KeyError) as e:
            raise CtemError(f"{where}: attribute {name} cannot be read (corrupt?): {e}") from None
        if size > MAX_ATTRIBUTE_BYTES:
            raise CtemError(f"{where}: attribute {name} declares {size} bytes, more than the limit of "
                            f"{MAX_ATTRIBUTE_BYTES // 1024**2} MiB")


__all__ = ["MAX_ATTRIBUTE_BYTES", "MAX_CHUNK_BYTES", "abandon", "abandoned_files", "check_attrs", "check_frames",
           "check_local", "check_table", "flush_then_close", "h5_writer"]
