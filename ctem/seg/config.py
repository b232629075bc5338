"""The parameters of training (:class:`TrainConfig`, :func:`ctem.seg.train.train`), of the runs of a benchmark or
of the studies (:class:`RunSettings`) and of a benchmark (:class:`BenchmarkConfig`,
:func:`ctem.seg.benchmark.benchmark_models`): defaults, checks and documentation of each field, in a module without
torch so that the command line can build its options from them cheaply.

Each default is written once: a training setting in :class:`TrainConfig`, a setting of evaluation and profiling in
:class:`RunSettings`; :class:`BenchmarkConfig` and :class:`ctem.seg.studies.StudiesParams` declare theirs
``same_as`` those (a field may word its documentation for its stage, never its default or its checks)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ctem.stage import ParamError, Params, param, same_as

STUDIES = ("none", "blocks", "partial-ratio")
#: TrainConfig.amp: float32, or autocast to bfloat16 / float16 on CUDA
AMP_MODES = ("off", "bf16", "fp16")
#: Table IV: (M, N, batch size)
BLOCKS_GRID: tuple[tuple[int, int, int], ...] = ((3, 6, 4), (2, 4, 4), (2, 2, 4), (2, 2, 8))
RATIOS: tuple[float, ...] = (0, 10, 20, 40, 60, 80, 100)
#: the size (H, W) at which FLOPs and FPS are measured: the paper's images (Table V)
PROFILE_SIZE: tuple[int, int] = (540, 960)
#: the shuffling of epoch ``e`` is drawn from ``seed * EPOCH_SEED_STRIDE + e``: a prime stride, so that no two
#: (seed, epoch) pairs with fewer epochs than the stride share a generator
EPOCH_SEED_STRIDE = 100003


@dataclass(frozen=True)
class TrainConfig(Params):
    """What to train and how (defaults: the paper's recipe, DABNet-Lite)."""

    model: str = param("dabnet-lite", "Registered model name (see ctem models).")
    options: dict[str, Any] = param(doc="Builder options, e.g. {'modules': [2, 4]}.", default_factory=dict)
    epochs: int = param(100, "Epochs in all (when resuming: up to this many).", ge=1)
    batch_size: int = param(8, "Global batch size (split over torchrun processes).", ge=1)
    lr: float = param(1e-3, "Adam learning rate.", gt=0)
    weight_decay: float = param(5e-4, "Adam weight decay.", ge=0)
    lr_decay: float = param(0.96, "Learning-rate factor per epoch.", gt=0)
    size: tuple[int, int] | None = param(None, "Training and evaluation size (H, W); default: the images' own.",
                                         ge=1, optional=True)
    augment: bool = param(True, "Scale, flip and brightness augmentation.")
    crop: tuple[int, int] | None = param(None, "Train on random (H, W) crops of the pairs augmented at the training "
                                         "size: a step costs what a crop does while the network sees the images at "
                                         "the training size's scale, which evaluation keeps; default: no crop (the "
                                         "whole pair). Needs augment; at most the training size.", ge=1,
                                         optional=True)
    seed: int = param(0, "Seed of the weights, the shuffling and the augmentation.", ge=0)
    init: str | None = param(None, "A checkpoint (checkpoint.pt of ctem train, e.g. trained on the yard) whose "
                             "weights start the training: the same model and options; its classes are matched by "
                             "name and one it lacks starts from the seeded random weights; optimiser and epochs start "
                             "afresh. Default: random weights.", optional=True)
    device: str = param("cpu", "cpu or cuda (or cuda:N).")
    workers: int | None = param(None, "Data-loader worker processes; default: 0 on CPU when the train split is "
                                "held in memory (see memory_budget), 2 when it is read from disk, up to 4 on CUDA.",
                                ge=0, optional=True)
    threads: int | None = param(None, "Torch CPU threads; default: every core this process may use.", ge=1,
                                optional=True)
    class_weight_c: float = param(1.1, "Constant c of the class weights 1 / ln(p_k + c) (eq. 3).", gt=1)
    validate: bool = param(True, "Evaluate the val split after each epoch (when it has samples).")
    eval_batch_size: int = param(4, "Batch size of the validation.", ge=1)
    memory_budget: float = param(4096.0, "MiB that the decoded train split (uint8 images and labels, at their own "
                                 "size; at the training size without augmentation) may take in memory, per training "
                                 "process; a larger split is read from disk every epoch (0: always). Same results "
                                 "either way.", ge=0)
    amp: str = param("off", "Mixed precision on CUDA: off (float32), bf16 or fp16 (autocast of the forward pass and "
                     "loss; fp16 with a gradient scaler). CPU training is float32 only.", choices=AMP_MODES)
    time_limit_s: float | None = param(None, "Stop before an epoch that would end past this many seconds of training "
                                       "in all (wall time of the epochs with their validation, earlier resumed calls "
                                       "included), at the mean pace so far; at least one epoch; none = no limit.",
                                       gt=0, optional=True)

    def cross_check(self) -> None:
        check_sizes(self)
        if self.amp != "off" and not str(self.device).startswith("cuda"):
            raise ParamError("amp", f"{self.amp} needs a CUDA device (device is {self.device!r}); training on CPU "
                                    "is float32 only: leave amp off")


def check_sizes(params: Params) -> None:
    """``size``, ``crop`` and ``profile_size`` of ``params`` are (H, W) pairs where given, and a crop needs
    augmentation and fits the training size."""
    for name in ("size", "crop", "profile_size"):
        v = getattr(params, name, None)
        if v is not None and (not isinstance(v, tuple) or len(v) != 2):
            raise ParamError(name, f"must be two numbers (H, W), got {v}")
    crop, size = getattr(params, "crop", None), getattr(params, "size", None)
    if crop is not None:
        if not getattr(params, "augment", True):
            raise ParamError("crop", "a random crop is part of the augmentation: it needs augment on")
        if size is not None and (crop[0] > size[0] or crop[1] > size[1]):
            raise ParamError("crop", f"{crop[0]}x{crop[1]} is larger than the training size {size[0]}x{size[1]}")


@dataclass(frozen=True)
class RunSettings(Params):
    """What every run of a benchmark or of the studies shares: how it trains (the fields of :class:`TrainConfig`
    of the same name), how it is evaluated and profiled. :class:`ctem.seg.benchmark_runner.Runner` takes these;
    :meth:`of` picks them from a benchmark's or the studies' parameters."""

    size: tuple[int, int] | None = same_as(TrainConfig, "size")
    device: str = same_as(TrainConfig, "device")
    batch_size: int = same_as(TrainConfig, "batch_size", doc="Batch size of each run (blocks: the grid's own).")
    seed: int = same_as(TrainConfig, "seed", doc="Seed of the training and of the partial-ratio selection.")
    workers: int | None = same_as(TrainConfig, "workers", doc="Data-loader worker processes; default: as training "
                                  "chooses (0 on CPU with the train split in memory).")
    threads: int | None = same_as(TrainConfig, "threads", doc="Torch CPU threads for training; default: every core "
                                  "this process may use.")
    augment: bool = same_as(TrainConfig, "augment")
    crop: tuple[int, int] | None = same_as(TrainConfig, "crop")
    class_weight_c: float = same_as(TrainConfig, "class_weight_c")
    init: str | None = same_as(TrainConfig, "init")
    ratio_images: int = param(500, "Training images of the partial-ratio study.", ge=1)
    ratios: tuple[float, ...] = param(RATIOS, "Fully labelled shares (%) of the partial-ratio study.", ge=0, le=100)
    profile_size: tuple[int, int] = param(PROFILE_SIZE, "Size (H, W) for FLOPs and FPS.", ge=1)
    profile_threads: int = param(2, "CPU threads of the FPS measurement.", ge=1)
    fps_warmup: int = param(3, "Untimed forwards before the timed ones.", ge=0)
    fps_repeats: int = param(10, "Timed forwards per model (median reported).", ge=1)
    overlays: int = param(4, "Test images in each predictions picture.", ge=0)
    fresh_process: bool = param(True, "Profile each model in a new Python process (False: in this one, faster).")

    def cross_check(self) -> None:
        check_sizes(self)

    @classmethod
    def of(cls, params: Params, **changes: Any) -> RunSettings:
        """The run settings of ``params`` (a :class:`BenchmarkConfig`, the studies' parameters): its fields of the
        same names, then ``changes``."""
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{**{n: getattr(params, n) for n in names if hasattr(params, n)}, **changes})


