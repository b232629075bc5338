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

Runs go one after the other in this process, or, with ``config.cluster`` (or ``CTEM_CLUSTER``), one task per
run (one model, one blocks setting, one ratio) on a Dask cluster whose workers share the file system; a task
asks for the worker resource ``GPU`` when the device is CUDA. Every run writes into the temporary ``OUT``,
renamed into place once all have finished; the files are those of a local run except the timings (train
seconds, loader share, latency and FPS, in ``benchmark.json``, ``table.md``, ``train.json`` and the history
in ``checkpoint.pt``).

Nothing is printed but progress: the tables (:mod:`ctem.seg.benchmark_table`) are the command line's to show.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from ctem.console import info, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite, write_bytes
from ctem.io.schema import write_json
from ctem.parallel import Task, resolve_cluster, run_tasks
from ctem.seg.benchmark_table import fmt, markdown_table
from ctem.seg.config import BLOCKS_GRID, RATIOS, STUDIES, BenchmarkConfig
from ctem.seg.data import EvalSet, Sample, SegDataset, collate_eval, loader_options, native_size, open_dataset
from ctem.seg.metrics import evaluate, jsonable, scores
from ctem.seg.profile import profile_in_fresh_process, profile_model, resolve_device
from ctem.seg.train import TrainConfig, train
from ctem.stage import ParamError, Report, check_value, not_in_json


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
    from ctem.seg.models import names

    if study == "none":
        return tuple(names())
    if study == "blocks":
        return ("dabnet",)
    return ("dabnet-lite",)


def check_models(models: tuple[str, ...]) -> None:
    """Unknown model names are a CtemError listing the known ones; at least one is needed."""
    from ctem.seg.models import check_names

    check_names(models)
    if not models:
        raise ParamError("models", "must name at least one model")


def partial_ratio_selection(
    samples: list[Sample], n_images: int, ratios: tuple[float, ...], seed: int = 0
) -> dict[float, list[tuple[Sample, str]]]:
    """Training sets of the partial-ratio study.

    From the train samples with both a full and a partial label, ``min(n_images, available)`` are drawn
    (seeded); for each ratio r (percent) the first ``round(n * r / 100)`` of a seeded order of them use
    their full label and the rest their partial mask. Returns ``{r: [(sample, "full" | "partial"), ...]}``
    in the same sample order for every r.
    """
    eligible = [s for s in samples if s.split == "train" and s.full_annotation and s.partial_annotation]
    if not eligible:
        raise CtemError(
            "partial-ratio study: no train sample has both full_annotation and partial_annotation in splits.json"
        )
    check_value("ratio_images", n_images, {"ge": 1})
    check_value("ratios", tuple(ratios), {"ge": 0, "le": 100})
    rng = np.random.default_rng(seed)
    n = min(n_images, len(eligible))
    chosen_idx = np.sort(rng.permutation(len(eligible))[:n])
    chosen = [eligible[i] for i in chosen_idx]
    order = rng.permutation(n)
    out: dict[float, list[tuple[Sample, str]]] = {}
    for r in ratios:
        n_full = int(np.floor(n * r / 100.0 + 0.5))
        full = set(order[:n_full].tolist())
        out[r] = [(s, "full" if i in full else "partial") for i, s in enumerate(chosen)]
    return out


def selection_items(selection: list[tuple[Sample, str]]) -> list[tuple[Path, Path]]:
    """The (image, label) pairs of a partial-ratio training set: each sample's full label or partial mask."""
    return [(s.image, s.full_annotation if kind == "full" else s.partial_annotation) for s, kind in selection]


@dataclass(frozen=True)
class _RunSpec:
    """One run of a benchmark: one model (one blocks setting, one ratio) trained, evaluated and profiled."""

    name: str
    model: str
    options: dict[str, Any]
    batch_size: int
    items: list[tuple[Path, Path]] | None = None  #: the training set (None: the train split)
    pictures: bool = True  #: write confusion_<name>.png and predictions_<name>.png

    @property
    def profile_key(self) -> str:
        """Runs of the same network share one profile (the blocks study's (2, 2) at two batch sizes)."""
        return f"{self.model}:{sorted(self.options.items())}"


PROFILE_FIELDS = ("params", "gmac", "torch_gflops", "latency_ms", "fps")
"""The fields of a run that come from the profile of its network."""


def profile_devices(device: str) -> tuple[str, ...]:
    """The devices FPS is measured on: the CPU, and CUDA when this machine has it or the runs train on it (on a
    cluster the workers, not this machine, need it)."""
    return ("cpu", "cuda") if torch.cuda.is_available() or device.startswith("cuda") else ("cpu",)


