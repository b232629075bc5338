"""``ctem import-rgbd``, ``import-annotations``, ``import-images`` and ``estimate-clock-offset``."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.console import info


@app.command("import-rgbd")
def import_rgbd(
    src: Path = typer.Argument(..., help="Recording: a TUM or 7-Scenes sequence folder, a generic folder, a ROS bag."),
    collection: Path = typer.Argument(..., help="Collection folder (created if absent)."),
    trial: str = typer.Option(..., "--trial", help="Trial id to create."),
    fmt: str = typer.Option(..., "--format", help="tum, 7scenes, folder or rosbag."),
    classes: Path = typer.Option(None, "--classes", help="Class map of a new collection (default: CTEM classes)."),
    calibration: Path = typer.Option(None, "--calibration", help="Calibration JSON (schema calibration)."),
    max_dt: float = typer.Option(None, "--max-dt", help="Colour-depth association tolerance, s (default 0.02)."),
    skip_unmatched: bool = typer.Option(None, "--skip-unmatched", help="Leave out colour frames without depth."),
    rate: float = typer.Option(None, "--rate", help="7scenes: frame rate, Hz (default 30)."),
    mocap: Path = typer.Option(None, "--mocap", help="folder: pose CSV (Motive or plain; default SRC/mocap.csv)."),
    rigid_body: str = typer.Option(None, "--rigid-body", help="folder: Motive rigid body name."),
    color_dir: str = typer.Option(None, "--color-dir", help="folder: colour image subfolder (default color)."),
    depth_dir: str = typer.Option(None, "--depth-dir", help="folder: depth image subfolder (default depth)."),
    frames_csv: Path = typer.Option(None, "--frames-csv", help="folder: stamp,color,depth CSV."),
    stamp_unit: str = typer.Option(None, "--stamp-unit", help="folder: unit of stamps in names (s, ms, us, ns)."),
    color_topic: str = typer.Option(None, "--color-topic", help="rosbag: colour Image topic."),
    depth_topic: str = typer.Option(None, "--depth-topic", help="rosbag: depth Image topic."),
    pose_topic: str = typer.Option(None, "--pose-topic", help="rosbag: PoseStamped topic."),
    camera_info_topic: str = typer.Option(None, "--camera-info-topic", help="rosbag: CameraInfo topic."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial if it exists."),
) -> None:
    """Import an RGB-D recording with poses as a trial."""
    from ctem.io.importers import import_rgbd as run

    out = run(src, collection, trial, fmt, classes=classes, overwrite=overwrite, calibration=calibration,
              max_dt=max_dt, skip_unmatched=skip_unmatched, rate=rate, mocap=mocap, rigid_body=rigid_body,
              color_dir=color_dir, depth_dir=depth_dir, frames_csv=frames_csv, stamp_unit=stamp_unit,
              color_topic=color_topic, depth_topic=depth_topic, pose_topic=pose_topic,
              camera_info_topic=camera_info_topic)
    info(f"wrote {out}")


@app.command("import-annotations")
def import_annotations(
    src: Path = typer.Argument(..., help="Annotation folder (CVAT: folder or .zip export)."),
    collection: Path = typer.Argument(..., help="Collection folder."),
    trial: str = typer.Option(..., "--trial", help="Trial to annotate."),
    fmt: str = typer.Option("png", "--format", help="png (index masks), cvat (Segmentation mask 1.1), labelme."),
    class_map: Path = typer.Option(None, "--class-map", help="Class-map file: foreign names -> collection classes."),
    match: str = typer.Option("name", "--match", help="Match files to frames by name or stamp."),
    max_dt: float = typer.Option(0.01, "--max-dt", help="--match stamp: tolerance, s."),
    stamp_unit: str = typer.Option("s", "--stamp-unit", help="--match stamp: unit of stamps in names."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial's annotations/."),
) -> None:
    """Import annotations (index PNG, CVAT, LabelMe) into a trial's annotations/."""
    from ctem.io.importers.annotations import import_annotations as run

    frames = run(src, collection, trial, fmt, class_map=class_map, match=match, max_dt=max_dt,
                 stamp_unit=stamp_unit, overwrite=overwrite)
    info(f"annotated {len(frames)} frame(s) of trial {trial}")


@app.command("import-images")
def import_images(
    src: Path = typer.Argument(..., help="Image set folder with images/ and labels/."),
    collection: Path = typer.Argument(..., help="Collection folder (created if absent)."),
    trial: str = typer.Option(None, "--trial", help="Trial id (default: the folder name of SRC)."),
    images_dir: str = typer.Option("images", "--images-dir", help="Subfolder of the images."),
    masks_dir: str = typer.Option("labels", "--masks-dir", help="Subfolder of the index masks."),
    class_map: Path = typer.Option(None, "--class-map", help="Class-map file: mask values -> collection classes."),
    tile: str = typer.Option(None, "--tile", help="Cut images into HEIGHTxWIDTH crops (e.g. 540x960)."),
    min_labelled: float = typer.Option(0.0, "--min-labelled", help="Leave out crops labelled less than this."),
    classes: Path = typer.Option(None, "--classes", help="Class map of a new collection (default: CTEM classes)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the trial if it exists."),
) -> None:
    """Import labelled images without depth as an image-only trial."""
    from ctem.io.importers.images import import_images as run
    from ctem.io.importers.images import parse_tile

    out = run(src, collection, trial, images_dir=images_dir, masks_dir=masks_dir, class_map=class_map,
              tile=parse_tile(tile), min_labelled=min_labelled, classes=classes, overwrite=overwrite)
    info(f"wrote {out}")


@app.command("estimate-clock-offset")
def estimate_clock_offset(
    collection: Path = typer.Argument(..., help="Collection folder."),
    trial: list[str] = typer.Option(None, "--trial", help="Trial(s) (repeatable; default: all with a recording)."),
    search: float = typer.Option(0.2, "--search", help="Search +- this many seconds around the stored offset."),
    max_dt: float = typer.Option(1.0, "--max-dt", help="Largest time between the frames of a pair, s."),
    points: int = typer.Option(3000, "--points", help="Depth pixels sampled per frame."),
    smooth: bool = typer.Option(True, "--smooth/--no-smooth", help="Smooth the mocap's sample noise first."),
    store: bool = typer.Option(False, "--store", help="Write the estimate into the recording (and a report)."),
) -> None:
    """Estimate the camera-mocap clock offset from depth consistency between nearby frames."""
    from ctem.labels.clock import estimate_clock_offsets

    estimate_clock_offsets(collection, trial or None, search, store=store, max_dt=max_dt, points=points,
                           smooth=smooth)
