"""Segmentation commands: ``ctem models``, ``ctem train``, ``ctem benchmark-models``."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.errors import CtemError


def _size(text: str | None, option: str = "--size") -> tuple[int, int] | None:
    """``"HxW"`` -> (H, W)."""
    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CtemError(f"{option} must be HxW (e.g. 540x960), got {text!r}") from None
    if h < 1 or w < 1:
        raise CtemError(f"{option} must be positive, got {text!r}")
    return h, w


def _ints(text: str, option: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise CtemError(f"{option} must be comma-separated integers, got {text!r}") from None


def _floats(text: str, option: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise CtemError(f"{option} must be comma-separated numbers, got {text!r}") from None


@app.command("models")
def models_cmd(
    size: str = typer.Option("540x960", "--size", help="Input size HxW for the complexity count."),
    classes: int = typer.Option(6, "--classes", help="Number of classes."),
) -> None:
    """List the registered segmentation models: parameters and complexity (ptflops GMac and torch GFLOPs)."""
    from ctem.seg.profile import show_models

    show_models(*_size(size), classes)  # type: ignore[misc]


@app.command("train")
def train_cmd(
    dataset: Path = typer.Argument(..., help="Dataset folder (build-splits layout)."),
    out: Path = typer.Argument(..., help="Output folder: checkpoint.pt and train.json."),
    model: str = typer.Option("dabnet-lite", "--model", help="Registered model name (see ctem models)."),
    modules: str | None = typer.Option(None, "--modules", help="DABNet module counts M,N (e.g. 2,4)."),
    epochs: int = typer.Option(100, "--epochs", help="Epochs in all (with --resume: up to this many)."),
    batch_size: int = typer.Option(8, "--batch-size", help="Global batch size (split over torchrun processes)."),
    size: str | None = typer.Option(None, "--size", help="Training size HxW (default: the images' own)."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    workers: int = typer.Option(2, "--workers", help="Data-loader worker processes."),
    threads: int | None = typer.Option(None, "--threads", help="Torch CPU threads (default: at most 2)."),
    seed: int = typer.Option(0, "--seed"),
    no_augment: bool = typer.Option(False, "--no-augment", help="No scale/flip/brightness augmentation."),
    no_validate: bool = typer.Option(False, "--no-validate", help="Do not evaluate the val split each epoch."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/checkpoint.pt."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run in OUT."),
) -> None:
    """Train a segmentation network with the paper's recipe (under torchrun: DistributedDataParallel)."""
    from ctem.seg.train import TrainConfig, train

    options = {"modules": list(_ints(modules, "--modules"))} if modules else {}
    config = TrainConfig(
        model=model, options=options, epochs=epochs, batch_size=batch_size, size=_size(size), device=device,
        workers=workers, threads=threads, seed=seed, augment=not no_augment, validate=not no_validate,
    )
    train(dataset, out, config, resume=resume, overwrite=overwrite)


@app.command("benchmark-models")
def benchmark_cmd(
    dataset: Path = typer.Argument(..., help="Dataset folder (build-splits layout)."),
    out: Path = typer.Argument(..., help="Output folder: benchmark.json, table.md, pictures, runs/."),
    models: str | None = typer.Option(
        None, "--models", help="Comma-separated model names (default: all for --study none, dabnet-lite for "
        "partial-ratio; blocks always runs DABNet's grid)."
    ),
    epochs: int = typer.Option(100, "--epochs", help="Training epochs per run."),
    size: str | None = typer.Option(None, "--size", help="Training/evaluation size HxW (default: the images' own)."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    study: str = typer.Option("none", "--study", help="none, blocks or partial-ratio."),
    batch_size: int = typer.Option(8, "--batch-size"),
    workers: int = typer.Option(2, "--workers", help="Data-loader worker processes."),
    threads: int | None = typer.Option(None, "--threads", help="Torch CPU threads for training (default: at most 2)."),
    seed: int = typer.Option(0, "--seed"),
    ratio_images: int = typer.Option(500, "--ratio-images", help="Training images of the partial-ratio study."),
    ratios: str = typer.Option("0,10,20,40,60,80,100", "--ratios", help="Fully labelled shares (%) to train."),
    profile_size: str = typer.Option("540x960", "--profile-size", help="Size HxW for FLOPs and FPS."),
    fps_repeats: int = typer.Option(10, "--fps-repeats", help="Timed forwards per model (median reported)."),
    no_augment: bool = typer.Option(False, "--no-augment"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Train and evaluate models on DATASET; write the comparison (Table V), the blocks study (Table IV) or
    the partial-ratio study (Fig. 11) to OUT."""
    from ctem.seg.benchmark import BenchmarkConfig, benchmark_models

    config = BenchmarkConfig(
        models=tuple(m.strip() for m in models.split(",") if m.strip()) if models else None,
        study=study, epochs=epochs, size=_size(size), device=device, batch_size=batch_size, seed=seed,
        workers=workers, threads=threads, augment=not no_augment, ratio_images=ratio_images,
        ratios=_floats(ratios, "--ratios"), profile_size=_size(profile_size, "--profile-size"),  # type: ignore[arg-type]
        fps_repeats=fps_repeats,
    )
    benchmark_models(dataset, out, config, overwrite=overwrite)
