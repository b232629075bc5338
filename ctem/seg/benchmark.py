"""``ctem benchmark-models``: train and evaluate segmentation networks on a dataset and compare them.

Studies:

* ``none``: every listed model trained with the same recipe and evaluated on the test split; the columns
  of the paper's Table V (mIoU, Params (M), FLOPs (G), FPS) plus torch's FLOP count and per-class IoU;
* ``blocks``: DABNet's (M, N) grid of Table IV: (3, 6), (2, 4), (2, 2) at batch 4 and (2, 2) at batch 8;
* ``partial-ratio``: a training set of a fixed number of train images (500, or all that have both a full
  and a partial label when fewer) in which 0, 10, 20, 40, 60, 80, 100 % use their full label and the rest
  their partial mask (nested: each share's fully labelled images include the smaller share's); the curve of
  Fig. 11 and its table.

``OUT`` (written atomically; ``overwrite`` to replace): ``benchmark.json`` (schema ``benchmark``: the
:class:`BenchmarkReport`),
``table.md``, ``confusion_<run>.png`` (Fig. 8) and ``predictions_<run>.png`` (Fig. 9) per run (studies
``none`` and ``blocks``), ``partial_ratio.png`` (Fig. 11), and ``runs/<run>/`` with each run's
``checkpoint.pt`` and ``train.json``.

FLOPs (G) is the ptflops multiply-add count (the paper's convention), torch GFLOPs is
``FlopCounterMode`` (2 per multiply-add); both and FPS are measured at ``profile_size`` (540x960 by
default) whatever the training size, FPS in a fresh process per model (CPU, and CUDA when present).

The runs are the shared plan's (:func:`ctem.seg.benchmark_plan.plan_runs` without a budget: the studies'
no-budget case) and the shared runner trains, evaluates and profiles them
(:class:`ctem.seg.benchmark_runner.Runner`). Runs go one after the other in this process, or, with
``config.cluster`` (or ``CTEM_CLUSTER``), one task per run (one model, one blocks setting, one ratio) on a Dask
cluster whose workers share the file system; a task asks for the worker resource ``GPU`` when the device is CUDA.
Every run writes into the temporary ``OUT``, renamed into place once all have finished; the files are those of a
local run except the timings (train seconds, loader share, latency and FPS, in ``benchmark.json``, ``table.md``,
``train.json`` and the history in ``checkpoint.pt``).

Nothing is printed but progress: the tables (:mod:`ctem.seg.benchmark_table`) are the command line's to show.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite, write_bytes
from ctem.io.schema import write_json
from ctem.parallel import Task, resolve_cluster, run_tasks
from ctem.seg.benchmark_plan import STUDY_TABLES, RunPlan, plan_runs
from ctem.seg.benchmark_runner import (
    PROFILE_FIELDS,
    Runner,
    partial_ratio_selection,
    profile_devices,
    profile_key,
    selection_items,
)
from ctem.seg.benchmark_table import fmt, markdown_table
from ctem.seg.config import BLOCKS_GRID, PROFILE_SIZE, RATIOS, STUDIES, BenchmarkConfig, RunSettings
from ctem.seg.data import native_size, open_dataset
from ctem.seg.metrics import jsonable
from ctem.seg.models import check_names, names
from ctem.seg.plots import plot_ratio_curve
from ctem.seg.profile import resolve_device
from ctem.stage import ParamError, Report, not_in_json

log = logging.getLogger(__name__)


@dataclass
class BenchmarkReport(Report):
    """What :func:`benchmark_models` did; :meth:`to_json` is the content of ``benchmark.json``."""

    version: int
    study: str
    dataset: str  #: the dataset folder
    classes: list[str]
    budget: dict[str, Any]  #: epochs, size, device, batch_size, seed, augment, note
    profile: dict[str, Any]  #: size, cpu_threads, warmup, repeats, devices
    runs: list[dict[str, Any]]  #: per run: its scores, confusion, complexity and speed
    files: dict[str, Any]  #: the table and the pictures written
    out: Path | None = not_in_json(None)  #: the benchmark folder


def default_models(study: str) -> tuple[str, ...]:
    """The models a study runs when none are given: all registered (Table V), DABNet (blocks), DABNet-Lite
    (partial-ratio)."""
    if study == "none":
        return tuple(names())
    if study == "blocks":
        return ("dabnet",)
    return ("dabnet-lite",)


def check_models(models: tuple[str, ...]) -> None:
    """Unknown model names are a CtemError listing the known ones; at least one is needed."""
    check_names(models)
    if not models:
        raise ParamError("models", "must name at least one model")


def benchmark_plan(config: BenchmarkConfig, models: tuple[str, ...]) -> list[RunPlan]:
    """The runs of ``config.study``: the shared plan of its one table, without a headline run or a budget."""
    return plan_runs((STUDY_TABLES[config.study],), batch_size=config.batch_size, models=models,
                     ratio_models=models, ratios=tuple(config.ratios))


def run_one(runner: Runner, plan: RunPlan, epochs: int, items: list[tuple[Path, Path]] | None = None,
            pictures: bool = True, profile: bool = True) -> dict[str, Any]:
    """Train, evaluate and (``profile``) profile one run of a benchmark; its row of ``benchmark.json`` (without
    ``profile`` the profile fields are None, for the caller to fill from the run that profiled the same network).
    ``pictures``: write ``confusion_<run>.png`` and ``predictions_<run>.png``."""
    s = runner.settings
    name, model, options = plan.name, plan.model, plan.options_dict
    log.info(f"run {name}: {model} {options or ''} batch {plan.batch_size}, {epochs} epoch(s) at "
             f"{runner.size[0]}x{runner.size[1]} on {s.device}")
    result = runner.train(plan, runner.out / "runs" / name, epochs=epochs, items=items)
    cm, sc, kept = runner.evaluate(result.model, pictures)
    row: dict[str, Any] = {
        "name": name,
        "model": model,
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()},
        "batch_size": plan.batch_size,
        "train_images": len(items) if items is not None else len(runner.ds.split("train")),
        "epochs": epochs,
        "train_seconds": result.seconds,
        "final_loss": result.history[-1]["loss"],
        "loader_share": float(np.mean([h["loader_share"] for h in result.history])),
        "miou": sc["miou"] if np.isfinite(sc["miou"]) else None,
        "pixel_accuracy": sc["pixel_accuracy"] if np.isfinite(sc["pixel_accuracy"]) else None,
        "mean_accuracy": sc["mean_accuracy"] if np.isfinite(sc["mean_accuracy"]) else None,
        "iou": jsonable(sc["iou"]),
        "recall": jsonable(sc["recall"]),
        "confusion": cm.tolist(),
        **dict.fromkeys(PROFILE_FIELDS),
        "checkpoint": f"runs/{name}/checkpoint.pt",
        "full_ratio": None,
        "n_full": None,
        "n_partial": None,
    }
    if profile:
        row.update(runner.profile(model, options))
    if pictures:
        runner.draw(name, cm, kept)
    if profile:
        log.info(f"run {name}: test mIoU {fmt(row['miou'], 100)} %, {row['params']:,} params, "
                 f"{row['gmac']:.2f} GMac, {row['fps']['cpu']:.1f} FPS (cpu)")
    return row


def _run_task(dataset: str, out: str, settings: RunSettings, size: tuple[int, int], devices: tuple[str, ...],
              plan: RunPlan, epochs: int, items: list[tuple[Path, Path]] | None, pictures: bool, profile: bool,
              validate: bool = False) -> dict[str, Any]:
    """A cluster task: one run, its outputs written into ``out`` (the benchmark's temporary folder, shared)."""
    runner = Runner(open_dataset(dataset), Path(out), settings, size, devices, validate)
    return run_one(runner, plan, epochs, items, pictures, profile)


def _run_all(runner: Runner, config: BenchmarkConfig, plans: list[RunPlan],
             items: dict[str, list[tuple[Path, Path]] | None], pictures: bool) -> list[dict[str, Any]]:
    """The rows of ``plans``, in their order: run one after the other here, or one task per run on the Dask
    cluster ``config.cluster`` (a task asks for a ``GPU`` worker resource when the runs train on CUDA). Each
    network is profiled once (its first run) and its later runs share that profile, as here."""
    first: dict[str, int] = {}
    for i, p in enumerate(plans):
        first.setdefault(profile_key(p.model, p.options_dict), i)
    cluster = resolve_cluster(config.cluster)
    if cluster is None:
        return [run_one(runner, p, config.epochs, items[p.name], pictures) for p in plans]
    gpu = {"GPU": 1} if config.device.startswith("cuda") else None
    tasks = [Task(f"run {p.name}", (str(runner.ds.root), str(runner.out), runner.settings, runner.size,
                                    runner.devices, p, config.epochs, items[p.name], pictures,
                                    first[profile_key(p.model, p.options_dict)] == i, runner.validate),
                  resources=gpu)
             for i, p in enumerate(plans)]
    rows = list(run_tasks(_run_task, tasks, cluster=cluster, description="benchmark runs",
                          shared=[runner.out, runner.ds.root]))
    for i, (p, row) in enumerate(zip(plans, rows, strict=True)):
        j = first[profile_key(p.model, p.options_dict)]
        if j != i:
            row.update({k: rows[j][k] for k in PROFILE_FIELDS})
    return rows


def benchmark_models(
    dataset_dir: Path | str, out_dir: Path | str, *, config: BenchmarkConfig, overwrite: bool = False,
    validate: bool = False,
) -> BenchmarkReport:
    """Run the benchmark ``config.study`` on the dataset at ``dataset_dir``; write ``out_dir``; return the
    report (the content of ``benchmark.json``). ``validate``: each run's history (``runs/<run>/train.json``) has
    the validation mIoU of every epoch."""
    models = tuple(config.models) if config.models else default_models(config.study)
    check_models(models)
    if config.study == "blocks":
        non_dab = [m for m in models if m not in ("dabnet", "dabnet-lite")]
        if non_dab:
            log.warning(f"study blocks runs DABNet's (M, N) grid; ignoring models {', '.join(non_dab)}")
    if resolve_cluster(config.cluster) is None or not config.device.startswith("cuda"):
        resolve_device(config.device)  # on a cluster the workers, not this machine, need CUDA
    out_dir = Path(out_dir)
    check_overwrite(out_dir, overwrite)
    ds = open_dataset(dataset_dir)
    if not ds.split("train"):
        raise CtemError(f"{ds.root}: the train split has no samples")
    if not ds.split("test"):
        raise CtemError(f"{ds.root}: the test split has no samples to evaluate on")
    selections = None
    if config.study == "partial-ratio":
        selections = partial_ratio_selection(ds.samples, config.ratio_images, tuple(config.ratios), config.seed)
    size = tuple(config.size) if config.size else native_size(ds.split("train")[0].image)
    size = (int(size[0]), int(size[1]))
    plans = benchmark_plan(config, models)
    items = {p.name: selection_items(selections[p.ratio]) if selections is not None and p.ratio is not None
             else None for p in plans}

    with atomic_dir(out_dir, overwrite) as tmp:
        runner = Runner(ds, tmp, RunSettings.of(config), size, profile_devices(config.device), validate)
        rows = _run_all(runner, config, plans, items, pictures=config.study != "partial-ratio")
        if config.study == "blocks":
            for p, row in zip(plans, rows, strict=True):
                row["modules"] = list(p.options_dict["modules"])
        if config.study == "partial-ratio":
            assert selections is not None
            _ratio_rows(runner, config, models, plans, rows, selections)
            pictures = ["partial_ratio.png"]
        else:
            pictures = [f"{kind}_{row['name']}.png" for row in rows for kind in ("confusion", "predictions")]
        report = BenchmarkReport(
            version=1,
            study=config.study,
            dataset=str(ds.root),
            classes=ds.classes.names,
            budget={
                "epochs": config.epochs,
                "size": list(size),
                "device": config.device,
                "batch_size": config.batch_size,
                "seed": config.seed,
                "augment": config.augment,
                "crop": list(config.crop) if config.crop is not None else None,
                "note": config.note,
            },
            profile={
                "size": list(config.profile_size),
                "cpu_threads": config.profile_threads,
                "warmup": config.fps_warmup,
                "repeats": config.fps_repeats,
                "devices": list(runner.devices),
            },
            runs=rows,
            files={"table": "table.md", "pictures": pictures},
            out=out_dir,
        )
        write_json(tmp / "benchmark.json", report.to_json(), "benchmark")
        write_bytes(tmp / "table.md", markdown_table(report.to_json()).encode())
    log.info(f"wrote {out_dir / 'benchmark.json'}, {out_dir / 'table.md'} and {len(pictures)} picture(s)")
    return report


def _ratio_rows(runner: Runner, config: BenchmarkConfig, models: tuple[str, ...], plans: list[RunPlan],
                rows: list[dict[str, Any]], selections: dict[float, list]) -> None:
    """The partial-ratio study's columns of each row, and the curve of Fig. 11 (``partial_ratio.png``)."""
    curves: dict[str, tuple[list[float], list[float]]] = {m: ([], []) for m in models}
    for p, row in zip(plans, rows, strict=True):
        sel = selections[p.ratio]
        n_full = sum(1 for _, kind in sel if kind == "full")
        row.update(full_ratio=float(p.ratio), n_full=n_full, n_partial=len(sel) - n_full)
        if row["miou"] is not None:
            curves[p.model][0].append(float(p.ratio))
            curves[p.model][1].append(100.0 * row["miou"])

    n = len(next(iter(selections.values())))
    plot_ratio_curve(curves, runner.out / "partial_ratio.png",
                     f"test mIoU vs fully labelled share ({n} training images, {config.epochs} epochs)")


def run_demo_benchmark(
    dataset_dir: Path | str,
    out_dir: Path | str,
    *,
    models: tuple[str, ...] = ("dabnet-lite", "dabnet"),
    epochs: int = 2,
    size: tuple[int, int] = (68, 120),
    device: str = "cpu",
    overwrite: bool = False,
    seed: int = 0,
    profile_size: tuple[int, int] = PROFILE_SIZE,
    fresh_process: bool = True,
    validate: bool = False,
) -> BenchmarkReport:
    """The demo's tiny benchmark: a few models, one or two epochs at a small size, no loader workers, FPS
    from 3 repeats at ``profile_size``; writes ``table.md``, ``benchmark.json`` and both pictures per model
    (``confusion_<model>.png`` like Fig. 8, ``predictions_<model>.png`` like Fig. 9) with a toy-budget note."""
    note = (f"Toy budget ({epochs} epoch(s) at {size[0]}x{size[1]} on {device}): these figures show the "
            "pipeline working and are not comparable with the paper's.")
    config = BenchmarkConfig(
        models=tuple(models), study="none", epochs=epochs, size=size, device=device, seed=seed, workers=0,
        fps_warmup=1, fps_repeats=3, overlays=3, note=note, profile_size=profile_size,
        fresh_process=fresh_process,
    )
    return benchmark_models(dataset_dir, out_dir, config=config, overwrite=overwrite, validate=validate)


__all__ = [
    "BLOCKS_GRID",
    "RATIOS",
    "STUDIES",
    "BenchmarkConfig",
    "BenchmarkReport",
    "benchmark_models",
    "benchmark_plan",
    "check_models",
    "default_models",
    "partial_ratio_selection",
    "run_demo_benchmark",
    "run_one",
    "selection_items",
]
