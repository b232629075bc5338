"""Runs that differ only by seed, read as one row (:func:`rows`): the mean of their scores and the spread
(:class:`Spread`), and whether a difference between two rows is larger than that spread (:func:`compare`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.studies.params import HEADLINE


@dataclass(frozen=True)
class Spread:
    """The scores (fractions) of a row's finished runs, of ``planned`` runs in all."""

    values: tuple[float, ...]
    planned: int

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))

    @property
    def lo(self) -> float:
        return float(min(self.values))

    @property
    def hi(self) -> float:
        return float(max(self.values))

    @property
    def width(self) -> float:
        """max - min (0 for one run)."""
        return self.hi - self.lo

    @property
    def std(self) -> float | None:
        """The sample standard deviation (ddof 1); None for one run."""
        return float(np.std(self.values, ddof=1)) if self.n > 1 else None

    def text(self, scale: float = 100.0) -> str:
        """``"64.3"`` for one run, ``"64.3 (62.0-66.1, 3 seeds)"`` for several (mean, min-max)."""
        if self.n == 1:
            return f"{scale * self.mean:.1f}"
        return f"{scale * self.mean:.1f} ({scale * self.lo:.1f}-{scale * self.hi:.1f}, {self.n} seeds)"


def rows(plans: Sequence[RunPlan]) -> dict[str, list[RunPlan]]:
    """The plans by table row (:attr:`RunPlan.row`), rows in plan order."""
    out: dict[str, list[RunPlan]] = {}
    for p in plans:
        out.setdefault(p.row, []).append(p)
    return out


def spread(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]], key: str = "miou") -> Spread | None:
    """The ``key`` scores of ``plans`` (one row) that have finished with a score; None if none has."""
    values = tuple(float(records[p.name][key]) for p in plans
                   if p.name in records and records[p.name][key] is not None)
    return Spread(values, len(plans)) if values else None


def headline_record(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """The headline run's record (the plan marked headline; in a plan without one, the run named DABNet-Lite)."""
    head = next((p for p in plans if p.headline), None)
    return records.get(head.name if head is not None else HEADLINE)


def headline_row(plans: Sequence[RunPlan]) -> list[RunPlan]:
    """The runs that the headline's goals are judged on: the long headline run where the plan has one (one seed,
    its own row), else DABNet-Lite's Table V row, every seed (its goals then read the row's mean)."""
    head = next((p for p in plans if p.headline), None)
    if head is not None and head.group is None:  # the long run, or a headline of one seed
        return [head]
    return list(rows(plans).get(head.row if head is not None else HEADLINE, []))


def class_means(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]]) -> list[float | None]:
    """Per class, the mean IoU over the finished runs of ``plans`` that have the class in their test split
    (None where none has)."""
    done = [records[p.name]["iou"] for p in plans if p.name in records and records[p.name]["miou"] is not None]
    if not done:
        return []
    out: list[float | None] = []
    for k in range(max(len(iou) for iou in done)):
        vals = [float(iou[k]) for iou in done if k < len(iou) and iou[k] is not None]
        out.append(float(np.mean(vals)) if vals else None)
    return out


def compare(a: Spread, b: Spread) -> tuple[float, bool | None]:
    """(mean of ``a`` - mean of ``b`` in points, whether that difference is larger than the spread: the wider of the
    two rows' min-max ranges; None with one run each, where no spread is known)."""
    diff = 100.0 * (a.mean - b.mean)
    if a.n == 1 and b.n == 1:
        return diff, None
    return diff, abs(diff) > 100.0 * max(a.width, b.width)


def compare_text(a: Spread, b: Spread) -> str:
    """The difference of two rows' means in words, with the spread it is measured against."""
    diff, larger = compare(a, b)
    if larger is None:
        return f"{diff:+.1f} points (one run each: no spread known, a seed alone may explain it)"
    width = 100.0 * max(a.width, b.width)
    if larger:
        return f"{diff:+.1f} points, larger than the spread ({width:.1f} points between seeds)"
    return f"{diff:+.1f} points, smaller than the spread ({width:.1f} points between seeds): not a difference"


__all__ = ["Spread", "class_means", "compare", "compare_text", "headline_record", "headline_row", "rows", "spread"]
