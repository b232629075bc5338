"""``ctem benchmark-models``: train and evaluate segmentation networks on a dataset and compare them.

Studies:

* ``none``: every listed model trained with the same recipe and evaluated on the test split; the columns
  of the paper's Table V (mIoU, Params (M), FLOPs (G), FPS) plus torch's FLOP count and per-class IoU;
* ``blocks``: DABNet's (M, N) grid of Table IV: (3, 6), (2, 4), (2, 2) at batch 4 and (2, 2) at batch 8;
* ``partial-ratio``: a training set of a fixed number of train images (500, or all that have both a full
  and a partial label when fewer) in which 0, 10, 20, 40, 60, 80, 100 % use their full label and the rest
  their partial mask (nested: each share's fully labelled images include the smaller share's); the curve of
  Fig. 11 and its table.

``OUT`` (written atomically; ``--overwrite`` to replace): ``benchmark.json`` (schema ``benchmark``),
``table.md``, ``confusion_<run>.png`` (Fig. 8) and ``predictions_<run>.png`` (Fig. 9) per run (studies
``none`` and ``blocks``), ``partial_ratio.png`` (Fig. 11), and ``runs/<run>/`` with each run's
``checkpoint.pt`` and ``train.json``.

FLOPs (G) is the ptflops multiply-add count (the paper's convention), torch GFLOPs is
``FlopCounterMode`` (2 per multiply-add); both and FPS are measured at ``profile_size`` (540x960 by
default) whatever the training size, FPS in a fresh process per model (CPU, and CUDA when present).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from ctem.console import console, info, is_quiet, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite, write_bytes
from ctem.io.schema import write_json
from ctem.seg.data import EvalSet, Sample, SegDataset, collate_eval, loader_options, native_size, open_dataset
from ctem.seg.metrics import evaluate, jsonable, scores
from ctem.seg.profile import profile_in_fresh_process, profile_model, resolve_device
from ctem.seg.train import TrainConfig, train

STUDIES = ("none", "blocks", "partial-ratio")
#: Table IV: (M, N, batch size)
BLOCKS_GRID: tuple[tuple[int, int, int], ...] = ((3, 6, 4), (2, 4, 4), (2, 2, 4), (2, 2, 8))
RATIOS: tuple[float, ...] = (0, 10, 20, 40, 60, 80, 100)


@dataclass
class BenchmarkConfig:
    """Options of :func:`benchmark_models`; ``models`` None means the study's default."""

    models: tuple[str, ...] | None = None
    study: str = "none"
    epochs: int = 100
    size: tuple[int, int] | None = None  #: training/evaluation size (H, W); None = the images' own size
    device: str = "cpu"
    batch_size: int = 8
    seed: int = 0
    workers: int = 2
    threads: int | None = None
    augment: bool = True
    ratio_images: int = 500
    ratios: tuple[float, ...] = RATIOS
    profile_size: tuple[int, int] = (540, 960)
    profile_threads: int = 2
    fps_warmup: int = 3
    fps_repeats: int = 10
    overlays: int = 4  #: test images in each predictions picture
    fresh_process: bool = True  #: profile each model in a new Python process (False: in this one, faster)
    note: str = ""  #: a line printed above the table (e.g. that the budget is a toy one)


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
    """Unknown model names are a CtemError listing the known ones."""
    from ctem.seg.models import names

    known = names()
    bad = [m for m in models if m not in known]
    if bad:
        raise CtemError(f"unknown model(s) {', '.join(bad)}; known models: {', '.join(known)}")
    if not models:
        raise CtemError("no models to benchmark (--models is empty)")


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
    if n_images < 1:
        raise CtemError(f"--ratio-images must be at least 1, got {n_images}")
    bad = [r for r in ratios if not 0 <= r <= 100]
    if bad:
        raise CtemError(f"--ratios must be percentages in 0..100, got {bad}")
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


def _items(selection: list[tuple[Sample, str]]) -> list[tuple[Path, Path]]:
    return [(s.image, s.full_annotation if kind == "full" else s.partial_annotation) for s, kind in selection]


def _fmt(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v * scale:.{digits}f}"


