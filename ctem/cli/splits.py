"""``ctem build-splits`` and ``ctem validate``: a dataset split by trial, and its checks."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.console import console, info
from ctem.errors import CtemError


def _ids(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


@app.command("build-splits")
def build_splits_cmd(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    out: Path = typer.Argument(..., help="Dataset folder to create."),
    ratios: str = typer.Option("0.7,0.13,0.17", "--ratios", help="Target shares of images: train,val,test."),
    min_translation: float = typer.Option(0.05, "--min-translation", help="Metres the camera must move to keep a "
                                          "frame (or turn --min-rotation)."),
    min_rotation: float = typer.Option(3.0, "--min-rotation", help="Degrees the camera must turn to keep a frame."),
    max_similarity: float = typer.Option(0.95, "--max-similarity", help="Block SSIM above which a frame is a "
                                         "near-duplicate (of the last kept frame or a kept frame of another trial)."),
    partial_trials: str = typer.Option("", "--partial-trials", help="Comma-separated trials trained on their "
                                       "partial/ masks (train only)."),
    label_source: str = typer.Option("labels", "--label-source", help="Full labels: labels (propagated), "
                                     "annotations or ground_truth."),
    seed: int = typer.Option(0, "--seed", "-s", help="Seed for tie-breaks of the assignment: same seed, same bytes."),
    pack: str = typer.Option("", "--pack", help="Also write HDF5 packs of these splits (comma-separated, or all)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Thin frames, split whole trials into train/val/test and write an mmsegmentation-style dataset."""
    from ctem.splits.build import build_splits, parse_ratios

    build_splits(collection, out, parse_ratios(ratios), min_translation, min_rotation, max_similarity,
                 _ids(partial_trials), label_source, seed, _ids(pack), overwrite)


@app.command("validate")
def validate_cmd(dataset: Path = typer.Argument(..., help="Dataset folder written by ctem build-splits.")) -> None:
    """Check a dataset: schemas, files, sizes, label values, trials in one split, no near-duplicates across
    splits, partial samples in train only. Exit 0 when valid, else list the problems and exit 1."""
    from rich.markup import escape

    from ctem.splits.validate import validate_dataset

    problems = validate_dataset(dataset)
    if problems:
        for p in problems:
            console.print(f"[red]problem:[/red] {escape(p)}", soft_wrap=True)
        raise CtemError(f"{dataset}: {len(problems)} problem(s) found")
    info(f"{dataset}: valid")
