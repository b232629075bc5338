"""``ctem make-partial``: random partial labels of diverse shapes in the definitive areas of label maps."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import build, option
from ctem.console import console, is_quiet
from ctem.labels.partial import PartialParams, make_partial_collection
from ctem.stage import ParamError


def _coverage(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ParamError("coverage", f"expected LOW:HIGH fractions of the frame (0.05:0.30), got {text!r}") from None
    return lo, hi


def _shapes(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


@app.command("make-partial")
def make_partial(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: all trials."),
    source: str = option(PartialParams, "source"),
    coverage: str = option(PartialParams, "coverage", default=":".join(f"{c:.2f}" for c in
                                                                      PartialParams.default("coverage")),
                           help="LOW:HIGH fraction of each frame to label."),
    margin: int = option(PartialParams, "margin"),
    min_margin: int = option(PartialParams, "min_margin"),
    shapes: str = option(PartialParams, "shapes", default=",".join(PartialParams.default("shapes")),
                         help="Comma-separated shape types to draw."),
    per_class: bool = option(PartialParams, "per_class"),
    confidence_threshold: float = option(PartialParams, "confidence_threshold"),
    seed: int = option(PartialParams, "seed"),
    cluster: str | None = option(PartialParams, "cluster"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing partial/ folders and partial.json."),
) -> None:
    """Write trials/<t>/partial/<frame>.png (255 = unlabelled) and trials/<t>/partial.json."""
    params = build(PartialParams, source=source, coverage=_coverage(coverage), margin=margin, min_margin=min_margin,
                   shapes=_shapes(shapes),
                   per_class=per_class, confidence_threshold=confidence_threshold, seed=seed, cluster=cluster)
    show_partial(make_partial_collection(collection, params=params, trials=trial or None, overwrite=overwrite))


def show_partial(result) -> None:
    """The table of a make-partial run (a :class:`ctem.labels.partial.PartialReport`)."""
    if is_quiet():
        return
    table = Table(title=f"partial labels from {result.source}/")
    for col in ("trial", "frames", "empty", "below coverage", "coverage mean", "min", "max", "shapes"):
        table.add_column(col, justify="left" if col == "trial" else "right")
    for t in result.trials:
        s = t.summary
        c = s["coverage"]
        table.add_row(t.trial, str(s["frames"]), str(s["frames_without_definitive_area"]),
                      str(s["frames_below_coverage"]), f"{100 * c['mean']:.1f} %", f"{100 * c['min']:.1f} %",
                      f"{100 * c['max']:.1f} %", str(s["shapes"]))
    console.print(table)
