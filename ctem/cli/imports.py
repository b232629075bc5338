"""``ctem import-rgbd``, ``import-annotations``, ``import-images`` and ``estimate-clock-offset``."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.cli.options import build, fit_table, option
from ctem.console import info
from ctem.errors import CtemError
from ctem.io.importers.params import ImportImagesParams, ImportRgbdParams, MakeCalibrationParams, parse_tile
from ctem.labels.clock.params import ClockOffsetParams


@app.command("import-rgbd")
def import_rgbd(
    src: Path = typer.Argument(None, help="Recording: a TUM or 7-Scenes sequence folder, a generic folder, a ROS bag "
                               "(none with --manifest)."),
    collection: Path = typer.Argument(None, help="Collection folder (created if absent)."),
    trial: str = typer.Option(None, "--trial", help="Trial id to create (none with --manifest)."),
    manifest: Path = typer.Option(None, "--manifest", help="CSV of sources, columns trial,source,format: import "
                                  "them all (one task each); --format is the format of rows that name none."),
    fmt: str = option(ImportRgbdParams, "format", default=None),
    classes: Path = typer.Option(None, "--classes", help="Class map of a new collection (default: CTEM classes)."),
    calibration: Path = option(ImportRgbdParams, "calibration"),
    max_dt: float = option(ImportRgbdParams, "max_dt"),
    skip_unmatched: bool = option(ImportRgbdParams, "skip_unmatched"),
    rate: float = option(ImportRgbdParams, "rate"),
    mocap: Path = option(ImportRgbdParams, "mocap"),
    rigid_body: str = option(ImportRgbdParams, "rigid_body"),
    mocap_columns: Path = option(ImportRgbdParams, "mocap_columns"),
    color_dir: str = option(ImportRgbdParams, "color_dir"),
    depth_dir: str = option(ImportRgbdParams, "depth_dir"),
    color_glob: str = option(ImportRgbdParams, "color_glob"),
    depth_glob: str = option(ImportRgbdParams, "depth_glob"),
    frames_csv: Path = option(ImportRgbdParams, "frames_csv"),
    stamp_unit: str = option(ImportRgbdParams, "stamp_unit"),
    color_topic: str = option(ImportRgbdParams, "color_topic"),
    depth_topic: str = option(ImportRgbdParams, "depth_topic"),
    pose_topic: str = option(ImportRgbdParams, "pose_topic"),
    camera_info_topic: str = option(ImportRgbdParams, "camera_info_topic"),
    max_pose_gap: float = option(ImportRgbdParams, "max_pose_gap"),
    max_lost: float = option(ImportRgbdParams, "max_lost"),
    color_storage: str = option(ImportRgbdParams, "color_storage"),
    workers: int = option(ImportRgbdParams, "workers"),
    cluster: str | None = option(ImportRgbdParams, "cluster"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial if it exists."),
) -> None:
    """Import an RGB-D recording with poses as a trial (or many: --manifest)."""
    from ctem.io.importers import import_rgbd as run

    values = dict(
        format=fmt, calibration=calibration, max_dt=max_dt, skip_unmatched=skip_unmatched, rate=rate, mocap=mocap,
        rigid_body=rigid_body, mocap_columns=mocap_columns, color_dir=color_dir, depth_dir=depth_dir,
        color_glob=color_glob, depth_glob=depth_glob, frames_csv=frames_csv, stamp_unit=stamp_unit,
        color_topic=color_topic, depth_topic=depth_topic, pose_topic=pose_topic, camera_info_topic=camera_info_topic,
        max_pose_gap=max_pose_gap, max_lost=max_lost, color_storage=color_storage, workers=workers, cluster=cluster)
    if manifest is not None:
        from ctem.io.importers.batch import import_rgbd_manifest

        if trial is not None:
            raise CtemError("--trial: with --manifest every row names its trial")
        collection = _manifest_collection(src, collection)
        _batch_table(import_rgbd_manifest(manifest, collection, options={k: v for k, v in values.items()
                                                                         if v is not None},
                                          classes=classes, overwrite=overwrite))
        return
    if src is None or collection is None:
        raise CtemError("give SRC and COLLECTION (or --manifest FILE and COLLECTION)")
    if trial is None:
        raise CtemError("--trial must be given (the trial id to create)")
    params = ImportRgbdParams(**values)
    report = run(src, collection, trial, params=params, classes=classes, overwrite=overwrite)
    info(f"wrote {report.path}")


@app.command("make-calibration")
def make_calibration(
    out: Path = typer.Argument(..., help="Calibration JSON to write (schema calibration)."),
    K: Path = option(MakeCalibrationParams, "K"),
    depth_scale: float = option(MakeCalibrationParams, "depth_scale"),
    distortion: Path = option(MakeCalibrationParams, "distortion"),
    T_body_camera: Path = option(MakeCalibrationParams, "T_body_camera"),
    invert_T: bool = option(MakeCalibrationParams, "invert_T"),
    clock_offset: float = option(MakeCalibrationParams, "clock_offset"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Write a calibration JSON from a dataset's text files (K, distortion, extrinsic)."""
    from ctem.io.importers.calibration import write_calibration_from_text

    params = MakeCalibrationParams(K=K, depth_scale=depth_scale, distortion=distortion, T_body_camera=T_body_camera,
                                   invert_T=invert_T, clock_offset=clock_offset)
    write_calibration_from_text(out, params=params, overwrite=overwrite)
    info(f"wrote {out}")


