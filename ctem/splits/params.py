"""The parameters of ``ctem build-splits`` (:func:`ctem.splits.build.build_splits`), apart from the build so that
the planning modules can name them without importing the build (no cycle)."""

from __future__ import annotations

from dataclasses import dataclass

from ctem.io.layout import LABEL_SOURCES
from ctem.splits.assign import SPLITS
from ctem.stage import ParamError, Params, param

DEFAULT_RATIOS = (0.7, 0.13, 0.17)
#: how far (absolute share) the assignment may miss a target ratio before it trades class balance for it
RATIO_SLACK = 0.01
#: what ``pack`` takes besides split names: every split
ALL_SPLITS = "all"


@dataclass(frozen=True)
class SplitParams(Params):
    """Parameters of :func:`ctem.splits.build.build_splits`."""

    ratios: tuple[float, float, float] = param(DEFAULT_RATIOS, "Target shares of images: train,val,test.")
    min_translation: float = param(0.05, "Metres the camera must move to keep a frame (or turn min_rotation).",
                                   ge=0)
    min_rotation: float = param(3.0, "Degrees the camera must turn to keep a frame.", ge=0)
    max_similarity: float = param(0.95, "Block SSIM above which a frame is a near-duplicate (of the last kept "
                                        "frame or a kept frame of another trial).", gt=0, le=1)
    partial_trials: tuple[str, ...] = param((), "Trials trained on their partial/ masks (train only).")
    val_trials: tuple[str, ...] = param((), "Trials fixed to val (the others are assigned by the ratios; with "
                                            "test_trials too, every other trial goes to train).")
    test_trials: tuple[str, ...] = param((), "Trials fixed to test (the others are assigned by the ratios; with "
                                             "val_trials too, every other trial goes to train).")
    label_source: str = param("labels", "Full labels: labels (propagated), annotations or ground_truth.",
                              choices=LABEL_SOURCES)
    seed: int = param(0, "Seed for tie-breaks of the assignment: same seed, same bytes.", ge=0)
    pack: tuple[str, ...] = param((), "Also write HDF5 packs of these splits (or all).",
                                  choices=(*SPLITS, ALL_SPLITS))

    def cross_check(self) -> None:
        r = self.ratios
        if not isinstance(r, tuple) or len(r) != 3 or not all(v > 0 for v in r):
            raise ParamError("ratios", f"must be three positive numbers (train,val,test), got {list(r)}")
        if abs(sum(r) - 1.0) > 1e-6:
            raise ParamError("ratios", f"must sum to 1, got {','.join(f'{v:g}' for v in r)} (sum {sum(r):.6g})")
        seen: dict[str, str] = {}
        for name in ("partial_trials", "val_trials", "test_trials"):
            for t in getattr(self, name):
                if t in seen and seen[t] != name:
                    raise ParamError(name, f"trial {t} is also in {seen[t]}: a trial lies in one split")
                seen[t] = name

    def fixed_split(self, trial: str, kind: str) -> str | None:
        """The split ``trial`` (of ``kind`` full or partial) is fixed to, or None where the ratios decide: partial
        trials and ``val_trials``/``test_trials`` as given; every other trial to train when both lists are given."""
        if kind == "partial" or trial in self.partial_trials:
            return "train"
        if trial in self.val_trials:
            return "val"
        if trial in self.test_trials:
            return "test"
        return "train" if self.val_trials and self.test_trials else None

    @property
    def pack_splits(self) -> tuple[str, ...]:
        """The splits to pack (``all`` spelt out)."""
        return SPLITS if ALL_SPLITS in self.pack else self.pack


__all__ = ["ALL_SPLITS", "DEFAULT_RATIOS", "RATIO_SLACK", "SplitParams"]
