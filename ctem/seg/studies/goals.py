"""The goals of this reproduction (issue 18) and their verdicts from the run records (:func:`goals`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.studies.fit import saturating_fit
from ctem.seg.studies.params import HEADLINE
from ctem.seg.studies.spread import class_means, compare_text, headline_record, headline_row, rows, spread
from ctem.seg.studies.text import pct

GOAL_MIOU = 0.85
GOAL_CLASS_IOU = 0.60
GOAL_COLOUR_MIOU = 0.40
GOAL_PARTIAL_GAP = 6.0  #: points: partial-only (0 %) within this of 100 % full
GOAL_FLAT_FRACTION = 0.5  #: flattening: the rise 20 -> 100 % at most this share of the rise 0 -> 20 % ...
GOAL_FLAT_POINTS = 1.0  #: ... or at most this many points
MIN_SEEDS = 3  #: the rows a comparison rests on: at least this many seeds


def goals(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
          classes: Sequence[str]) -> list[dict[str, str]]:
    """The goals of the reproduction, each ``{"goal", "target", "measured", "verdict", "outlook"}`` (text). The
    headline's goals are judged on the long headline run where there is one, else on the mean of DABNet-Lite's
    seeds (:func:`~ctem.seg.studies.spread.headline_row`); Table V's comparison and Fig. 11's on the means of
    their rows' seeds; the spread is printed wherever there are several seeds."""
    out: list[dict[str, str]] = []
    head = headline_record(plans, records)
    judged = headline_row(plans)
    row = spread(judged, records) if judged else None
    fit = saturating_fit(head["history"]) if head else None

    def outlook_for(target: float) -> str:
        if head is None:
            return ""
        per_epoch = head["train_seconds"] / max(1, head["epochs"]) / 60
        last_val = next((h["val_miou"] for h in reversed(head["history"]) if h.get("val_miou") is not None), None)
        gap = (f" The test mIoU is {100 * (head['miou'] - last_val):+.1f} points from the last validation mIoU."
               if last_val is not None and head["miou"] is not None else "")
        if judged and len(judged) > 1:
            gap = gap + f" (The curve is the first seed's run, {head['miou'] * 100:.1f} % on the test split.)"
        if fit is None:
            return ("No extrapolation: fewer than 4 validated epochs (or no fit)." + gap).strip()
        if not fit.determined:
            return (f"Extrapolation not determined: over {fit.points} epochs the validation curve has not begun to "
                    f"saturate (fitted time constant {fit.tau:.1f} epochs); more epochs would still raise it." + gap)
        reach = fit.epochs_to(target)
        text = (f"Extrapolation (a fit, not a measurement): validation mIoU(e) = a - b exp(-(e-1)/tau) over "
                f"{fit.points} epochs gives an asymptote a = {100 * fit.a:.1f} % (tau = {fit.tau:.1f} epochs).")
        if reach is None:
            text += f" That is below {100 * target:.0f} %: this recipe at this size does not reach it by more epochs."
        else:
            text += (f" It reaches {100 * target:.0f} % at about epoch {reach:.0f}: about {reach * per_epoch:.0f} "
                     f"min of training in all at the measured {per_epoch:.2f} min per epoch.")
        return text + gap

    if head is None:
        out.append({"goal": "DABNet-Lite test mIoU", "target": ">= 85 %", "measured": "not run",
                    "verdict": "not measured", "outlook": ""})
    else:
        m = row.mean if row is not None else head["miou"]
        met = m is not None and m >= GOAL_MIOU
        seeds = row is not None and row.n > 1
        out.append({"goal": "DABNet-Lite test mIoU" + (" (mean of seeds)" if seeds else ""),
                    "target": f">= {100 * GOAL_MIOU:.0f} %",
                    "measured": f"{row.text() if row is not None else pct(m)} %",
                    "verdict": _verdict(met, GOAL_MIOU - (m or 0.0)),
                    "outlook": "" if met else outlook_for(GOAL_MIOU)})
        ious = class_means(judged, records) if seeds else head["iou"]
        present = [(c, v) for c, v in zip(classes, ious, strict=False) if v is not None]
        worst = min(present, key=lambda cv: cv[1]) if present else None
        below = [f"{c} {pct(v)} %" for c, v in present if v < GOAL_CLASS_IOU]
        met = worst is not None and worst[1] >= GOAL_CLASS_IOU
        measured = f"lowest {worst[0]} {pct(worst[1])} %" if worst else "no class in the test split"
        absent = [c for c, v in zip(classes, ious, strict=False) if v is None]
        if absent:
            measured += f" ({', '.join(absent)}: not in the test split)"
        outlook = ""
        if not met and worst is not None:
            once = f"once per seed ({row.n} runs, mean shown)" if seeds else "once"
            outlook = (f"Below the goal: {', '.join(below)}. Per-class IoU is measured {once}, on the test split "
                       "after the last epoch; the learning curve (validation mIoU, previous line) is the guide to what "
                       "more epochs would give.")
        out.append({"goal": "DABNet-Lite every class IoU" + (" (means of seeds)" if seeds else ""),
                    "target": f">= {100 * GOAL_CLASS_IOU:.0f} %",
                    "measured": measured,
                    "verdict": _verdict(met, GOAL_CLASS_IOU - worst[1] if worst else float("nan")),
                    "outlook": outlook})
        c = head["colour"]["miou"]
        met = c is not None and c <= GOAL_COLOUR_MIOU
        out.append({"goal": "colour classifier test mIoU (same training set)",
                    "target": f"<= {100 * GOAL_COLOUR_MIOU:.0f} %", "measured": f"{pct(c)} %",
                    "verdict": _verdict(met, (c or 0.0) - GOAL_COLOUR_MIOU),
                    "outlook": "" if met else "The colour classifier has no training budget: above the goal, the "
                                              "classes of this dataset are separable by colour alone to that extent."})
    out.extend(_table5_goal(plans, records))
    by_ratio = {ps[0].ratio: ps for ps in rows(plans).values() if ps[0].ratio is not None}
    spreads = {k: s for k, ps in by_ratio.items() if (s := spread(ps, records)) is not None}
    m = {k: 100 * s.mean for k, s in spreads.items()}
    if 0.0 in m and 100.0 in m:
        gap = m[100.0] - m[0.0]
        met = gap <= GOAL_PARTIAL_GAP
        outlook = ""
        if not met:
            first = {k: next(records[p.name] for p in by_ratio[k] if p.name in records) for k in (0.0, 100.0)}
            fits = {k: saturating_fit(first[k]["history"]) for k in (0.0, 100.0)}
            if all(f is not None and f.determined for f in fits.values()):
                outlook = (f"Extrapolation (fits of validation mIoU per epoch, not measurements): asymptotes "
                           f"{100 * fits[0.0].a:.1f} % (0 % full) and {100 * fits[100.0].a:.1f} % (100 % full), "
                           f"a gap of {100 * (fits[100.0].a - fits[0.0].a):.1f} points.")
            else:
                outlook = ("No extrapolation: the validation curves of the 0 % and 100 % runs are too short to fit "
                           "(at least 4 epochs, and bending) - more epochs per run are needed first.")
        # the gap to two places: rounded to one, 5.96 would read "+6.0" beside a verdict of "within 6"
        measured = f"{spreads[0.0].text()} % vs {spreads[100.0].text()} % ({gap:+.2f} points"
        measured += (f"; {compare_text(spreads[100.0], spreads[0.0])})" if spreads[0.0].n > 1 or spreads[100.0].n > 1
                     else ")")
        out.append({"goal": "Fig. 11: partial labels only vs 100 % full (means)", "target": f"within "
                    f"{GOAL_PARTIAL_GAP:g} points", "measured": measured,
                    "verdict": _verdict(met, gap - GOAL_PARTIAL_GAP, unit=" points"), "outlook": outlook})
    else:
        out.append({"goal": "Fig. 11: partial labels only vs 100 % full (means)", "target": f"within "
                    f"{GOAL_PARTIAL_GAP:g} points", "measured": "the 0 % and 100 % runs are needed",
                    "verdict": "not measured",
                    "outlook": ""})
    if all(k in m for k in (0.0, 20.0, 100.0)):
        before, after = m[20.0] - m[0.0], m[100.0] - m[20.0]
        allowed = max(GOAL_FLAT_POINTS, GOAL_FLAT_FRACTION * before)
        met = after <= allowed
        out.append({"goal": "Fig. 11: flattening after 20 % (means)",
                    "target": f"rise 20 -> 100 % <= max({GOAL_FLAT_POINTS:g} point, {GOAL_FLAT_FRACTION:g} x rise "
                              "0 -> 20 %)",
                    "measured": f"rise 0 -> 20 %: {before:+.1f}, 20 -> 100 %: {after:+.1f} points",
                    "verdict": _verdict(met, after - allowed, unit=" points"),
                    "outlook": "" if met else "Each ratio run had a short budget; their curves differ by noise as "
                                              "much as by labels until each has trained for longer."})
    else:
        out.append({"goal": "Fig. 11: flattening after 20 % (means)", "target": "rise 20 -> 100 % small",
                    "measured": "the 0, 20 and 100 % runs are needed", "verdict": "not measured", "outlook": ""})
    return out


