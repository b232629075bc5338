"""Training with the paper's recipe: weighted cross-entropy (eq. 1-3), Adam (lr 1e-3, weight decay 5e-4),
batch 8, lr x0.96 per epoch, random scale 0.5-2 with crop/pad, horizontal flip, brightness 0.9-1.1.

Outputs in ``OUT``: ``checkpoint.pt`` (the latest epoch: weights, optimiser and scheduler state, history;
replaced atomically after each epoch) and ``train.json`` (schema ``train``: configuration and per-epoch loss,
learning rate, throughput, the share of time spent waiting for the data loader, validation mIoU, wall time).

Length: ``epochs`` in all, or fewer under ``time_limit_s``: before each epoch (after the first), training stops when
that epoch, at the mean wall time per epoch so far, would end past the limit; the epochs' wall times (training,
validation, saving) of earlier resumed calls count too, so a run resumed after an interruption keeps its budget.
Stopping early changes nothing else: a run stopped by time after k epochs has the weights of a k-epoch run.

Data: a train split that fits ``memory_budget`` is decoded once into uint8 tensors
(:mod:`ctem.seg.memory_split`), else read from disk every epoch; the loader (``workers`` processes, kept for the
whole run, or the training process itself, then in threads) builds each batch in place: the pairs' geometry on
uint8, and on CPU their arithmetic by table look-up; for CUDA the batch stays uint8 (pinned) and its arithmetic
runs on the GPU (:class:`ctem.seg.data.TrainSet`, :func:`ctem.seg.data.to_network`). Each item's augmentation
is drawn from ``(seed, epoch, index)`` and the shuffling from ``(seed, epoch)``, so the weights do not depend on
the number of workers nor on where the split is held, and a resumed run continues exactly as an uninterrupted
one would.
On 2 CPU cores, loader processes take cores from torch's threads: with the split in memory, ``workers = 0``
(the default there) trains fastest (``tools/bench_training.py``).

Mixed precision (``amp``, CUDA only): :mod:`ctem.seg.precision`; keep ``off`` for the determinism checks.

Under ``torchrun`` (``WORLD_SIZE`` > 1) training runs through DistributedDataParallel (NCCL on CUDA, gloo on
CPU); ``batch_size`` is the global batch, split evenly over the processes; only rank 0 writes, validates and
shows progress.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn
from torch.utils.data import DataLoader, RandomSampler

from ctem.compute import available_cpus
from ctem.console import field_column, make_progress
from ctem.errors import CtemError
from ctem.io.atomic import atomic_file, check_overwrite, prepare_parent
from ctem.io.schema import write_json
from ctem.seg.augment import AugmentConfig
from ctem.seg.checkpoint import CHECKPOINT_FORMAT, check_resumable, load_state, read_checkpoint
from ctem.seg.config import EPOCH_SEED_STRIDE, TrainConfig
from ctem.seg.data import (
    EpochSampler,
    EvalSet,
    SegDataset,
    TrainSet,
    collate_eval,
    collate_train,
    loader_options,
    native_size,
    open_dataset,
    to_network,
    training_items,
)
from ctem.seg.losses import WeightedCrossEntropy, class_weights
from ctem.seg.memory_split import MIB, MemoryPlan, MemorySplit, plan_data
from ctem.seg.metrics import evaluate, scores
from ctem.seg.models import build, check_names
from ctem.seg.precision import autocast_context, grad_scaler, optimizer_step
from ctem.seg.profile import resolve_device
from ctem.seg.warm_start import warm_start
from ctem.stage import ParamError

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
METADATA = "train.json"


@dataclass
class TrainResult:
    model: nn.Module  #: the trained network (not wrapped), in eval mode, on the training device
    history: list[dict[str, Any]]
    out_dir: Path
    config: TrainConfig
    seconds: float  #: wall time of the epochs run by this call
    stopped_by: str  #: "epochs" (config.epochs are done) or "time" (the next epoch would end past time_limit_s)


def history_seconds(history: list[dict[str, Any]]) -> float:
    """Training wall time of a history (s): its epochs' ``wall_seconds`` (an older record without it: its
    ``seconds``, the epoch without validation)."""
    return float(sum(h.get("wall_seconds", h["seconds"]) for h in history))


def _dist_context() -> tuple[int, int, int]:
    """(world size, rank, local rank) from torchrun's environment."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    return world, rank, local


