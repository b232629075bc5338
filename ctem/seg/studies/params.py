"""The parameters of the studies (:class:`StudiesParams`), the headline run's model and the CPU defaults (training
size and budget)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.seg.config import RunSettings, TrainConfig, check_sizes
from ctem.stage import ParamError, Params, param, same_as

HEADLINE = "dabnet-lite"
CPU_SIZE = (135, 240)
CPU_BUDGET_MINUTES = 180.0
TABLES = ("table5", "table4", "fig11")
GOALS = ("yard", "marsscapes")


@dataclass(frozen=True)
class StudiesParams(Params):
    """Parameters of :func:`run_studies` (the run settings ``same_as`` :class:`ctem.seg.config.RunSettings`)."""

    goals: str = param("yard", "The goals the page judges: yard (this reproduction's, on the synthetic yard) or "
                               "marsscapes (real Mars terrain: DABNet-Lite >= 65 % on sols it did not train on).",
                       choices=GOALS)
    budget_minutes: float | None = param(None, "Training wall time for the whole set, in minutes; default: 180 on "
                                               "cpu, none on cuda (every run trains max_epochs).", gt=0,
                                         optional=True)
    headline_share: float = param(1 / 3, "Share of the budget of one long DABNet-Lite run, the headline (its own "
                                         "row in Table V); every other run gets an equal share of the rest. 0: no "
                                         "long run.", ge=0, lt=1)
    max_epochs: int = same_as(TrainConfig, "epochs", doc="Most epochs of a run (the paper states none; 100 is ours).")
    size: tuple[int, int] | None = same_as(RunSettings, "size", doc="Training size (H, W); default: 135x240 on cpu, "
                                           "the images' own on cuda.")
    device: str = same_as(RunSettings, "device")
    models: tuple[str, ...] | None = param(None, "Models of Table V; default: every registered model "
                                                 "(DABNet-Lite always runs: it is the headline run).",
                                           optional=True)
    studies: tuple[str, ...] = param(TABLES, "Studies to run: table5, table4, fig11 (the headline run always runs).",
                                     choices=TABLES)
    ratios: tuple[float, ...] = same_as(RunSettings, "ratios", doc="Fully labelled shares (%) of Fig. 11 (none: skip "
                                        "Fig. 11).")
    ratio_images: int = same_as(RunSettings, "ratio_images", doc="Training images of Fig. 11.")
    batch_size: int = same_as(RunSettings, "batch_size", doc="Batch size (Table IV: the grid's own).")
    seeds: tuple[int, ...] = param((0, 1, 2), "Seeds of the repeated runs: DABNet-Lite's, the best peer's and every "
                                              "Fig. 11 share's (a seed draws the weights, the shuffling, the "
                                              "augmentation and Fig. 11's selection); the first seeds the other runs.")
    peer: str | None = param("dabnet", "The best peer, run with every seed beside DABNet-Lite (DABNet: the "
                                       "paper's strongest peer in Table V); none: no peer repeated.", optional=True)
    augment: bool = same_as(RunSettings, "augment")
    crop: tuple[int, int] | None = same_as(RunSettings, "crop")
    class_weight_c: float = same_as(RunSettings, "class_weight_c", doc="Constant c of the class weights 1 / ln(p_k + "
                                    "c) (eq. 3; the paper's 1.1; larger: flatter weights).")
    init: str | None = same_as(RunSettings, "init", doc="A checkpoint (checkpoint.pt of ctem train, e.g. "
                               "DABNet-Lite trained on the yard) whose weights start every run, classes matched by "
                               "name; every run must then be of its network and options. Default: random weights.")
    profile_size: tuple[int, int] = same_as(RunSettings, "profile_size")
    profile_threads: int = same_as(RunSettings, "profile_threads")
    fps_warmup: int = same_as(RunSettings, "fps_warmup")
    fps_repeats: int = same_as(RunSettings, "fps_repeats")
    overlays: int = same_as(RunSettings, "overlays", doc="Test images in the headline run's predictions picture.")
    workers: int | None = same_as(RunSettings, "workers", doc="Data-loader worker processes; default: training's own "
                                  "choice, none for evaluation.", record=False)
    threads: int | None = same_as(RunSettings, "threads", record=False)
    fresh_process: bool = same_as(RunSettings, "fresh_process", doc="Profile each model in a new Python process "
                                  "(False: in this one).", record=False)

    def cross_check(self) -> None:
        check_sizes(self)
        if not self.seeds:
            raise ParamError("seeds", "must name at least one seed")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ParamError("seeds", f"must be integers >= 0, got {', '.join(map(repr, self.seeds))}")
        if len(set(self.seeds)) != len(self.seeds):
            raise ParamError("seeds", f"must differ, got {', '.join(map(str, self.seeds))}")

    @property
    def seed(self) -> int:
        """The first seed: that of the runs made once (the run settings' ``seed``)."""
        return int(self.seeds[0])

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
    return (f"ctem studies DATASET  (--budget-minutes {CPU_BUDGET_MINUTES:g} by default: "
            f"{CPU_BUDGET_MINUTES / 60:g} h of training on the CPU at {CPU_SIZE[0]}x{CPU_SIZE[1]}, plus evaluation "
            f"and profiling; with --device cuda: {StudiesParams.default('max_epochs')} epochs per run at the "
            "images' own size)")