class _Runner:
    """Trains, evaluates and profiles the runs of one benchmark."""

    def __init__(self, ds: SegDataset, out: Path, config: BenchmarkConfig, size: tuple[int, int]) -> None:
        self.ds, self.out, self.config, self.size = ds, out, config, size
        self.test = ds.split("test")
        self.test_set = EvalSet([(s.image, s.annotation) for s in self.test], size, ds.classes)
        self.profiles: dict[str, dict[str, Any]] = {}
        self.devices = ("cpu", "cuda") if torch.cuda.is_available() else ("cpu",)
        self.pictures: list[str] = []

    def overlay_indices(self) -> list[int]:
        """Test samples shown in the predictions pictures: spread evenly over the split."""
        n = len(self.test_set)
        return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(self.config.overlays, n))})

    def profile(self, model: str, options: dict[str, Any]) -> dict[str, Any]:
        key = f"{model}:{sorted(options.items())}"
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

    def run(
        self,
        name: str,
        model: str,
        options: dict[str, Any],
        batch_size: int,
        items: list[tuple[Path, Path]] | None = None,
        pictures: bool = True,
    ) -> dict[str, Any]:
        cfg = self.config
        info(f"[bold]run {name}[/bold]: {model} {options or ''} batch {batch_size}, {cfg.epochs} epoch(s) at "
             f"{self.size[0]}x{self.size[1]} on {cfg.device}")
        tc = TrainConfig(
            model=model,
            options=options,
            epochs=cfg.epochs,
            batch_size=batch_size,
            size=self.size,
            augment=cfg.augment,
            seed=cfg.seed,
            device=cfg.device,
            workers=cfg.workers,
            threads=cfg.threads,
            validate=False,
        )
        result = train(self.ds, self.out / "runs" / name, tc, items=items)
        loader = DataLoader(
            self.test_set,
            batch_size=4,
            **loader_options(cfg.workers),
            collate_fn=collate_eval,
        )
        cm, kept = evaluate(result.model, loader, self.ds.classes.num_classes, resolve_device(cfg.device),
                            self.ds.classes.ignore_index, keep=self.overlay_indices() if pictures else ())
        sc = scores(cm)
        prof = self.profile(model, options)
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
            "params": prof["params"],
            "gmac": prof["gmac"],
            "torch_gflops": prof["torch_gflops"],
            "latency_ms": {d: v["median_ms"] for d, v in prof["latency"].items()},
            "fps": {d: v["fps"] for d, v in prof["latency"].items()},
            "checkpoint": f"runs/{name}/checkpoint.pt",
            "full_ratio": None,
            "n_full": None,
            "n_partial": None,
        }
        if pictures:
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
            self.pictures += [f"confusion_{name}.png", f"predictions_{name}.png"]
        info(f"run {name}: test mIoU {_fmt(row['miou'], 100)} %, {row['params']:,} params, "
             f"{row['gmac']:.2f} GMac, {row['fps']['cpu']:.1f} FPS (cpu)")
        return row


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
    dataset_dir: Path | str, out_dir: Path | str, config: BenchmarkConfig, overwrite: bool = False
) -> dict[str, Any]:
    """Run the benchmark ``config.study`` on the dataset at ``dataset_dir``; write ``out_dir``; return the
    contents of ``benchmark.json``."""
    if config.study not in STUDIES:
        raise CtemError(f"--study must be one of {', '.join(STUDIES)}, got {config.study!r}")
    models = tuple(config.models) if config.models else default_models(config.study)
    check_models(models)
    if config.study == "blocks":
        non_dab = [m for m in models if m not in ("dabnet", "dabnet-lite")]
        if non_dab:
            warn(f"--study blocks runs DABNet's (M, N) grid; ignoring --models {', '.join(non_dab)}")
    if config.epochs < 1:
        raise CtemError(f"--epochs must be at least 1, got {config.epochs}")
    resolve_device(config.device)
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
        runner = _Runner(ds, tmp, config, size)
        rows: list[dict[str, Any]] = []
        if config.study == "none":
            for m in models:
                rows.append(runner.run(_run_name(m, {}), m, {}, config.batch_size))
        elif config.study == "blocks":
            for m, n, b in BLOCKS_GRID:
                opts = {"modules": (m, n)}
                row = runner.run(_run_name("dabnet", opts, b), "dabnet", opts, b)
                row["modules"] = [m, n]
                rows.append(row)
        else:
            assert selections is not None
            curves: dict[str, tuple[list[float], list[float]]] = {}
            for m in models:
                xs, ys = [], []
                for r, sel in selections.items():
                    row = runner.run(_run_name(m, {}, ratio=r), m, {}, config.batch_size, _items(sel), pictures=False)
                    n_full = sum(1 for _, kind in sel if kind == "full")
                    row.update(full_ratio=float(r), n_full=n_full, n_partial=len(sel) - n_full)
                    rows.append(row)
                    if row["miou"] is not None:
                        xs.append(float(r))
                        ys.append(100.0 * row["miou"])
                curves[m] = (xs, ys)
            from ctem.seg.plots import plot_ratio_curve

            n = len(next(iter(selections.values())))
            plot_ratio_curve(curves, tmp / "partial_ratio.png",
                             f"test mIoU vs fully labelled share ({n} training images, {config.epochs} epochs)")
            runner.pictures.append("partial_ratio.png")

        result = {
            "version": 1,
            "study": config.study,
            "dataset": str(ds.root),
            "classes": ds.classes.names,
            "budget": {
                "epochs": config.epochs,
                "size": list(size),
                "device": config.device,
                "batch_size": config.batch_size,
                "seed": config.seed,
                "augment": config.augment,
                "note": config.note,
            },
            "profile": {
                "size": list(config.profile_size),
                "cpu_threads": config.profile_threads,
                "warmup": config.fps_warmup,
                "repeats": config.fps_repeats,
                "devices": list(runner.devices),
            },
            "runs": rows,
            "files": {"table": "table.md", "pictures": runner.pictures},
        }
        write_json(tmp / "benchmark.json", result, "benchmark")
        text = markdown_table(result)
        write_bytes(tmp / "table.md", text.encode())
    show_table(result)
    info(f"wrote {out_dir / 'benchmark.json'}, {out_dir / 'table.md'} and {len(runner.pictures)} picture(s)")
    return result


