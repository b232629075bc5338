"""``ctem make-partial``: random partial labels of diverse shapes in the definitive areas of label maps."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.console import console, is_quiet
from ctem.errors import CtemError
from ctem.labels.partial import make_partial_collection
from ctem.labels.shapes import SHAPE_TYPES


def _coverage(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise CtemError(f"--coverage {text!r}: expected LOW:HIGH fractions of the frame, e.g. 0.05:0.30") from None
    return lo, hi


@app.command("make-partial")
def make_partial(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    source: str = typer.Option("labels", help="Label folder to cut from: labels (propagated, with confidence), "
                               "ground_truth or annotations."),
    coverage: str = typer.Option("0.05:0.30", help="LOW:HIGH fraction of each frame to label."),
    margin: int = typer.Option(8, help="Pixels kept clear of other classes, unknown pixels and the frame border."),
    shapes: str = typer.Option(",".join(SHAPE_TYPES), help="Comma-separated shape types to draw."),
    per_class: bool = typer.Option(False, "--per-class", help="Every class in a frame's definitive areas gets "
                                   "at least one shape."),
    confidence_threshold: float = typer.Option(0.9, help="Minimum confidence of a definitive pixel (--source labels)."),
    seed: int = typer.Option(0, help="Random seed (same seed, same output)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing partial/ folders and partial.json."),
) -> None:
    """Write trials/<t>/partial/<frame>.png (255 = unlabelled) and trials/<t>/partial.json."""
    result = make_partial_collection(
        collection,
        trials=trial or None,
        source=source,
        coverage=_coverage(coverage),
        margin=margin,
        shapes=[s.strip() for s in shapes.split(",") if s.strip()],
        per_class=per_class,
        seed=seed,
        overwrite=overwrite,
        confidence_threshold=confidence_threshold,
    )
    if is_quiet():
        return
    table = Table(title=f"partial labels from {result['source']}/")
    for col in ("trial", "frames", "empty", "below coverage", "coverage mean", "min", "max", "shapes"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for t in result["trials"]:
        c = t["coverage"]
        table.add_row(t["trial"], str(t["frames"]), str(t["frames_without_definitive_area"]),
                      str(t["frames_below_coverage"]), f"{100 * c['mean']:.1f} %", f"{100 * c['min']:.1f} %",
                      f"{100 * c['max']:.1f} %", str(t["shapes"]))
    console.print(table)
