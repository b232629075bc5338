"""The runner that ``benchmark-models`` and the studies share (:class:`Runner`): one planned run
(:class:`ctem.seg.benchmark_plan.RunPlan`) trained (from scratch, or resumable within a time limit), evaluated on
the test split, its network profiled once (complexity, and FPS at ``profile_size``), its pictures drawn; and the
training sets of the partial-ratio study (:func:`partial_ratio_selection`)."""

from __future__ import annotations

import json
import logging
import multiprocessing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
from torch.utils.data import DataLoader

from ctem.errors import CtemError
from ctem.io.schema import read_json, write_json
from ctem.seg.benchmark_plan import RunPlan, jsonable_options
from ctem.seg.config import RunSettings, TrainConfig
from ctem.seg.data import EvalSet, Sample, SegDataset, collate_eval, loader_options
from ctem.seg.metrics import evaluate, scores
from ctem.seg.plots import plot_confusion, plot_predictions
from ctem.seg.profile import profile_in_fresh_process, profile_model, resolve_device
from ctem.seg.train import CHECKPOINT, history_seconds, load_checkpoint, train
from ctem.stage import check_value

log = logging.getLogger(__name__)

PROFILE_FIELDS = ("params", "gmac", "torch_gflops", "latency_ms", "fps")
"""The fields of a run that come from the profile of its network."""


def profile_devices(device: str) -> tuple[str, ...]:
    """The devices FPS is measured on: the CPU, and CUDA when this machine has it or the runs train on it (on a
    cluster the workers, not this machine, need it)."""
    return ("cpu", "cuda") if torch.cuda.is_available() or device.startswith("cuda") else ("cpu",)


def profile_key(model: str, options: dict[str, Any]) -> str:
    """Runs of the same network share one profile (the blocks study's (2, 2) at two batch sizes)."""
    return json.dumps([model, jsonable_options(options)], sort_keys=True)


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


@dataclass
class Trained:
    """A run's training: the network (eval mode, on the training device) and its epochs."""

    model: nn.Module | None  #: None once the caller has let it go
    history: list[dict[str, Any]]
    seconds: float  #: wall time of the epochs trained by this call
    elapsed_s: float  #: wall time of every epoch of the history (a resumed run's earlier ones too)
    stopped_by: str  #: "epochs" (all trained) or "time" (the next epoch would end past the limit)
    resumed_from: int  #: the checkpoint's epoch it went on from (0: from scratch)