def _columns(result: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the study's table (strings)."""
    study = result["study"]
    devices = result["profile"]["devices"]
    classes = result["classes"]
    head: list[str]
    if study == "blocks":
        head = ["M", "N", "Batch-size"]
    elif study == "partial-ratio":
        head = ["Model", "Full (%)", "Full imgs", "Partial imgs"]
    else:
        head = ["Method"]
    head += ["mIoU (%)", "Params (M)", "FLOPs (G)", "torch GFLOPs"]
    head += [f"FPS ({d})" for d in devices]
    head += [f"IoU {c}" for c in classes]
    body = []
    for r in result["runs"]:
        if study == "blocks":
            cells = [str(r["modules"][0]), str(r["modules"][1]), str(r["batch_size"])]
        elif study == "partial-ratio":
            cells = [r["model"], f"{r['full_ratio']:g}", str(r["n_full"]), str(r["n_partial"])]
        else:
            cells = [r["name"]]
        cells += [_fmt(r["miou"], 100), f"{r['params'] / 1e6:.2f}", f"{r['gmac']:.2f}", f"{r['torch_gflops']:.2f}"]
        cells += [_fmt(r["fps"].get(d)) for d in devices]
        cells += [_fmt(v, 100) for v in r["iou"]]
        body.append(cells)
    return head, body


def _legend(result: dict[str, Any]) -> list[str]:
    b, p = result["budget"], result["profile"]
    ph, pw = p["size"]
    lines = [
        f"Dataset {result['dataset']}; trained {b['epochs']} epoch(s) at {b['size'][0]}x{b['size'][1]} on "
        f"{b['device']}, batch {b['batch_size']}, seed {b['seed']}, augmentation {'on' if b['augment'] else 'off'}; "
        "evaluated on the test split (mIoU and IoU in the mmsegmentation convention).",
        f"FLOPs (G): ptflops multiply-adds at {ph}x{pw} (the paper's convention); torch GFLOPs: FlopCounterMode "
        f"(2 per multiply-add). FPS: batch 1 at {ph}x{pw}, median of {p['repeats']} after {p['warmup']} warm-up, "
        f"fresh process per model, CPU with {p['cpu_threads']} threads; timings on a shared machine are noisy.",
    ]
    if b["note"]:
        lines.insert(0, f"**{b['note']}**")
    return lines


def markdown_table(result: dict[str, Any]) -> str:
    """The study's table as Markdown, with its budget and conventions."""
    title = {"none": "Comparison of segmentation models (cf. Table V)",
             "blocks": "DABNet with different DAB module counts (cf. Table IV)",
             "partial-ratio": "Full vs partial annotation (cf. Fig. 11)"}[result["study"]]
    head, body = _columns(result)
    lines = [f"# {title}", ""] + [ln + "\n" for ln in _legend(result)]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---" for _ in head) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def show_table(result: dict[str, Any]) -> None:
    """Print the study's table to the console (unless quiet): the main columns, then per-class IoU."""
    if is_quiet():
        return
    from rich.table import Table

    head, body = _columns(result)
    n_class = len(result["classes"])
    n_main = len(head) - n_class
    n_key = n_main - 4 - len(result["profile"]["devices"])  # the identifying columns
    for title, cols in (
        (f"benchmark-models --study {result['study']}", list(range(n_main))),
        ("test IoU per class (%)", list(range(n_key)) + list(range(n_main, len(head)))),
    ):
        table = Table(title=title)
        for i in cols:
            table.add_column(head[i], justify="left" if head[i] in ("Method", "Model") else "right")
        for row in body:
            table.add_row(*(row[i] for i in cols))
        console.print(table)
    for ln in _legend(result):
        console.print(ln, soft_wrap=True)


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
) -> dict[str, Any]:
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
    return benchmark_models(dataset_dir, out_dir, config, overwrite=overwrite)


__all__ = [
    "BLOCKS_GRID",
    "RATIOS",
    "STUDIES",
    "BenchmarkConfig",
    "benchmark_models",
    "check_models",
    "default_models",
    "markdown_table",
    "partial_ratio_selection",
    "run_demo_benchmark",
]