class _Runner:
    """Trains, evaluates and profiles the runs of one benchmark."""

    def __init__(self, ds: SegDataset, out: Path, config: BenchmarkConfig, size: tuple[int, int],
                 devices: tuple[str, ...], validate: bool = False) -> None:
        self.ds, self.out, self.config, self.size = ds, out, config, size
        self.validate = validate  #: validation mIoU after each epoch (in each run's history)
        self.test = ds.split("test")
        self.test_set = EvalSet([(s.image, s.annotation) for s in self.test], size, ds.classes)
        self.profiles: dict[str, dict[str, Any]] = {}
        self.devices = devices

    def overlay_indices(self) -> list[int]:
        """Test samples shown in the predictions pictures: spread evenly over the split."""
        n = len(self.test_set)
        return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(self.config.overlays, n))})

    def profile(self, model: str, options: dict[str, Any]) -> dict[str, Any]:
        key = _RunSpec("", model, options, 1).profile_key
        if key not in self.profiles:
            h, w = self.config.profile_size
            where = "in a fresh process" if self.config.fresh_process else "in this process"
            info(f"profiling {model} {options or ''} at {h}x{w} {where}")
            profiler = profile_in_fresh_process if self.config.fresh_process else profile_model
            self.profiles[key] = profiler(
                model,
                self.ds.classes.num_classes,
                h,
                w,
                options,
                self.devices,
                self.config.fps_warmup,
                self.config.fps_repeats,
                self.config.profile_threads,
            )
        return self.profiles[key]

    def run(self, spec: _RunSpec, profile: bool = True) -> dict[str, Any]:
        """Train, evaluate and (``profile``) profile one run; its row of ``benchmark.json`` (without ``profile``
        the profile fields are None, for the caller to fill from the run that profiled the same network)."""
        cfg = self.config
        name, model, options, batch_size, items = spec.name, spec.model, spec.options, spec.batch_size, spec.items
        info(f"run {name}: {model} {options or ''} batch {batch_size}, {cfg.epochs} epoch(s) at "
             f"{self.size[0]}x{self.size[1]} on {cfg.device}", style="bold")
        workers = cfg.workers
        if workers != 0 and multiprocessing.current_process().daemon:
            # a Dask worker (a daemonic process) may not start loader processes; the batches, and so the bytes,
            # do not depend on the number of loader workers
            if workers:
                info(f"run {name}: loading in the worker process itself (it may not start loader processes)")
            workers = 0
        tc = TrainConfig(
            model=model,
            options=options,
            epochs=cfg.epochs,
            batch_size=batch_size,
            size=self.size,
            augment=cfg.augment,
            seed=cfg.seed,
            device=cfg.device,
            workers=workers,
            threads=cfg.threads,
            validate=self.validate,
        )
        result = train(self.ds, self.out / "runs" / name, config=tc, items=items)
        loader = DataLoader(
            self.test_set,
            batch_size=4,
            **loader_options(workers or 0),
            collate_fn=collate_eval,
        )
        cm, kept = evaluate(result.model, loader, self.ds.classes.num_classes, resolve_device(cfg.device),
                            self.ds.classes.ignore_index, keep=self.overlay_indices() if spec.pictures else ())
        sc = scores(cm)
        row: dict[str, Any] = {
            "name": name,
            "model": model,
            "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()},
            "batch_size": batch_size,
            "train_images": len(items) if items is not None else len(self.ds.split("train")),
            "epochs": cfg.epochs,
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
            prof = self.profile(model, options)
            row.update(params=prof["params"], gmac=prof["gmac"], torch_gflops=prof["torch_gflops"],
                       latency_ms={d: v["median_ms"] for d, v in prof["latency"].items()},
                       fps={d: v["fps"] for d, v in prof["latency"].items()})
        if spec.pictures:
            from ctem.seg.plots import plot_confusion, plot_predictions

            names = self.ds.classes.names
            plot_confusion(cm, names, self.out / f"confusion_{name}.png",
                           f"{name}: confusion on the test split (% of each true class)")
            plot_predictions(
                [self.test_set.image(k["index"]) for k in kept],
                [self.test_set.label(k["index"]) for k in kept],
                [k["pred"] for k in kept],
                self.ds.classes,
                self.out / f"predictions_{name}.png",
                f"{name}: test predictions",
            )
        if profile:
            info(f"run {name}: test mIoU {fmt(row['miou'], 100)} %, {row['params']:,} params, "
                 f"{row['gmac']:.2f} GMac, {row['fps']['cpu']:.1f} FPS (cpu)")
        return row


def _run_task(dataset: str, out: str, config: BenchmarkConfig, size: tuple[int, int], devices: tuple[str, ...],
              spec: _RunSpec, profile: bool, validate: bool = False) -> dict[str, Any]:
    """A cluster task: one run, its outputs written into ``out`` (the benchmark's temporary folder, shared)."""
    runner = _Runner(open_dataset(dataset), Path(out), config, size, devices, validate)
    return runner.run(spec, profile)


def _run_all(runner: _Runner, specs: list[_RunSpec]) -> list[dict[str, Any]]:
    """The rows of ``specs``, in their order: run one after the other here, or one task per run on the Dask
    cluster ``config.cluster`` (a task asks for a ``GPU`` worker resource when the runs train on CUDA). Each
    network is profiled once (its first run) and its later runs share that profile, as here."""
    config = runner.config
    first: dict[str, int] = {}
    for i, s in enumerate(specs):
        first.setdefault(s.profile_key, i)
    cluster = resolve_cluster(config.cluster)
    if cluster is None:
        return [runner.run(s) for s in specs]
    gpu = {"GPU": 1} if config.device.startswith("cuda") else None
    tasks = [Task(f"run {s.name}", (str(runner.ds.root), str(runner.out), config, runner.size, runner.devices, s,
                                    first[s.profile_key] == i, runner.validate), resources=gpu)
             for i, s in enumerate(specs)]
    rows = list(run_tasks(_run_task, tasks, cluster=cluster, description="benchmark runs",
                          shared=[runner.out, runner.ds.root]))
    for i, (s, row) in enumerate(zip(specs, rows, strict=True)):
        j = first[s.profile_key]
        if j != i:
            row.update({k: rows[j][k] for k in PROFILE_FIELDS})
    return rows


def _run_name(model: str, options: dict[str, Any], batch: int | None = None, ratio: float | None = None) -> str:
    name = model
    if "modules" in options:
        m, n = options["modules"]
        name += f"-m{m}n{n}"
    if batch is not None:
        name += f"-b{batch}"
    if ratio is not None:
        name += f"-full{ratio:g}"
    return name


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
            warn(f"study blocks runs DABNet's (M, N) grid; ignoring models {', '.join(non_dab)}")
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

    with atomic_dir(out_dir, overwrite) as tmp:
        runner = _Runner(ds, tmp, config, size, profile_devices(config.device), validate)
        if config.study == "none":
            rows = _run_all(runner, [_RunSpec(_run_name(m, {}), m, {}, config.batch_size) for m in models])
            pictures = _pictures(rows)
        elif config.study == "blocks":
            rows = _blocks_study(runner)
            pictures = _pictures(rows)
        else:
            assert selections is not None
            rows = _partial_ratio_study(runner, models, selections)
            pictures = ["partial_ratio.png"]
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
        write_bytes(tmp / "table.md", markdown_table(report).encode())
    info(f"wrote {out_dir / 'benchmark.json'}, {out_dir / 'table.md'} and {len(pictures)} picture(s)")
    return report


def _blocks_study(runner: _Runner) -> list[dict[str, Any]]:
    """DABNet's (M, N) grid of Table IV."""
    specs = [_RunSpec(_run_name("dabnet", {"modules": (m, n)}, b), "dabnet", {"modules": (m, n)}, b)
             for m, n, b in BLOCKS_GRID]
    rows = _run_all(runner, specs)
    for (m, n, _), row in zip(BLOCKS_GRID, rows, strict=True):
        row["modules"] = [m, n]
    return rows


def _pictures(rows: list[dict[str, Any]]) -> list[str]:
    """The pictures of the studies none and blocks: each run's confusion and predictions, in run order."""
    return [f"{kind}_{row['name']}.png" for row in rows for kind in ("confusion", "predictions")]


def _partial_ratio_study(runner: _Runner, models: tuple[str, ...],
                         selections: dict[float, list[tuple[Sample, str]]]) -> list[dict[str, Any]]:
    """Each model trained on each fully labelled share; the curve of Fig. 11."""
    config = runner.config
    runs = [(m, r, sel) for m in models for r, sel in selections.items()]
    rows = _run_all(runner, [_RunSpec(_run_name(m, {}, ratio=r), m, {}, config.batch_size, selection_items(sel),
                                      pictures=False) for m, r, sel in runs])
    curves: dict[str, tuple[list[float], list[float]]] = {m: ([], []) for m in models}
    for (m, r, sel), row in zip(runs, rows, strict=True):
        n_full = sum(1 for _, kind in sel if kind == "full")
        row.update(full_ratio=float(r), n_full=n_full, n_partial=len(sel) - n_full)
        if row["miou"] is not None:
            curves[m][0].append(float(r))
            curves[m][1].append(100.0 * row["miou"])
    from ctem.seg.plots import plot_ratio_curve

    n = len(next(iter(selections.values())))
    plot_ratio_curve(curves, runner.out / "partial_ratio.png",
                     f"test mIoU vs fully labelled share ({n} training images, {config.epochs} epochs)")
    return rows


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
    profile_size: tuple[int, int] = (540, 960),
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
    "check_models",
    "default_models",
    "partial_ratio_selection",
    "run_demo_benchmark",
    "selection_items",
]