class Runner:
    """Trains, evaluates and profiles the runs of one benchmark or one set of studies on dataset ``ds``; writes
    pictures into ``out``. ``validate``: the validation mIoU after each epoch (in each run's history)."""

    def __init__(self, ds: SegDataset, out: Path, settings: RunSettings, size: tuple[int, int],
                 devices: tuple[str, ...], validate: bool = False) -> None:
        self.ds, self.out, self.settings, self.size = ds, out, settings, size
        self.validate = validate
        self.devices = devices
        self.test = ds.split("test")
        self.test_set = EvalSet([(s.image, s.annotation) for s in self.test], size, ds.classes)
        self.profiles: dict[str, dict[str, Any]] = {}  #: by :func:`profile_key`: the :data:`PROFILE_FIELDS`

    @property
    def workers(self) -> int | None:
        """Loader workers: the settings', except in a Dask worker (a daemonic process may not start loader
        processes; the batches, and so the bytes, do not depend on the number of loader workers)."""
        workers = self.settings.workers
        if workers != 0 and multiprocessing.current_process().daemon:
            return 0
        return workers

    def overlay_indices(self) -> list[int]:
        """Test samples shown in the predictions pictures: spread evenly over the split."""
        n = len(self.test_set)
        return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(self.settings.overlays, n))})

    def profile(self, model: str, options: dict[str, Any]) -> dict[str, Any]:
        """The :data:`PROFILE_FIELDS` of a network (measured once per network, then kept)."""
        key = profile_key(model, options)
        if key not in self.profiles:
            s = self.settings
            h, w = s.profile_size
            where = "in a fresh process" if s.fresh_process else "in this process"
            log.info(f"profiling {model} {options or ''} at {h}x{w} {where}")
            profiler = profile_in_fresh_process if s.fresh_process else profile_model
            prof = profiler(model, self.ds.classes.num_classes, h, w, options, self.devices, s.fps_warmup,
                            s.fps_repeats, s.profile_threads)
            self.profiles[key] = {"params": prof["params"], "gmac": prof["gmac"],
                                  "torch_gflops": prof["torch_gflops"],
                                  "latency_ms": {d: v["median_ms"] for d, v in prof["latency"].items()},
                                  "fps": {d: v["fps"] for d, v in prof["latency"].items()}}
        return self.profiles[key]

    def train_config(self, plan: RunPlan, epochs: int, time_limit_s: float | None = None) -> TrainConfig:
        s = self.settings
        return TrainConfig(model=plan.model, options=plan.options_dict, epochs=epochs, batch_size=plan.batch_size,
                           size=self.size, augment=s.augment, crop=s.crop,
                           seed=s.seed if plan.seed is None else plan.seed, device=s.device, workers=self.workers,
                           threads=s.threads, validate=self.validate, time_limit_s=time_limit_s,
                           class_weight_c=s.class_weight_c, init=s.init)

    def train(self, plan: RunPlan, run_dir: Path, *, epochs: int, items: list[tuple[Path, Path]] | None = None,
              time_limit_s: float | None = None, resume_key: dict[str, Any] | None = None) -> Trained:
        """Train ``plan`` into ``run_dir`` (on ``items``, or the train split) for ``epochs``, stopping before an
        epoch that would end past ``time_limit_s`` (at the mean pace so far; at least one epoch).

        ``resume_key`` (the studies): the run is resumable. A ``progress.json`` (schema ``studies_progress``) is
        written before training starts; a later call whose key matches it goes on from the checkpoint's last
        finished epoch, whose time counts in the limit. Without it (``benchmark-models``) ``run_dir`` is new."""
        config = self.train_config(plan, epochs, time_limit_s)
        if resume_key is None:
            result = train(self.ds, run_dir, config=config, items=items)
            return Trained(result.model, result.history, result.seconds, history_seconds(result.history),
                           result.stopped_by, 0)
        progress, ckpt = run_dir / "progress.json", run_dir / CHECKPOINT
        resumed_from, elapsed = 0, 0.0
        if progress.is_file() and ckpt.is_file():
            prog = read_json(progress, "studies_progress")
            if prog["train_key"] == resume_key:
                try:
                    _, c = load_checkpoint(ckpt)
                except CtemError:
                    c = None
                if c is not None:
                    resumed_from, elapsed = int(c["epoch"]), history_seconds(c["history"])
                    log.info(f"{run_dir.name}: resuming after epoch {resumed_from} ({elapsed / 60:.1f} min trained)")
        if resumed_from == 0 and run_dir.exists():  # another run's checkpoint, or none: start afresh
            ckpt.unlink(missing_ok=True)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(progress, {"version": 1, "name": run_dir.name, "train_key": resume_key, "epochs": resumed_from,
                              "elapsed_s": elapsed}, "studies_progress")
        result = train(self.ds, run_dir, config=config, items=items, resume=resumed_from > 0, overwrite=True)
        elapsed = history_seconds(result.history)
        write_json(progress, {"version": 1, "name": run_dir.name, "train_key": resume_key,
                              "epochs": len(result.history), "elapsed_s": elapsed}, "studies_progress")
        return Trained(result.model, result.history, result.seconds, elapsed, result.stopped_by, resumed_from)

    def evaluate(self, model: nn.Module, pictures: bool) -> tuple[np.ndarray, dict[str, Any], list[dict[str, Any]]]:
        """The confusion matrix and scores of ``model`` on the test split, and (``pictures``) the predictions of
        the overlay samples."""
        loader = DataLoader(self.test_set, batch_size=4, **loader_options(self.workers or 0), collate_fn=collate_eval)
        cm, kept = evaluate(model, loader, self.ds.classes.num_classes, resolve_device(self.settings.device),
                            self.ds.classes.ignore_index, keep=self.overlay_indices() if pictures else ())
        return cm, scores(cm), kept

    def draw(self, name: str, cm: np.ndarray | None = None,
             kept: list[dict[str, Any]] | None = None) -> dict[str, str]:
        """``confusion_<name>.png`` (Fig. 8; when ``cm`` is given) and ``predictions_<name>.png`` (Fig. 9, the
        overlay samples' predictions; when ``kept`` is given) in ``out``; returns the files by kind."""
        files: dict[str, str] = {}
        if cm is not None:
            files["confusion"] = f"confusion_{name}.png"
            plot_confusion(cm, self.ds.classes.names, self.out / files["confusion"],
                           f"{name}: confusion on the test split (% of each true class)")
        if kept is not None:
            files["predictions"] = f"predictions_{name}.png"
            plot_predictions([self.test_set.image(k["index"]) for k in kept],
                             [self.test_set.label(k["index"]) for k in kept], [k["pred"] for k in kept],
                             self.ds.classes, self.out / files["predictions"], f"{name}: test predictions")
        return files


__all__ = ["PROFILE_FIELDS", "Runner", "Trained", "partial_ratio_selection", "profile_devices", "profile_key",
           "selection_items"]
