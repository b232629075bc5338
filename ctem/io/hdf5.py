"""Writing HDF5 files so that a failing disk ends in an error message, not a crash.

HDF5 (1.14 and 2.0 alike) crashes the process (SIGSEGV) when a file whose write failed (no space left, an I/O
error) is closed, whether explicitly, when its object is collected or when the library shuts down. So a file
whose write failed is *abandoned*: it is never closed, a reference keeps it from being collected, its temporary
name is unlinked (the space comes back when the process ends), and the command line ends the process with
``os._exit`` after printing its error (:func:`abandoned_files`), skipping the library's shutdown.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

_ABANDONED: list[Any] = []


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


__all__ = ["abandon", "abandoned_files", "flush_then_close", "h5_writer"]
