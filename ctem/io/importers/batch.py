"""Many sources at once: ``ctem import-rgbd --manifest FILE`` and ``ctem import-images --manifest FILE``.

The manifest of sources is a CSV file with a header row; blank rows and rows starting with ``#`` are skipped:

* RGB-D recordings (:func:`import_rgbd_manifest`): columns ``trial,source,format`` - the trial id to create,
  the recording (folder or bag) and its format (``tum``, ``7scenes``, ``folder``, ``rosbag``). The format
  column may be left out, or a cell left empty, where a default format is given; the reader options given
  apply to every row (each must be an option of the row's format).
* labelled image sets (:func:`import_images_manifest`): columns ``trial,source[,images_glob]`` - the trial id
  (empty: the folder name of the source), the image-set folder and, optionally, the pattern of the file names
  that make the trial (several trials from one folder: the panoramas of a group of sols each); an empty cell
  takes the ``images_glob`` option.

A relative source is taken relative to the manifest's folder (and recorded as that absolute path). Every
source is one task of :func:`ctem.parallel.run_tasks`: in this process, in a local process pool (``workers``) or
on a Dask cluster (``cluster``), whose workers must see the collection's folder. Each task imports its source
exactly as a single import does (same bytes) into a temporary folder inside ``COLLECTION/trials/``; only when
every task has finished are the trials renamed into place, so a failed run (a bad source, a killed worker)
leaves the collection as it was. A collection that does not exist yet is built under a temporary name and
renamed into place at the end.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ctem.errors import CtemError
from ctem.io.atomic import OutputExists, clean_stale, os_error_message, rename_noreplace, temp_sibling
from ctem.io.importers import import_rgbd
from ctem.io.importers.destination import check_trial_id, collection_classes, trial_id_from_name
from ctem.io.importers.images import import_images
from ctem.io.importers.params import ImportImagesParams, ImportReport, ImportRgbdParams
from ctem.io.layout import Collection
from ctem.parallel import Task, run_tasks
from ctem.stage import ParamError, Report, check_value, field_of, not_in_json

RGBD_COLUMNS = ("trial", "source", "format")
IMAGES_COLUMNS = ("trial", "source", "images_glob")
STAGING_TAG = "import-batch"


@dataclass(frozen=True)
class ManifestRow:
    """One source of a manifest: its line in the file, the trial id, the source path and (RGB-D) its format."""

    line: int
    trial: str
    source: Path
    format: str | None = None
    images_glob: str | None = None  #: image sets: the row's file-name pattern (empty cell: the option's)


@dataclass
class BatchImportReport(Report):
    """What a manifest import wrote: one :class:`ImportReport` per source, in the manifest's order."""

    manifest: str
    trials: list[ImportReport]
    path: Path = not_in_json()


