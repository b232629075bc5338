"""The parameters of the studies (:class:`StudiesParams`), the headline run's model and the CPU defaults (training
size and budget)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.seg.config import RATIOS
from ctem.stage import ParamError, Params, param

HEADLINE = "dabnet-lite"
CPU_SIZE = (135, 240)
CPU_BUDGET_MINUTES = 180.0
TABLES = ("table5", "table4", "fig11")


@dataclass(frozen=True)
class StudiesParams(Params):
    """Parameters of :func:`run_studies`."""

    budget_minutes: float | None = param(None, "Training wall time for the whole set, in minutes; default: 180 on "
                                               "cpu, none on cuda (every run trains max_epochs).", gt=0,
                                         optional=True)
    headline_share: float = param(1 / 3, "Share of the budget DABNet-Lite's headline run may use (the other runs "
                                         "share the rest equally).", gt=0, lt=1)
    max_epochs: int = param(100, "Most epochs of a run (the paper states none; 100 is ours).", ge=1)
    size: tuple[int, int] | None = param(None, "Training size (H, W); default: 135x240 on cpu, the images' own on "
                                               "cuda.", ge=1, optional=True)
    device: str = param("cpu", "cpu or cuda (or cuda:N).")
    models: tuple[str, ...] | None = param(None, "Models of Table V; default: every registered model "
                                                 "(DABNet-Lite always runs: it is the headline run).",
                                           optional=True)
    studies: tuple[str, ...] = param(TABLES, "Studies to run: table5, table4, fig11 (the headline run always runs).",
                                     choices=TABLES)
    ratios: tuple[float, ...] = param(RATIOS, "Fully labelled shares (%) of Fig. 11 (none: skip Fig. 11).", ge=0,
                                      le=100)
    ratio_images: int = param(500, "Training images of Fig. 11.", ge=1)
    batch_size: int = param(8, "Batch size (Table IV: the grid's own).", ge=1)
    seed: int = param(0, "Seed of the training and of Fig. 11's selection.", ge=0)
    augment: bool = param(True, "Scale, flip and brightness augmentation.")
    profile_size: tuple[int, int] = param((540, 960), "Size (H, W) for FLOPs and FPS.", ge=1)
    profile_threads: int = param(2, "CPU threads of the FPS measurement.", ge=1)
    fps_warmup: int = param(3, "Untimed forwards before the timed ones.", ge=0)
    fps_repeats: int = param(10, "Timed forwards per model (median reported).", ge=1)
    overlays: int = param(4, "Test images in the headline run's predictions picture.", ge=0)
    workers: int | None = param(None, "Data-loader worker processes; default: training's own choice, none for "
                                      "evaluation.", ge=0, optional=True, record=False)
    threads: int | None = param(None, "Torch CPU threads for training; default: every core this process may use.",
                                ge=1, optional=True, record=False)
    fresh_process: bool = param(True, "Profile each model in a new Python process (False: in this one).",
                                record=False)

    def cross_check(self) -> None:
        for name in ("size", "profile_size"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, tuple) or len(v) != 2):
                raise ParamError(name, f"must be two numbers (H, W), got {v}")

    @property
    def cuda(self) -> bool:
        return self.device.startswith("cuda")

    def budget_s(self) -> float | None:
        """The whole budget in seconds (None: no time limit)."""
        if self.budget_minutes is not None:
            return 60.0 * float(self.budget_minutes)
        return None if self.cuda else 60.0 * CPU_BUDGET_MINUTES

    def training_size(self, native: tuple[int, int]) -> tuple[int, int]:
        if self.size is not None:
            return (int(self.size[0]), int(self.size[1]))
        return native if self.cuda else CPU_SIZE


def full_budget_hint() -> str:
    """The command and the time that give the figures of ``docs/results.md`` (for the demo to name)."""
    return (f"python tools/run_studies.py DATASET  (--budget-minutes {CPU_BUDGET_MINUTES:g} by default: "
            f"{CPU_BUDGET_MINUTES / 60:g} h of training on the CPU at {CPU_SIZE[0]}x{CPU_SIZE[1]}, plus evaluation "
            f"and profiling; with --device cuda: {StudiesParams.default('max_epochs')} epochs per run at the "
            "images' own size)")
