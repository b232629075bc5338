"""``ctem synth``: the synthetic emulated-Mars yard."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.console import info


@app.command("synth")
def synth(
    out: Path = typer.Argument(..., help="Collection folder to create."),
    trials: int = typer.Option(2, "--trials", "-t", help="Number of trials (each re-arranges the yard)."),
    frames: int = typer.Option(40, "--frames", "-f", help="Frames per trial (5 Hz)."),
    height: int = typer.Option(540, "--height", help="Image height in pixels."),
    width: int = typer.Option(960, "--width", help="Image width in pixels."),
    seed: int = typer.Option(0, "--seed", "-s", help="Random seed: same seed, same bytes."),
    key_every: int = typer.Option(10, "--key-every", help="Write an annotation (key frame) every N frames."),
    clock_offset: float = typer.Option(0.0, "--clock-offset", help="Camera clock lag behind mocap, seconds."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Render a synthetic collection with ground truth for every frame."""
    from ctem.synth.generate import synth_collection

    synth_collection(out, trials, frames, height, width, seed, key_every, clock_offset, overwrite)
    info(f"wrote {trials} trial(s) x {frames} frame(s) at {width}x{height} to {out}")
