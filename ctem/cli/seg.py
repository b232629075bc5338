"""Segmentation commands: ``ctem models``, ``ctem train``, ``ctem benchmark-models``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import console, is_quiet
from ctem.seg.benchmark_table import NAME_COLUMNS, columns, legend
from ctem.seg.config import PROFILE_SIZE, BenchmarkConfig, TrainConfig
from ctem.stage import ParamError

if TYPE_CHECKING:
    from ctem.seg.benchmark import BenchmarkReport


def parse_size(text: str | None, name: str = "size") -> tuple[int, int] | None:
    """``"HxW"`` -> (H, W) for parameter ``name`` (range checks are the parameters')."""
    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParamError(name, f"must be HxW (e.g. 540x960), got {text!r}") from None
    if h < 1 or w < 1:
        raise ParamError(name, f"must be positive, got {text!r}")
    return h, w


def _ints(text: str, name: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ParamError(name, f"must be comma-separated integers, got {text!r}") from None


def parse_floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ParamError(name, f"must be comma-separated numbers, got {text!r}") from None


def hxw(size: tuple[int, int] | None) -> str | None:
    """(H, W) -> ``"HxW"``; None stays None."""
    return None if size is None else f"{size[0]}x{size[1]}"


#: the defaults of the options that parse text (a list, a size)
_RATIOS = ",".join(f"{r:g}" for r in BenchmarkConfig.default("ratios"))
_PROFILE_SIZE = hxw(BenchmarkConfig.default("profile_size"))


@app.command("models")
def models_cmd(
    size: str = typer.Option(hxw(PROFILE_SIZE), "--size", help="Input size HxW for the complexity count."),
    classes: int = typer.Option(6, "--classes", help="Number of classes.", min=1),
) -> None:
    """List the registered segmentation models: parameters and complexity (ptflops GMac and torch GFLOPs)."""
    from ctem.seg.profile import model_summaries

    h, w = parse_size(size)  # type: ignore[misc]
    show_models(model_summaries(h, w, classes), h, w, classes)


def show_models(rows: list[dict[str, Any]], height: int, width: int, num_classes: int) -> None:
    """The rows of :func:`ctem.seg.profile.model_summaries` as a table, on stdout (also when quiet)."""
    table = Table(title=f"segmentation models at {num_classes} classes, input 1x3x{height}x{width}")
    table.add_column("model")
    table.add_column("parameters", justify="right")
    table.add_column("GMac (ptflops, paper's FLOPs)", justify="right")
    table.add_column("torch GFLOPs (FlopCounterMode)", justify="right")
    for r in rows:
        table.add_row(r["name"], f"{r['params']:,}", f"{r['gmac']:.3f}", f"{r['torch_gflops']:.3f}")
    out = Console(highlight=False)
    if not out.is_terminal:
        out = Console(highlight=False, width=160)
    out.print(table)


@app.command("train")
def train_cmd(
    dataset: Path = typer.Argument(..., help="Dataset folder (build-splits layout)."),
    out: Path = typer.Argument(..., help="Output folder: checkpoint.pt and train.json."),
    model: str = option(TrainConfig, "model"),
    modules: str | None = typer.Option(None, "--modules", help="DABNet module counts M,N (e.g. 2,4)."),
    epochs: int = option(TrainConfig, "epochs"),
    batch_size: int = option(TrainConfig, "batch_size"),
    size: str | None = option(TrainConfig, "size", default=None, help="Training size HxW (default: the images' own)."),
    crop: str | None = option(TrainConfig, "crop", default=None, help="HxW. " + TrainConfig.doc("crop")),
    device: str = option(TrainConfig, "device"),
    workers: int | None = option(TrainConfig, "workers"),
    threads: int | None = option(TrainConfig, "threads"),
    seed: int = option(TrainConfig, "seed"),
    memory_budget: float = option(TrainConfig, "memory_budget"),
    amp: str = option(TrainConfig, "amp"),
    class_weight_c: float = option(TrainConfig, "class_weight_c"),
    init: Path | None = option(TrainConfig, "init"),
    no_augment: bool = typer.Option(False, "--no-augment", help="No scale/flip/brightness augmentation."),
    no_validate: bool = typer.Option(False, "--no-validate", help="Do not evaluate the val split each epoch."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/checkpoint.pt."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run in OUT."),
) -> None:
    """Train a segmentation network with the paper's recipe (under torchrun: DistributedDataParallel)."""
    from ctem.seg.train import train

    options = {"modules": list(_ints(modules, "modules"))} if modules else {}
    config = TrainConfig(
        model=model, options=options, epochs=epochs, batch_size=batch_size, size=parse_size(size),
        crop=parse_size(crop, "crop"), device=device, workers=workers, threads=threads, seed=seed,
        augment=not no_augment, validate=not no_validate,
        memory_budget=memory_budget, amp=amp, class_weight_c=class_weight_c, init=None if init is None else str(init),
    )
    train(dataset, out, config=config, resume=resume, overwrite=overwrite)


def show_benchmark(report: BenchmarkReport) -> None:
    """The study's tables: the main columns, then the per-class IoU, and the legend."""
    if is_quiet():
        return
    data = report.to_json()
    head, body = columns(data)
    n_class = len(report.classes)
    n_main = len(head) - n_class
    n_key = n_main - 4 - len(report.profile["devices"])  # the identifying columns
    for title, cols in (
        (f"benchmark-models --study {report.study}", list(range(n_main))),
        ("test IoU per class (%)", list(range(n_key)) + list(range(n_main, len(head)))),
    ):
        table = Table(title=title)
        for i in cols:
            table.add_column(head[i], justify="left" if head[i] in NAME_COLUMNS else "right")
        for row in body:
            table.add_row(*(row[i] for i in cols))
        console.print(table)
    for ln in legend(data):
        console.print(ln, soft_wrap=True)


@app.command("benchmark-models")
def benchmark_cmd(
    dataset: Path = typer.Argument(..., help="Dataset folder (build-splits layout)."),
    out: Path = typer.Argument(..., help="Output folder: benchmark.json, table.md, pictures, runs/."),
    models: str | None = option(
        BenchmarkConfig, "models", help="Comma-separated model names (default: all for --study none, dabnet-lite for "
        "partial-ratio; blocks always runs DABNet's grid)."
    ),
    epochs: int = option(BenchmarkConfig, "epochs"),
    size: str | None = option(BenchmarkConfig, "size", default=None,
                              help="Training/evaluation size HxW (default: the images' own)."),
    crop: str | None = option(BenchmarkConfig, "crop", default=None, help="HxW. " + BenchmarkConfig.doc("crop")),
    device: str = option(BenchmarkConfig, "device"),
    study: str = option(BenchmarkConfig, "study"),
    batch_size: int = option(BenchmarkConfig, "batch_size"),
    workers: int | None = option(BenchmarkConfig, "workers"),
    threads: int | None = option(BenchmarkConfig, "threads"),
    seed: int = option(BenchmarkConfig, "seed"),
    ratio_images: int = option(BenchmarkConfig, "ratio_images"),
    ratios: str = option(BenchmarkConfig, "ratios", default=_RATIOS),
    profile_size: str = option(BenchmarkConfig, "profile_size", default=_PROFILE_SIZE,
                               help="Size HxW for FLOPs and FPS."),
    fps_repeats: int = option(BenchmarkConfig, "fps_repeats"),
    cluster: str | None = option(BenchmarkConfig, "cluster"),
    no_augment: bool = typer.Option(False, "--no-augment"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Train and evaluate models on DATASET; write the comparison (Table V), the blocks study (Table IV) or
    the partial-ratio study (Fig. 11) to OUT."""
    from ctem.seg.benchmark import benchmark_models

    config = BenchmarkConfig(
        models=tuple(m.strip() for m in models.split(",") if m.strip()) if models else None,
        study=study, epochs=epochs, size=parse_size(size), crop=parse_size(crop, "crop"),
        device=device, batch_size=batch_size, seed=seed,
        workers=workers, threads=threads, augment=not no_augment, ratio_images=ratio_images,
        ratios=parse_floats(ratios, "ratios"),
        profile_size=parse_size(profile_size, "profile_size"),  # type: ignore[arg-type]
        fps_repeats=fps_repeats, cluster=cluster,
    )
    report = benchmark_models(dataset, out, config=config, overwrite=overwrite)
    if not is_quiet():
        show_benchmark(report)
