"""``ctem synth``: the synthetic emulated-Mars yard."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import info
from ctem.synth.params import SynthParams


@app.command("synth")
def synth(
    out: Path = typer.Argument(..., help="Collection folder to create."),
    trials: int = option(SynthParams, "trials", "-t"),
    frames: int = option(SynthParams, "frames", "-f"),
    height: int = option(SynthParams, "height"),
    width: int = option(SynthParams, "width"),
    seed: int = option(SynthParams, "seed", "-s"),
    key_every: int = option(SynthParams, "key_every"),
    clock_offset: float = option(SynthParams, "clock_offset"),
    sensor: str = option(SynthParams, "sensor"),
    workers: int | None = option(SynthParams, "workers"),
    cluster: str | None = option(SynthParams, "cluster"),
    first_trial: int = option(SynthParams, "first_trial"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Render a synthetic collection with ground truth for every frame."""
    from ctem.synth.generate import synth_collection

    params = SynthParams(trials=trials, frames=frames, height=height, width=width, seed=seed, key_every=key_every,
                         clock_offset=clock_offset, sensor=sensor, workers=workers, cluster=cluster,
                         first_trial=first_trial)
    report = synth_collection(out, params=params, overwrite=overwrite)
    info(f"wrote {len(report.trial_ids)} trial(s) x {report.frames} frame(s) at {report.width}x{report.height} "
         f"to {report.path}")
