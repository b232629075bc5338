"""``ctem propagate-labels`` (full labels from a few key frames, through 3D) and ``ctem plan-keyframes``."""

from __future__ import annotations

from pathlib import Path

import typer
from rich import box
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import build, option
from ctem.console import console, is_quiet
from ctem.labels.keyframes import KeyframePlanParams
from ctem.labels.propagation.params import PropagationParams


@app.command("propagate-labels")
def propagate_labels(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    window: int = option(PropagationParams, "window"),
    max_keys: int = option(PropagationParams, "max_keys"),
    depth_tol: float = option(PropagationParams, "depth_tol"),
    fill: str = option(PropagationParams, "fill"),
    workers: int = option(PropagationParams, "workers", "-j"),
    threads: int = option(PropagationParams, "threads"),
    cluster: str | None = option(PropagationParams, "cluster"),
    time_offset: str = option(PropagationParams, "time_offset"),
    pose_smoothing: str = option(PropagationParams, "pose_smoothing"),
    residual_align: bool = option(PropagationParams, "residual_align"),
    residual_resolution: str = option(PropagationParams, "residual_resolution"),
    reject_mixed: bool = option(PropagationParams, "reject_mixed"),
    pose_refine: bool = option(PropagationParams, "pose_refine"),
    complete: int = option(PropagationParams, "complete"),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace existing labels/, confidence/ and propagation.json."),
) -> None:
    """Label every frame from the annotated key frames: trials/<t>/labels/, confidence/, propagation.json."""
    from ctem.labels.propagation import propagate_collection

    params = build(PropagationParams, window=window, max_keys=max_keys, depth_tol=depth_tol, fill=fill,
                   workers=workers, threads=threads, cluster=cluster, time_offset=time_offset,
                   pose_smoothing=pose_smoothing, residual_align=residual_align,
                   residual_resolution=residual_resolution, reject_mixed=reject_mixed, pose_refine=pose_refine,
                   complete=complete)
    show_propagation(propagate_collection(collection, params=params, trials=trial or None, overwrite=overwrite))


def show_propagation(result) -> None:
    """The table of a propagation run (a :class:`ctem.labels.propagation.PropagationReport`)."""
    if is_quiet():
        return
    table = Table(title=f"propagated labels ({result.seconds:.1f} s)", box=box.SIMPLE_HEAD, collapse_padding=True,
                  pad_edge=False)  # readable at 80 columns
    for col in ("trial", "frames", "keys", "cover", "min", "depth", "filled", "contested", "conf", "no key"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for t in result.trials:
        s = t.summary
        table.add_row(t.trial, str(s["frames"]), str(s["key_frames"]), f"{s['mean_coverage']:.1%}",
                      f"{s['min_coverage']:.1%}", f"{s['mean_coverage_valid_depth']:.1%}", f"{s['mean_filled']:.1%}",
                      f"{s['mean_contested']:.1%}", f"{s['mean_confidence']:.2f}", str(s["targets_without_keys"]))
    console.print(table)
    console.print("cover: labelled share of the whole frame (mean over the targets; min: the least); depth: of "
                  "the pixels with valid depth; filled: share of the frame labelled without depth of its own")


@app.command("plan-keyframes")
def plan_keyframes(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    coverage: float = option(KeyframePlanParams, "coverage"),
    window: int = option(KeyframePlanParams, "window"),
    max_keys: int = option(KeyframePlanParams, "max_keys"),
    depth_tol: float = option(KeyframePlanParams, "depth_tol"),
    stride: int = option(KeyframePlanParams, "stride"),
    compare_every: int = option(KeyframePlanParams, "compare_every"),
    time_offset: str = option(KeyframePlanParams, "time_offset"),
    pose_smoothing: str = option(KeyframePlanParams, "pose_smoothing"),
    workers: int = option(KeyframePlanParams, "workers", "-j"),
    cluster: str | None = option(KeyframePlanParams, "cluster"),
    no_write: bool = typer.Option(False, "--no-write", help="Print only; do not write keyframe_plan.json."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing keyframe_plan.json."),
) -> None:
    """Propose the fewest key frames to annotate (geometry only): trials/<t>/keyframe_plan.json."""
    from ctem.labels.keyframes import plan_keyframes as plan

    params = build(KeyframePlanParams, coverage=coverage, window=window, max_keys=max_keys, depth_tol=depth_tol,
                   stride=stride, compare_every=compare_every, time_offset=time_offset,
                   pose_smoothing=pose_smoothing, workers=workers, cluster=cluster)
    plans = plan(collection, params=params, trials=trial or None, write=not no_write, overwrite=overwrite).plans
    for p in plans:  # the result, on stdout even when quiet
        typer.echo(f"{p.trial}: annotate frames {' '.join(str(k) for k in p.key_frames)}")
    if is_quiet():
        return
    table = Table(title=f"key-frame plan (goal {params.coverage:.0%} of every frame)")
    for col in ("trial", "frames", "keys", "min", "mean", f"every {params.compare_every}: keys", "min", "mean",
                "below goal"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for p in plans:
        b = p.baseline
        table.add_row(p.trial, str(p.num_frames), str(len(p.key_frames)),
                      f"{p.predicted['min_coverage']:.2%}", f"{p.predicted['mean_coverage']:.2%}",
                      str(len(b["key_frames"])), f"{b['min_coverage']:.2%}", f"{b['mean_coverage']:.2%}",
                      str(b["frames_below_goal"]))
    console.print(table)
