"""The goals of a study on real terrain (issue 32's MarsScapes study: :func:`marsscapes_goals`), judged on the
headline model's run against the colour classifier on the same split."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.studies.params import HEADLINE
from ctem.seg.studies.text import pct

MARS_MIOU = 0.65  #: DABNet-Lite's test mIoU on sols it did not train on
MARS_CLASS_IOU = 0.40  #: every mapped class
MARS_COLOUR_RATIO = 2.5  #: DABNet-Lite's mIoU over the colour classifier's
MARS_TRAIN_MINUTES = 60.0  #: at most this much training on the machine


def _headline_model_record(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """The headline model's run the goals are judged on: the long run when there is one, else its first run."""
    runs = [p for p in plans if p.model == HEADLINE and p.ratio is None and p.name in records]
    long = [p for p in runs if p.headline]
    chosen = long[0] if long else (runs[0] if runs else None)
    return records[chosen.name] if chosen is not None else None


def marsscapes_goals(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
                     classes: Sequence[str]) -> list[dict[str, str]]:
    """The real-terrain goals, each ``{"goal", "target", "measured", "verdict", "outlook"}`` (text)."""
    r = _headline_model_record(plans, records)
    names = ("DABNet-Lite test mIoU (sols not trained on)", "DABNet-Lite every class IoU",
             "DABNet-Lite vs the colour classifier", "DABNet-Lite training time")
    if r is None or r["miou"] is None:
        return [{"goal": g, "target": "-", "measured": "not run", "verdict": "not measured", "outlook": ""}
                for g in names]
    out = []
    m = r["miou"]
    out.append({"goal": names[0], "target": f">= {100 * MARS_MIOU:.0f} %", "measured": f"{pct(m)} %",
                "verdict": "met" if m >= MARS_MIOU else f"missed by {100 * (MARS_MIOU - m):.1f} points",
                "outlook": ""})
    present = [(c, v) for c, v in zip(classes, r["iou"], strict=False) if v is not None]
    worst = min(present, key=lambda cv: cv[1])
    below = [f"{c} {pct(v)} %" for c, v in present if v < MARS_CLASS_IOU]
    out.append({"goal": names[1], "target": f">= {100 * MARS_CLASS_IOU:.0f} %",
                "measured": f"lowest {worst[0]} {pct(worst[1])} %",
                "verdict": "met" if not below else f"missed by {100 * (MARS_CLASS_IOU - worst[1]):.1f} points",
                "outlook": f"Below the goal: {', '.join(below)}." if below else ""})
    c = r["colour"]["miou"]
    ratio = m / c if c else float("inf")
    out.append({"goal": names[2], "target": f">= {MARS_COLOUR_RATIO:g}x its mIoU",
                "measured": f"{pct(m)} % vs {pct(c)} % ({ratio:.2f}x)",
                "verdict": "met" if ratio >= MARS_COLOUR_RATIO else f"missed: {ratio:.2f}x", "outlook": ""})
    minutes = r["train_seconds"] / 60
    out.append({"goal": names[3], "target": f"<= {MARS_TRAIN_MINUTES:g} min",
                "measured": f"{minutes:.1f} min, {r['epochs']} epoch(s)",
                "verdict": "met" if minutes <= MARS_TRAIN_MINUTES else f"missed by {minutes - MARS_TRAIN_MINUTES:.1f} "
                                                                        "min", "outlook": ""})
    return out


__all__ = ["MARS_CLASS_IOU", "MARS_COLOUR_RATIO", "MARS_MIOU", "MARS_TRAIN_MINUTES", "marsscapes_goals"]