@dataclass(frozen=True)
class BenchmarkConfig(Params):
    """Parameters of :func:`ctem.seg.benchmark.benchmark_models`."""

    models: tuple[str, ...] | None = param(None, "Models to run; default: the study's (all for none, DABNet for "
                                                 "blocks, DABNet-Lite for partial-ratio).", optional=True)
    study: str = param("none", "none, blocks or partial-ratio.", choices=STUDIES)
    epochs: int = same_as(TrainConfig, "epochs", doc="Training epochs per run.")
    size: tuple[int, int] | None = same_as(RunSettings, "size")
    device: str = same_as(RunSettings, "device")
    batch_size: int = same_as(RunSettings, "batch_size")
    seed: int = same_as(RunSettings, "seed")
    workers: int | None = same_as(RunSettings, "workers")
    threads: int | None = same_as(RunSettings, "threads")
    augment: bool = same_as(RunSettings, "augment")
    crop: tuple[int, int] | None = same_as(RunSettings, "crop")
    ratio_images: int = same_as(RunSettings, "ratio_images")
    ratios: tuple[float, ...] = same_as(RunSettings, "ratios")
    profile_size: tuple[int, int] = same_as(RunSettings, "profile_size")
    profile_threads: int = same_as(RunSettings, "profile_threads")
    fps_warmup: int = same_as(RunSettings, "fps_warmup")
    fps_repeats: int = same_as(RunSettings, "fps_repeats")
    overlays: int = same_as(RunSettings, "overlays")
    fresh_process: bool = same_as(RunSettings, "fresh_process")
    note: str = param("", "A line above the table (e.g. that the budget is a toy one).")
    cluster: str | None = param(None, "Dask scheduler address (or local:N for a local cluster); default: "
                                "$CTEM_CLUSTER, else this machine's processes.", optional=True, record=False)

    def cross_check(self) -> None:
        check_sizes(self)


__all__ = ["AMP_MODES", "BLOCKS_GRID", "EPOCH_SEED_STRIDE", "PROFILE_SIZE", "RATIOS", "STUDIES", "BenchmarkConfig",
           "RunSettings", "TrainConfig", "check_sizes"]