@app.command("import-annotations")
def import_annotations(
    src: Path = typer.Argument(..., help="Annotations: a task of export-annotation (folder or .zip, with "
                               "task.json) or a folder / CVAT .zip export."),
    collection: Path = typer.Argument(..., help="Collection folder."),
    trial: str = typer.Option(None, "--trial", help="Trial to annotate (a task names its own)."),
    fmt: str = typer.Option(None, "--format", help="png (index masks), cvat (Segmentation mask 1.1), labelme, "
                            "folder (masks/ of a task); default: the task's, else png."),
    class_map: Path = typer.Option(None, "--class-map", help="Class-map file: foreign names -> collection classes."),
    match: str = typer.Option("name", "--match", help="Match files to frames by name or stamp."),
    max_dt: float = typer.Option(0.01, "--max-dt", help="--match stamp: tolerance, s."),
    stamp_unit: str = typer.Option("s", "--stamp-unit", help="--match stamp: unit of stamps in names."),
    task_file: Path = typer.Option(None, "--task-file", help="The task's task.json, where the tool's export "
                                   "left it out."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial's annotations/ (a task: replace "
                                   "key frames it changes)."),
) -> None:
    """Import annotations (a task's corrections, index PNG, CVAT, LabelMe) into a trial's annotations/."""
    from ctem.io.importers.annotations import import_annotations as run

    frames = run(src, collection, trial, fmt, class_map=class_map, match=match, max_dt=max_dt,
                 stamp_unit=stamp_unit, overwrite=overwrite, task_file=task_file)
    info(f"annotated {len(frames)} frame(s): {' '.join(str(k) for k in frames)}")


