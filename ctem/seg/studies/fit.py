"""A saturating fit of a run's validation mIoU per epoch: the extrapolation that the goals and the learning curve
show (never a measurement)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SaturatingFit:
    """``v(e) = a - b * exp(-(e - 1) / tau)`` fitted to validation mIoU (fractions) against epoch."""

    a: float
    b: float
    tau: float
    points: int
    last_epoch: int

    def value(self, epoch: float) -> float:
        return self.a - self.b * math.exp(-(epoch - 1) / self.tau)

    @property
    def determined(self) -> bool:
        """The asymptote means something: the curve has begun to bend within the epochs seen (tau at most the
        epochs seen) and rises (b > 0)."""
        return self.b > 0 and self.tau <= max(1, self.last_epoch)

    def epochs_to(self, target: float) -> float | None:
        """The epoch at which the fit reaches ``target``; None when the asymptote is below it."""
        if target >= self.a or self.b <= 0:
            return None
        return max(1.0, 1 - self.tau * math.log((self.a - target) / self.b))


def saturating_fit(history: Sequence[dict[str, Any]]) -> SaturatingFit | None:
    """The fit of a run's validation mIoU per epoch (None with fewer than 4 validated epochs or no fit)."""
    pts = [(int(h["epoch"]), float(h["val_miou"])) for h in history if h.get("val_miou") is not None]
    if len(pts) < 4:
        return None
    from scipy.optimize import curve_fit

    x = np.array([e for e, _ in pts], np.float64)
    y = np.array([v for _, v in pts], np.float64)

    def f(e, a, b, tau):
        return a - b * np.exp(-(e - 1) / tau)

    p0 = (min(1.0, y.max() + 0.05), max(1e-3, y.max() - y[0] + 0.05), max(1.0, len(x) / 3))
    try:
        (a, b, tau), _ = curve_fit(f, x, y, p0=p0, bounds=([0.0, -1.0, 0.05], [1.0, 2.0, 1e4]), maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    return SaturatingFit(float(a), float(b), float(tau), len(pts), int(x.max()))