def _build_model(config: TrainConfig, num_classes: int) -> nn.Module:
    opts = {k: (tuple(v) if isinstance(v, list) else v) for k, v in config.options.items()}
    return build(config.model, num_classes, **opts)


def load_checkpoint(path: Path | str, device: str = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the network of a ``checkpoint.pt``; returns (model in eval mode on ``device``, checkpoint dict)."""
    ckpt = read_checkpoint(path, CHECKPOINT_FORMAT)  # weights_only; fields checked; one line naming the file
    try:
        config = TrainConfig.from_json(ckpt["config"])
        model = _build_model(config, int(ckpt["num_classes"]))
    except (CtemError, TypeError, ValueError, KeyError, AttributeError) as e:
        raise CtemError(f"{path}: field config does not describe a network ({' '.join(str(e).split())[:160]})") \
            from None
    load_state(model, ckpt["model_state"], path, config.model)
    return model.to(resolve_device(device)).eval(), ckpt


def train(
    dataset: SegDataset | Path | str,
    out_dir: Path | str,
    *,
    config: TrainConfig,
    items: list[tuple[Path, Path]] | None = None,
    val_items: list[tuple[Path, Path]] | None = None,
    resume: bool = False,
    overwrite: bool = False,
) -> TrainResult:
    """Train ``config.model`` on the train split of ``dataset`` (or on ``items``, (image, label) pairs) and
    write ``checkpoint.pt`` and ``train.json`` to ``out_dir``.

    ``resume``: continue from ``out_dir/checkpoint.pt`` up to ``config.epochs`` epochs in all (the
    checkpoint's recipe is kept; epochs, time limit, device, workers and threads come from ``config``).
    ``config.time_limit_s``: stop earlier, before an epoch that would end past it (see the module docstring;
    ``TrainResult.stopped_by`` says which).
    """
    check_names([config.model])  # before anything is written
    ds = dataset if isinstance(dataset, SegDataset) else open_dataset(dataset)
    out_dir = Path(out_dir)
    ckpt_path = out_dir / CHECKPOINT
    world, rank, local_rank = _dist_context()

    ckpt: dict[str, Any] | None = None
    if resume:
        if not ckpt_path.is_file():
            raise CtemError(f"{ckpt_path}: no checkpoint to resume from")
        _, ckpt = load_checkpoint(ckpt_path)
        config = replace(
            TrainConfig.from_json(ckpt["config"]),
            epochs=config.epochs,
            time_limit_s=config.time_limit_s,
            device=config.device,
            workers=config.workers,
            threads=config.threads,
            validate=config.validate,
            memory_budget=config.memory_budget,
        )
    elif ckpt_path.exists() or (out_dir / METADATA).exists():
        check_overwrite(ckpt_path if ckpt_path.exists() else out_dir / METADATA, overwrite)

    train_items = items if items is not None else training_items(ds.split("train"))
    if not train_items:
        raise CtemError(f"{ds.root}: the train split has no samples")
    if val_items is None:
        val_items = training_items(ds.split("val")) if config.validate else []
    if ds.proportions is None:
        raise CtemError(f"{ds.root / 'stats.json'}: field splits/train/class_proportions is needed for the loss")
    size = tuple(config.size) if config.size else native_size(train_items[0][0])
    config = replace(config, size=(int(size[0]), int(size[1])))
    if config.batch_size % world:
        raise ParamError("batch_size", f"{config.batch_size} is not divisible by the {world} torchrun processes")

    # --- device, threads, processes, where the data live -------------------------------------------------
    device = resolve_device(config.device)
    if config.amp == "bf16" and not torch.cuda.is_bf16_supported():
        raise ParamError("amp", f"bf16: {torch.cuda.get_device_name(device)} has no bfloat16; use fp16")
    plan, workers = plan_data(config, train_items, device)
    config = replace(config, workers=workers)
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    torch.set_num_threads(config.threads or available_cpus())
    own_group = False
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        own_group = True
    created = not out_dir.exists()
    if rank == 0:
        prepare_parent(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            for name in (CHECKPOINT, METADATA):
                (out_dir / name).unlink(missing_ok=True)

    try:
        run = _Run.start(_Setup(ds, out_dir, config, device, world, rank, plan), ckpt)
        return run.train(train_items, val_items)
    except BaseException:
        if rank == 0 and created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # nothing was written: leave no empty OUT behind
        raise
    finally:
        if own_group:
            dist.destroy_process_group()


@dataclass(frozen=True)
class _Setup:
    """Where and how one training run works: its dataset, output folder, configuration and processes."""

    ds: SegDataset
    out_dir: Path
    config: TrainConfig
    device: torch.device
    world: int  #: torchrun processes
    rank: int  #: this process's
    plan: MemoryPlan  #: whether the train split is held in memory

    @property
    def main(self) -> bool:
        """This process writes, validates and shows progress."""
        return self.rank == 0


@dataclass
class _Run:
    """The state of one training run: the network, its optimiser and the history so far."""

    setup: _Setup
    model: nn.Module
    criterion: nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: Any
    weights: np.ndarray
    scaler: Any = None  #: the gradient scaler of amp fp16
    history: list[dict[str, Any]] = field(default_factory=list)
    start_epoch: int = 0
    loading: dict[str, Any] = field(default_factory=dict)  #: train.json's field loader
    init: dict[str, Any] | None = None  #: the weights it started from (config.init), as train.json records them

    @classmethod
    def start(cls, setup: _Setup, ckpt: dict[str, Any] | None) -> _Run:
        """A fresh network (seeded), or the one of ``ckpt`` with its optimiser, scheduler and history."""
        config, classes = setup.config, setup.ds.classes
        torch.manual_seed(config.seed)
        model = _build_model(config, classes.num_classes)
        if config.init and ckpt is None:
            with torch.random.fork_rng():  # building the probes of the class axes draws no weights of this run
                init = warm_start(model, config.init, classes.names, config.model, config.options,
                                  lambda n: _build_model(config, n))
        model = model.to(setup.device)
        weights = class_weights(setup.ds.proportions, config.class_weight_c)
        criterion = WeightedCrossEntropy(weights, classes.ignore_index).to(setup.device)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=config.lr_decay)
        scaler = grad_scaler() if config.amp == "fp16" else None
        run = cls(setup, model, criterion, optimizer, scheduler, weights, scaler,
                  init=init if config.init and ckpt is None else (ckpt or {}).get("init"))
        if ckpt is not None:
            check_resumable(ckpt, setup.out_dir / CHECKPOINT)
            model.load_state_dict(ckpt["model_state"])
            optimizer.load_state_dict(ckpt["optimizer_state"])
            scheduler.load_state_dict(ckpt["scheduler_state"])
            if scaler is not None and ckpt.get("scaler_state"):
                scaler.load_state_dict(ckpt["scaler_state"])
            run.history = list(ckpt["history"])
            run.start_epoch = int(ckpt["epoch"])
            if setup.main:
                log.info(f"resuming {config.model} from epoch {run.start_epoch} ({setup.out_dir / CHECKPOINT})")
        return run

    def train(self, train_items: list[tuple[Path, Path]], val_items: list[tuple[Path, Path]]) -> TrainResult:
        """Run the epochs left; after each, validate and save (the main process)."""
        setup, config, classes = self.setup, self.setup.config, self.setup.ds.classes
        net: nn.Module = self.model
        if setup.world > 1:
            net = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[setup.device.index] if setup.device.type == "cuda" else None)
        augment = AugmentConfig(ignore_index=classes.ignore_index, crop=config.crop) if config.augment else None
        plan = setup.plan
        t0 = time.perf_counter()
        memory = None
        out_of_time = self._out_of_time()
        if plan.in_memory and self.start_epoch < config.epochs and not out_of_time:
            memory = MemorySplit.load(train_items, classes, None if config.augment else config.size,
                                      threads=config.threads, progress=setup.main)
        self.loading = {"in_memory": memory is not None, "decoded_mib": plan.bytes / MIB,
                        "decode_seconds": time.perf_counter() - t0, "workers": config.workers}
        if setup.main:
            log.info(f"train split: {plan.reason}; {config.workers} loader worker(s)")
        train_set = TrainSet(train_items, config.size, classes, augment, config.seed, memory,
                             finish_here=setup.device.type == "cpu")
        val_set = EvalSet(val_items, config.size, classes) if val_items else None
        loader, sampler = self._loader(train_set)
        t_all = time.perf_counter()
        t_mark = t_all  # an epoch's wall time runs from here: this call's start, else the end of the last record
        stopped_by = "epochs"
        for epoch in range(self.start_epoch, config.epochs):
            if out_of_time:
                stopped_by = "time"
                if setup.main:
                    log.info(f"stopping after epoch {epoch}: one more, at the mean pace so far, would end past the "
                             f"limit ({history_seconds(self.history):.0f} s of {config.time_limit_s:g} s trained)")
                break
            record = self._epoch(net, loader, sampler, epoch)
            if setup.main and val_set is not None:
                record["val_miou"] = self._validate(val_set)
            now = time.perf_counter()
            record["wall_seconds"] = now - t_mark  # training, validation and the previous epoch's save
            t_mark = now
            self.history.append(record)
            if setup.main:
                val = f", val mIoU {100 * record['val_miou']:.1f} %" if record["val_miou"] is not None else ""
                log.info(f"epoch {epoch + 1}/{config.epochs}: loss {record['loss']:.4f}, lr {record['lr']:.3g}, "
                         f"{record['images_per_second']:.1f} img/s (loader wait {100 * record['loader_share']:.0f} %)"
                         f"{val}")
                self._save(epoch + 1)
            if setup.world > 1:
                dist.barrier()
            out_of_time = self._out_of_time()
        self.model.eval()
        return TrainResult(self.model, self.history, setup.out_dir, config, time.perf_counter() - t_all, stopped_by)

    def _out_of_time(self) -> bool:
        """Whether another epoch, at the history's mean wall time per epoch, would end past ``time_limit_s``
        (never before the first epoch; the main process decides for all)."""
        setup, limit = self.setup, self.setup.config.time_limit_s
        if limit is None:
            return False
        done = history_seconds(self.history)
        stop = bool(self.history) and done + done / len(self.history) > limit
        if setup.world > 1:  # the processes' clocks differ: all follow the main one, or they would deadlock
            flag = torch.tensor([float(stop)], device=setup.device if setup.device.type == "cuda" else "cpu")
            dist.broadcast(flag, src=0)
            stop = bool(flag.item())
        return stop

    def _loader(self, train_set: TrainSet) -> tuple[DataLoader, EpochSampler]:
        """The run's train loader (its workers kept from epoch to epoch) and its sampler (call ``set_epoch``):
        the shuffling of each epoch as before, one ``(epoch, index)`` key an item."""
        setup, config = self.setup, self.setup.config
        n = len(train_set)
        if setup.world > 1:
            dsampler = torch.utils.data.distributed.DistributedSampler(
                train_set, num_replicas=setup.world, rank=setup.rank, shuffle=True, seed=config.seed
            )

            def order(epoch: int) -> Any:
                dsampler.set_epoch(epoch)
                return iter(dsampler)

            sampler = EpochSampler(len(dsampler), order)
        else:
            def order(epoch: int) -> Any:
                generator = torch.Generator().manual_seed(config.seed * EPOCH_SEED_STRIDE + epoch)
                return iter(RandomSampler(range(n), generator=generator))

            sampler = EpochSampler(n, order)
        pin = setup.device.type == "cuda"
        loader = DataLoader(
            train_set,
            batch_size=config.batch_size // setup.world,
            sampler=sampler,
            **loader_options(config.workers or 0, persistent=True),
            collate_fn=collate_train,
            pin_memory=pin,
            drop_last=False,
        )
        return loader, sampler

    def _epoch(self, net: nn.Module, loader: DataLoader, sampler: EpochSampler, epoch: int) -> dict[str, Any]:
        """Train one epoch; its history record (``val_miou`` None)."""
        setup, config = self.setup, self.setup.config
        world, device = setup.world, setup.device
        sampler.set_epoch(epoch)
        loader.dataset.set_epoch(epoch)  # type: ignore[attr-defined]
        pin = device.type == "cuda"
        fill = loader.dataset.fill  # type: ignore[attr-defined]
        autocast = autocast_context(config.amp, device)
        net.train()
        loss_sum, n_images, data_s, compute_s = 0.0, 0, 0.0, 0.0
        t_epoch = time.perf_counter()
        with make_progress(
            field_column("loss {task.fields[loss]:.4f}"), field_column("{task.fields[ips]:.1f} img/s")
        ) as progress:
            task = progress.add_task(
                f"epoch {epoch + 1}/{config.epochs}", total=len(loader), loss=float("nan"), ips=0.0,
                visible=setup.main
            )
            t_wait = time.perf_counter()
            for batch in loader:
                images, labels = to_network(batch, device, fill, non_blocking=pin)  # the batch's arithmetic
                t_got = time.perf_counter()
                data_s += t_got - t_wait
                with autocast:
                    logits = net(images)
                    loss = self.criterion(logits, labels)
                optimizer_step(loss, self.optimizer, self.scaler)
                loss_value = float(loss.detach())  # synchronises, so compute time is real
                t_wait = time.perf_counter()
                compute_s += t_wait - t_got
                loss_sum += loss_value * images.shape[0]
                n_images += images.shape[0]
                elapsed = t_wait - t_epoch
                progress.update(task, advance=1, loss=loss_sum / n_images, ips=n_images * world / max(elapsed, 1e-9))
        epoch_s = time.perf_counter() - t_epoch
        totals = torch.tensor([loss_sum, float(n_images)], dtype=torch.float64)
        if world > 1:
            dist.all_reduce(totals)
        lr_used = self.optimizer.param_groups[0]["lr"]
        self.scheduler.step()
        return {
            "epoch": epoch + 1,
            "loss": float(totals[0] / max(totals[1], 1.0)),
            "lr": lr_used,
            "images": int(totals[1]),
            "seconds": epoch_s,
            "images_per_second": float(totals[1]) / max(epoch_s, 1e-9),
            "data_seconds": data_s,
            "compute_seconds": compute_s,
            "loader_share": data_s / max(data_s + compute_s, 1e-9),
            "val_miou": None,
        }

    def _validate(self, val_set: EvalSet) -> float | None:
        """mIoU of the network on ``val_set`` (None when undefined)."""
        setup, config, classes = self.setup, self.setup.config, self.setup.ds.classes
        loader = DataLoader(
            val_set,
            batch_size=config.eval_batch_size,
            **loader_options(config.workers),
            collate_fn=collate_eval,
        )
        cm, _ = evaluate(self.model, loader, classes.num_classes, setup.device, classes.ignore_index)
        miou = scores(cm)["miou"]
        return miou if np.isfinite(miou) else None

    def _save(self, epoch: int) -> None:
        """Write ``checkpoint.pt`` and ``train.json`` after ``epoch`` epochs (each atomically)."""
        setup, config, ds = self.setup, self.setup.config, self.setup.ds
        cfg = config.to_json()
        ckpt = {
            "format": CHECKPOINT_FORMAT,
            "version": 1,
            "model": config.model,
            "options": cfg["options"],
            "num_classes": ds.classes.num_classes,
            "class_names": ds.classes.names,
            "size": list(config.size),
            "epoch": epoch,
            "config": cfg,
            "model_state": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            "optimizer_state": self.optimizer.state_dict(),
            "scheduler_state": self.scheduler.state_dict(),
            "history": self.history,
            **({"init": self.init} if self.init else {}),
        }
        if self.scaler is not None:
            ckpt["scaler_state"] = self.scaler.state_dict()
        with atomic_file(setup.out_dir / CHECKPOINT) as tmp:
            torch.save(ckpt, tmp)
        meta = {
            "version": 1,
            "model": config.model,
            "options": cfg["options"],
            "dataset": str(ds.root),
            "classes": ds.classes.names,
            "size": list(config.size),
            "epochs_done": epoch,
            "world_size": setup.world,
            "device": str(setup.device),
            "class_proportions": [float(p) for p in ds.proportions],
            "class_weights": [float(w) for w in self.weights],
            "config": cfg,
            "history": self.history,
            "checkpoint": CHECKPOINT,
            "loader": self.loading,
            **({"init": self.init} if self.init else {}),
        }
        write_json(setup.out_dir / METADATA, meta, "train")


__all__ = ["CHECKPOINT", "CHECKPOINT_FORMAT", "METADATA", "TrainConfig", "TrainResult", "autocast_context",
           "grad_scaler", "history_seconds", "load_checkpoint", "optimizer_step", "train"]