# --- the manifest ------------------------------------------------------------------------------------------
def read_manifest_csv(path: Path | str, columns: tuple[str, ...], required: tuple[str, ...],
                      default_format: str | None = None) -> list[ManifestRow]:
    """The rows of the manifest ``path`` (columns ``columns``, of which ``required`` must be in the header); a bad
    row is a one-line CtemError naming the file and its line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CtemError(f"{path}: manifest not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CtemError(f"{path}: cannot read the manifest ({e})") from None
    base = path.parent.absolute()
    reader = csv.reader(text.splitlines())
    header: list[str] | None = None
    rows: list[ManifestRow] = []
    seen: dict[str, int] = {}
    try:
        for cells in reader:
            line = reader.line_num
            cells = [c.strip() for c in cells]
            if not any(cells) or cells[0].startswith("#"):
                continue
            where = f"{path}, line {line}"
            if header is None:
                header = [c.lower() for c in cells]
                unknown = [c for c in header if c not in columns]
                if unknown:
                    raise CtemError(f"{where}: unknown column {unknown[0]!r} in the header (columns: "
                                    f"{','.join(columns)})")
                dup = [c for c in header if header.count(c) > 1]
                if dup:
                    raise CtemError(f"{where}: column {dup[0]!r} appears twice in the header")
                missing = [c for c in required if c not in header]
                if missing:
                    raise CtemError(f"{where}: the header has no column {missing[0]!r} (it must name "
                                    f"{','.join(required)}; got {','.join(cells)})")
                continue
            if len(cells) != len(header):
                raise CtemError(f"{where}: {len(cells)} cell(s), the header has {len(header)} ({','.join(header)})")
            row = dict(zip(header, cells, strict=True))
            source = row["source"]
            if not source:
                raise CtemError(f"{where}: the source is empty")
            src = Path(source).expanduser()
            if not src.is_absolute():
                src = base / src
            if not src.exists():
                raise CtemError(f"{where}: source {src}: no such file or folder")
            trial = row.get("trial", "")
            if not trial:
                if "trial" in required:
                    raise CtemError(f"{where}: the trial id is empty")
                trial = trial_id_from_name(src.resolve().name)
            try:
                check_trial_id(trial)
            except CtemError as e:
                raise CtemError(f"{where}: {e}") from None
            if trial in seen:
                raise CtemError(f"{where}: trial {trial!r} is also on line {seen[trial]}; every trial once")
            seen[trial] = line
            fmt = None
            if "format" in columns:
                fmt = row.get("format", "") or default_format
                if not fmt:
                    raise CtemError(f"{where}: the format is empty and no default format was given")
            rows.append(ManifestRow(line, trial, src, fmt, row.get("images_glob") or None))
    except csv.Error as e:
        raise CtemError(f"{path}, line {reader.line_num}: not valid CSV ({e})") from None
    if header is None:
        raise CtemError(f"{path}: the manifest is empty (a header {','.join(columns)} and one row per source)")
    if not rows:
        raise CtemError(f"{path}: the manifest lists no source (only its header)")
    return rows


def _row_error(manifest: Path, row: ManifestRow, message: str) -> CtemError:
    return CtemError(f"{manifest}, line {row.line} (trial {row.trial}): {message}")


# --- the tasks ---------------------------------------------------------------------------------------------
def _import_task(kind: str, src: str, staging: str, trial: str, params: Any, class_map: str | None,
                 classes_file: str) -> ImportReport:
    """In a worker: import ``src`` as trial ``trial`` of a new collection ``staging`` (its class map:
    ``classes_file``), exactly as a single import does."""
    if kind == "rgbd":
        return import_rgbd(src, staging, trial, params=params, classes=classes_file)

    return import_images(src, staging, trial, params=params, class_map=class_map, classes=classes_file)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


def _run_batch(kind: str, manifest: Path, rows: list[ManifestRow], params: list[Any], collection: Path | str, *,
               workers: int, cluster: Any, class_map: Path | str | None, classes: Path | str | None,
               overwrite: bool) -> BatchImportReport:
    root = Path(collection)
    cmap = collection_classes(root, classes)
    new = not root.exists()
    if new:
        if root.is_symlink():
            raise CtemError(f"{root}: a broken link stands where the collection should be")
        clean_stale(root)
        base = temp_sibling(root)
    else:
        Collection.open(root)
        base = root
    trials_dir = base / "trials"
    if not new:
        for row in rows:
            final = trials_dir / row.trial
            if (final.exists() or final.is_symlink()) and not overwrite:
                raise _row_error(manifest, row, f"{final} already exists; pass --overwrite to replace it (its "
                                                "recording and every label folder)")
    staging: Path | None = None
    try:
        try:
            if new:
                root.parent.mkdir(parents=True, exist_ok=True)
                base.mkdir()
                cmap.save(base / "classes.json")
                trials_dir.mkdir()
            else:
                clean_stale(trials_dir / STAGING_TAG, tag=STAGING_TAG)
            staging = temp_sibling(trials_dir / STAGING_TAG, tag=STAGING_TAG).absolute()
            staging.mkdir()
        except OSError as e:
            raise CtemError(os_error_message(e)) from None
        classes_file = str((base / "classes.json").absolute())
        cmap_text = None if class_map is None else str(class_map)
        tasks = [Task(f"trial {row.trial} ({row.source})",
                      (kind, str(row.source), str(staging / str(i)), row.trial, p, cmap_text, classes_file))
                 for i, (row, p) in enumerate(zip(rows, params, strict=True))]
        reports = list(run_tasks(_import_task, tasks, workers=workers, cluster=cluster,
                                 description=f"import {len(rows)} source(s)", shared=[staging]))
        _commit(rows, staging, trials_dir, overwrite)
        _remove(staging)
        staging = None
        if new:
            rename_noreplace(base, root)
    except OSError as e:
        raise CtemError(os_error_message(e)) from None
    finally:
        if staging is not None:
            _remove(staging)
        if new and base.exists():
            _remove(base)
    out = [dataclasses.replace(r, path=root / "trials" / r.trial) for r in reports]
    return BatchImportReport(str(manifest), out, root)


def _commit(rows: list[ManifestRow], staging: Path, trials_dir: Path, overwrite: bool) -> None:
    """Rename every built trial into ``trials_dir`` (old trials moved aside first when ``overwrite``); on any
    failure undo what was renamed, so the collection stays as it was."""
    aside_dir = staging / "replaced"
    moved: list[tuple[Path, Path]] = []
    placed: list[Path] = []
    try:
        for i, row in enumerate(rows):
            built = staging / str(i) / "trials" / row.trial
            final = trials_dir / row.trial
            if final.exists() or final.is_symlink():
                if not overwrite:
                    raise OutputExists(final, appeared=True)
                aside_dir.mkdir(exist_ok=True)
                aside = aside_dir / row.trial
                os.rename(final, aside)
                moved.append((final, aside))
            rename_noreplace(built, final)
            placed.append(final)
    except BaseException:
        for final in reversed(placed):
            _remove(final)
        for final, aside in reversed(moved):
            os.rename(aside, final)
        raise


# --- the stages --------------------------------------------------------------------------------------------
def import_rgbd_manifest(
    manifest: Path | str,
    collection: Path | str,
    *,
    options: Mapping[str, Any] | None = None,
    classes: Path | str | None = None,
    overwrite: bool = False,
) -> BatchImportReport:
    """Import every RGB-D recording of ``manifest`` (columns ``trial,source,format``) into ``collection``.

    ``options``: keyword arguments of :class:`ImportRgbdParams` for every row (reader options, ``workers``,
    ``cluster``); its ``format``, if given, is the format of rows that name none.
    """
    manifest = Path(manifest)
    opts = dict(options or {})
    default_format = opts.pop("format", None)
    for name, value in opts.items():  # the options shared by every row: checked once, by name
        check_value(name, value, dict(field_of(ImportRgbdParams, name).metadata))
    rows = read_manifest_csv(manifest, RGBD_COLUMNS, ("trial", "source"), default_format)
    params = []
    for row in rows:
        try:
            params.append(ImportRgbdParams(**opts, format=row.format))
        except ParamError as e:
            raise _row_error(manifest, row, f"option {e}") from None
    first = params[0]
    return _run_batch("rgbd", manifest, rows, params, collection, workers=first.workers, cluster=first.cluster,
                      class_map=None, classes=classes, overwrite=overwrite)


def import_images_manifest(
    manifest: Path | str,
    collection: Path | str,
    *,
    params: ImportImagesParams | None = None,
    class_map: Path | str | None = None,
    classes: Path | str | None = None,
    overwrite: bool = False,
) -> BatchImportReport:
    """Import every image set of ``manifest`` (columns ``trial,source``) into ``collection``, each with
    ``params`` and ``class_map`` (see :func:`ctem.io.importers.images.import_images`)."""
    manifest = Path(manifest)
    p = params if params is not None else ImportImagesParams()
    rows = read_manifest_csv(manifest, IMAGES_COLUMNS, ("source",))
    per_row = [p if row.images_glob is None else dataclasses.replace(p, images_glob=row.images_glob) for row in rows]
    return _run_batch("images", manifest, rows, per_row, collection, workers=p.workers, cluster=p.cluster,
                      class_map=class_map, classes=classes, overwrite=overwrite)


__all__ = ["IMAGES_COLUMNS", "RGBD_COLUMNS", "BatchImportReport", "ManifestRow", "import_images_manifest",
           "import_rgbd_manifest", "read_manifest_csv"]