@app.command("import-images")
def import_images(
    src: Path = typer.Argument(None, help="Image set folder with images/ and labels/ (none with --manifest)."),
    collection: Path = typer.Argument(None, help="Collection folder (created if absent)."),
    trial: str = typer.Option(None, "--trial", help="Trial id (default: the folder name of SRC)."),
    manifest: Path = typer.Option(None, "--manifest", help="CSV of image sets, columns trial,source[,images_glob] "
                                  "(empty trial: the folder name): import them all (one task each)."),
    images_dir: str = option(ImportImagesParams, "images_dir"),
    masks_dir: str = option(ImportImagesParams, "masks_dir"),
    class_map: Path = typer.Option(None, "--class-map", help="Class-map file: mask values -> collection classes."),
    tile: str = option(ImportImagesParams, "tile"),
    min_labelled: float = option(ImportImagesParams, "min_labelled"),
    images_glob: str = option(ImportImagesParams, "images_glob"),
    classes: Path = typer.Option(None, "--classes", help="Class map of a new collection (default: CTEM classes)."),
    workers: int = option(ImportImagesParams, "workers"),
    cluster: str | None = option(ImportImagesParams, "cluster"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial if it exists."),
) -> None:
    """Import labelled images without depth as an image-only trial (or many: --manifest)."""
    from ctem.io.importers.images import import_images as run

    params = ImportImagesParams(images_dir=images_dir, masks_dir=masks_dir, tile=parse_tile(tile),
                                min_labelled=min_labelled, images_glob=images_glob, workers=workers,
                                cluster=cluster)
    if manifest is not None:
        from ctem.io.importers.batch import import_images_manifest

        if trial is not None:
            raise CtemError("--trial: with --manifest every row names its trial")
        collection = _manifest_collection(src, collection)
        _batch_table(import_images_manifest(manifest, collection, params=params, class_map=class_map,
                                            classes=classes, overwrite=overwrite))
        return
    if src is None or collection is None:
        raise CtemError("give SRC and COLLECTION (or --manifest FILE and COLLECTION)")
    report = run(src, collection, trial, params=params, class_map=class_map, classes=classes, overwrite=overwrite)
    info(f"wrote {report.path}")


def _manifest_collection(src: Path | None, collection: Path | None) -> Path:
    """With --manifest the one argument is the collection."""
    if src is not None and collection is not None:
        raise CtemError(f"{src}: give --manifest FILE or SRC, not both")
    if src is None and collection is None:
        raise CtemError("give the COLLECTION to import the manifest into")
    return src if collection is None else collection


def _batch_table(report) -> None:
    from ctem.console import console, is_quiet

    info(f"wrote {len(report.trials)} trial(s) into {report.path}")
    if is_quiet():
        return
    console.print(fit_table(f"imported from {report.manifest}", ("trial", "frames", "dropped"),
                         [(r.trial, str(r.frames), str(r.dropped)) for r in report.trials]))


@app.command("estimate-clock-offset")
def estimate_clock_offset(
    collection: Path = typer.Argument(..., help="Collection folder."),
    trial: list[str] = typer.Option(None, "--trial", help="Trial(s) (repeatable; default: all with a recording)."),
    search: float = option(ClockOffsetParams, "search"),
    max_dt: float = option(ClockOffsetParams, "max_dt"),
    points: int = option(ClockOffsetParams, "points"),
    smooth: bool = option(ClockOffsetParams, "smooth"),
    store: bool = typer.Option(False, "--store", help="Write the estimate into the recording (and a report)."),
) -> None:
    """Estimate the camera-mocap clock offset from depth consistency between nearby frames."""
    from ctem.console import console, is_quiet
    from ctem.labels.clock import estimate_clock_offsets

    params = build(ClockOffsetParams, search=search, max_dt=max_dt, points=points, smooth=smooth)
    report = estimate_clock_offsets(collection, params=params, trials=trial or None, store=store)
    if is_quiet():
        return
    rows = []
    for r in report.trials:
        e = r.estimate
        lo, hi = e.interval95
        rows.append((r.trial, f"{e.offset * 1e3:+.1f}", f"{e.stderr * 1e3:.1f}", f"{lo * 1e3:+.0f}..{hi * 1e3:+.0f}",
                     f"{e.consistency:.4f}", f"{e.consistency_at_stored:.4f}", str(len(e.frames)),
                     "yes" if r.stored else "no"))
    console.print(fit_table("camera-mocap clock offset (mocap = camera + offset); score: the depth consistency", (
        "trial", "offset ms", "+- ms", "95 % ms", "score", "score at stored", "frames", "stored"), rows))
