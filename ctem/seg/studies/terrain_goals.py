"""The goals of a study on real terrain (issue 32's MarsScapes study: :func:`marsscapes_goals`), judged on the
headline model's runs against the colour classifier on the same split."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.studies.spread import class_means, headline_row, spread
from ctem.seg.studies.text import pct

MARS_MIOU = 0.65  #: DABNet-Lite's test mIoU on sols it did not train on
MARS_CLASS_IOU = 0.40  #: every mapped class
MARS_COLOUR_RATIO = 2.5  #: DABNet-Lite's mIoU over the colour classifier's
MARS_TRAIN_MINUTES = 60.0  #: at most this much training on the machine


def marsscapes_goals(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
                     classes: Sequence[str]) -> list[dict[str, str]]:
    """The real-terrain goals, each ``{"goal", "target", "measured", "verdict", "outlook"}`` (text), judged on the
    long headline run where there is one, else on the mean of DABNet-Lite's seeds (spread printed)."""
    judged = [p for p in headline_row(plans) if p.name in records and records[p.name]["miou"] is not None]
    names = ("DABNet-Lite test mIoU (sols not trained on)", "DABNet-Lite every class IoU",
             "DABNet-Lite vs the colour classifier", "DABNet-Lite training time")
    row = spread(judged, records)
    if row is None:
        return [{"goal": g, "target": "-", "measured": "not run", "verdict": "not measured", "outlook": ""}
                for g in names]
    seeds = " (mean of seeds)" if row.n > 1 else ""
    out = []
    m = row.mean
    out.append({"goal": names[0] + seeds, "target": f">= {100 * MARS_MIOU:.0f} %", "measured": f"{row.text()} %",
                "verdict": "met" if m >= MARS_MIOU else f"missed by {100 * (MARS_MIOU - m):.1f} points",
                "outlook": ""})
    present = [(c, v) for c, v in zip(classes, class_means(judged, records), strict=False) if v is not None]
    worst = min(present, key=lambda cv: cv[1])
    below = [f"{c} {pct(v)} %" for c, v in present if v < MARS_CLASS_IOU]
    out.append({"goal": names[1] + (" (means of seeds)" if seeds else ""),
                "target": f">= {100 * MARS_CLASS_IOU:.0f} %", "measured": f"lowest {worst[0]} {pct(worst[1])} %",
                "verdict": "met" if not below else f"missed by {100 * (MARS_CLASS_IOU - worst[1]):.1f} points",
                "outlook": f"Below the goal: {', '.join(below)}." if below else ""})
    colours = [records[p.name]["colour"]["miou"] for p in judged if records[p.name]["colour"]["miou"] is not None]
    c = sum(colours) / len(colours) if colours else None
    ratio = m / c if c else float("inf")
    out.append({"goal": names[2] + seeds, "target": f">= {MARS_COLOUR_RATIO:g}x its mIoU",
                "measured": f"{pct(m)} % vs {pct(c)} % ({ratio:.2f}x)",
                "verdict": "met" if ratio >= MARS_COLOUR_RATIO else f"missed: {ratio:.2f}x", "outlook": ""})
    longest = max(judged, key=lambda p: records[p.name]["train_seconds"])
    minutes = records[longest.name]["train_seconds"] / 60
    out.append({"goal": names[3], "target": f"<= {MARS_TRAIN_MINUTES:g} min",
                "measured": f"{minutes:.1f} min, {records[longest.name]['epochs']} epoch(s)"
                            + (" (the longest of its seeds)" if row.n > 1 else ""),
                "verdict": "met" if minutes <= MARS_TRAIN_MINUTES else f"missed by {minutes - MARS_TRAIN_MINUTES:.1f} "
                                                                        "min", "outlook": ""})
    return out


__all__ = ["MARS_CLASS_IOU", "MARS_COLOUR_RATIO", "MARS_MIOU", "MARS_TRAIN_MINUTES", "marsscapes_goals"]