def _table5_goal(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]]) -> list[dict[str, str]]:
    """Table V at an equal budget: DABNet-Lite's row against the best peer's (the other repeated row), by means."""
    by_row = {r: ps for r, ps in rows(plans).items()
              if "table5" in ps[0].tables and not ps[0].headline or r == HEADLINE}
    repeated = [r for r, ps in by_row.items() if len(ps) > 1 and ps[0].model != HEADLINE]
    if HEADLINE not in by_row or not repeated:
        return []
    peer = repeated[0]
    a, b = spread(by_row[HEADLINE], records), spread(by_row[peer], records)
    goal = f"Table V at an equal budget: DABNet-Lite vs {peer} (means)"
    target = f">= {MIN_SEEDS} seeds each"
    if a is None or b is None:
        return [{"goal": goal, "target": target, "measured": "not run yet", "verdict": "not measured",
                 "outlook": ""}]
    met = a.n >= MIN_SEEDS and b.n >= MIN_SEEDS
    return [{"goal": goal, "target": target, "measured": f"{a.text()} % vs {b.text()} %: {compare_text(a, b)}",
             "verdict": "met" if met else f"missed: {min(a.n, b.n)} seed(s)", "outlook": ""}]


def _verdict(met: bool, by: float, unit: str | None = None) -> str:
    if met:
        return "met"
    if not np.isfinite(by):
        return "missed"
    return f"missed by {by:.1f}{unit}" if unit is not None else f"missed by {100 * by:.1f} points"
