"""``ctem export-annotation`` (frames for annotators, with pre-labels) and ``ctem review-queue`` (propagated
frames ranked by doubt). Corrections come back through ``ctem import-annotations``."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import build, option
from ctem.console import console, info, is_quiet
from ctem.io.exporters import ExportParams
from ctem.labels.review import ReviewParams


@app.command("export-annotation")
def export_annotation(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    out: Path = typer.Argument(..., help="The task: a .zip for cvat, a folder for labelme and folder."),
    trial: str = typer.Option(..., "--trial", "-t", help="Trial to export."),
    frames: str = option(ExportParams, "frames"),
    top: int = option(ExportParams, "top"),
    fmt: str = option(ExportParams, "format"),
    prelabel: str = option(ExportParams, "prelabel"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Write frames of a trial as an annotation task (CVAT, LabelMe or a plain folder) with task.json."""
    from ctem.io.exporters import export_annotation as run

    params = build(ExportParams, frames=frames, top=top, format=fmt, prelabel=prelabel)
    report = run(collection, out, trial=trial, params=params, overwrite=overwrite)
    info(f"wrote task {report.task_id} ({report.format}, {len(report.frames)} frame(s) of trial {report.trial}: "
         f"{' '.join(str(k) for k in report.frames)}) to {report.out}")


@app.command("review-queue")
def review_queue(
    collection: Path = typer.Argument(..., help="Collection folder (propagated: propagation.json per trial)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    top: int = option(ReviewParams, "top"),
    spacing: int = option(ReviewParams, "spacing"),
    coverage: float = option(ReviewParams, "coverage"),
    flag_doubt: float = option(ReviewParams, "flag_doubt"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing review.json files."),
) -> None:
    """Rank propagated frames by doubt: trials/<t>/review.json; print the top frames with their reasons and how
    many frames need a person (none: the trial is done)."""
    from ctem.labels.review import run_review

    params = build(ReviewParams, top=top, spacing=spacing, coverage=coverage, flag_doubt=flag_doubt)
    report = run_review(collection, params=params, trials=trial or None, overwrite=overwrite)
    for t in report.trials:  # the result, on stdout even when quiet
        typer.echo(f"{t.trial}: review frames {' '.join(str(f['frame']) for f in t.queue[:params.top])}; "
                   + _flag_summary(t.queue, params))
    if is_quiet():
        return
    for t in report.trials:
        table = Table(title=f"review queue of {t.trial} ({len(t.queue)} propagated frames, {t.key_frames} keys)")
        for col in ("rank", "frame", "doubt", "cover", "cover depth", "flag", "reasons"):
            table.add_column(col, justify="left" if col in ("flag", "reasons") else "right")
        for f in t.queue[: params.top]:
            cov = [f"{f[k]:.0%}" if k in f else "-" for k in ("coverage", "coverage_valid_depth")]
            table.add_row(str(f["rank"]), str(f["frame"]), f"{f['doubt']:.3f}", *cov, f["flag"] or "",
                          "; ".join(f["reasons"]))
        console.print(table)


def _flag_summary(queue: list[dict], params: ReviewParams) -> str:
    """``3 need a person (2 draw, 1 correct)``, or that the trial is done."""
    draw = sum(f["flag"] == "draw" for f in queue)
    correct = sum(f["flag"] == "correct" for f in queue)
    if not draw and not correct:
        return (f"done: every frame labelled over {params.coverage:.0%} of it, no doubt about its labels reaching "
                f"{params.flag_doubt:g}")
    return f"{draw + correct} need a person ({draw} draw, {correct} correct)"
