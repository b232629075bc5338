"""``ctem propagate-labels`` (full labels from a few key frames, through 3D) and ``ctem plan-keyframes``."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.console import console, is_quiet


def _time_offset(text: str | None) -> float | str | None:
    """``--time-offset``: seconds (mocap = camera + offset); absent = each recording's own clock_offset.
    The value is resolved per recording by :func:`ctem.labels.propagate.resolve_time_offset`."""
    return None if text is None else text.strip()


_TIME_OFFSET_HELP = ("Clock offset for the poses, seconds (mocap = camera + offset), or auto (estimate it first, "
                     "as ctem estimate-clock-offset); default: the recording's.")
_POSE_SMOOTHING_HELP = "Half-window (s) of the fit that denoises the mocap at each frame; 0 = plain interpolation."


@app.command("propagate-labels")
def propagate_labels(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    window: int = typer.Option(20, help="Use key frames at most this many frames away."),
    max_keys: int = typer.Option(2, "--max-keys", help="Key frames fused per target (nearest before and after first)."),
    depth_tol: float = typer.Option(0.03, "--depth-tol", help="Relative depth tolerance of the visibility test."),
    fill: str = typer.Option("none", help="none, or splat: fill pixels without depth by splatting key points."),
    workers: int = typer.Option(1, "--workers", "-j", help="Processes (frames are split into chunks)."),
    time_offset: str = typer.Option(None, "--time-offset", help=_TIME_OFFSET_HELP),
    pose_smoothing: float = typer.Option(0.2, "--pose-smoothing", help=_POSE_SMOOTHING_HELP),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace existing labels/, confidence/ and propagation.json."),
) -> None:
    """Label every frame from the annotated key frames: trials/<t>/labels/, confidence/, propagation.json."""
    from ctem.labels.propagate import propagate_collection

    result = propagate_collection(collection, trials=trial or None, window=window, max_keys=max_keys,
                                  depth_tol=depth_tol, fill=fill, workers=workers, overwrite=overwrite,
                                  time_offset=_time_offset(time_offset), pose_smoothing=pose_smoothing)
    if is_quiet():
        return
    table = Table(title=f"propagated labels ({result['seconds']:.1f} s)")
    for col in ("trial", "frames", "keys", "coverage mean", "min", "contested", "confidence", "no key"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for t in result["trials"]:
        s = t["summary"]
        table.add_row(t["trial"], str(s["frames"]), str(s["key_frames"]), f"{s['mean_coverage']:.2%}",
                      f"{s['min_coverage']:.2%}", f"{s['mean_contested']:.2%}", f"{s['mean_confidence']:.3f}",
                      str(s["targets_without_keys"]))
    console.print(table)


@app.command("plan-keyframes")
def plan_keyframes(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    coverage: float = typer.Option(0.95, help="Goal: least predicted labelled share of every frame's valid pixels."),
    window: int = typer.Option(20, help="As for propagate-labels."),
    max_keys: int = typer.Option(2, "--max-keys", help="As for propagate-labels."),
    depth_tol: float = typer.Option(0.03, "--depth-tol", help="As for propagate-labels."),
    stride: int = typer.Option(None, help="Sample grid stride in pixels; default: about 8000 samples per frame."),
    compare_every: int = typer.Option(10, "--compare-every", help="Compare with a key every N frames."),
    time_offset: str = typer.Option(None, "--time-offset", help=_TIME_OFFSET_HELP),
    pose_smoothing: float = typer.Option(0.2, "--pose-smoothing", help=_POSE_SMOOTHING_HELP),
    no_write: bool = typer.Option(False, "--no-write", help="Print only; do not write keyframe_plan.json."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing keyframe_plan.json."),
) -> None:
    """Propose the fewest key frames to annotate (geometry only): trials/<t>/keyframe_plan.json."""
    from ctem.labels.keyframes import plan_keyframes as plan

    plans = plan(collection, trials=trial or None, coverage=coverage, window=window, max_keys=max_keys,
                 depth_tol=depth_tol, stride=stride, compare_every=compare_every,
                 time_offset=_time_offset(time_offset), pose_smoothing=pose_smoothing, write=not no_write,
                 overwrite=overwrite)
    for p in plans:  # the result, on stdout even when quiet
        typer.echo(f"{p['trial']}: annotate frames {' '.join(str(k) for k in p['key_frames'])}")
    if is_quiet():
        return
    table = Table(title=f"key-frame plan (goal {coverage:.0%} of every frame)")
    for col in ("trial", "frames", "keys", "min", "mean", f"every {compare_every}: keys", "min", "mean", "below goal"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for p in plans:
        b = p["baseline"]
        table.add_row(p["trial"], str(p["num_frames"]), str(len(p["key_frames"])),
                      f"{p['predicted']['min_coverage']:.2%}", f"{p['predicted']['mean_coverage']:.2%}",
                      str(len(b["key_frames"])), f"{b['min_coverage']:.2%}", f"{b['mean_coverage']:.2%}",
                      str(b["frames_below_goal"]))
    console.print(table)
