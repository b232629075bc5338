"""The studies' pictures and what the results document is made of, from ``RESULTS/studies.json`` and the run
records alone (:func:`load_results`, :func:`draw_pictures`). The document itself (``docs/results.md``) is the
command line's to write (:mod:`ctem.cli.studies_page`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem.io.schema import read_json
from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.plots import plot_confusion, plot_learning_curve, plot_ratio_curve, plot_row_bars, plot_val_curves
from ctem.seg.studies.fit import saturating_fit
from ctem.seg.studies.goals import GOAL_MIOU
from ctem.seg.studies.paper import PAPER_FIG11_SKETCH, PAPER_TABLE_V
from ctem.seg.studies.spread import headline_record, rows, spread
from ctem.seg.studies.store import read_records


@dataclass
class StudiesResults:
    """What a results folder holds: the invocation (``studies.json``), its plan and the records of its runs."""

    meta: dict[str, Any]  #: the content of studies.json
    plans: list[RunPlan]
    records: dict[str, dict[str, Any]]  #: by run name, the runs that have finished


def load_results(results: Path | str) -> StudiesResults:
    """``results/studies.json`` (validated) and the records of its plan's runs that exist."""
    results = Path(results)
    meta = read_json(results / "studies.json", "studies")
    plans = [RunPlan.from_json(p) for p in meta["plan"]]
    return StudiesResults(meta, plans, read_records(results, plans))


def draw_pictures(results: Path | str, loaded: StudiesResults | None = None) -> dict[str, str]:
    """Draw the pictures that need no network into ``results`` from the kept JSON alone: the headline run's learning
    curve and confusion, Table V's validation curves, Fig. 11's curve. Returns the files by kind (``learning``,
    ``confusion``, ``table5_curves``, ``table5_bars``, ``ratio``), those that were drawn."""
    results = Path(results)
    loaded = loaded if loaded is not None else load_results(results)
    meta, plans, records = loaded.meta, loaded.plans, loaded.records
    classes = meta["dataset"]["classes"]
    pictures: dict[str, str] = {}
    head = headline_record(plans, records)
    if head is not None:
        fit = saturating_fit(head["history"])
        extra = None
        if fit is not None and fit.determined:
            last = head["epochs"]
            stop = int(max(last * 3, (fit.epochs_to(GOAL_MIOU) or 0) * 1.1, last + 5))
            xs = list(np.linspace(1, stop, 60))
            extra = (xs, [100 * fit.value(x) for x in xs], f"fit a - b exp(-(e-1)/tau): asymptote "
                                                           f"{100 * fit.a:.1f} % (extrapolation)")
        pictures["learning"] = "learning_curve.png"
        plot_learning_curve(head["history"], results / pictures["learning"],
                            f"DABNet-Lite (headline run): {head['epochs']} epoch(s), "
                            f"{head['train_seconds'] / 60:.0f} min", extrapolation=extra,
                            goal=(100 * GOAL_MIOU, f"goal {100 * GOAL_MIOU:.0f} %"))
        pictures["confusion"] = f"confusion_{head['name']}.png"
        plot_confusion(np.asarray(head["confusion"]), classes, results / pictures["confusion"],
                       "DABNet-Lite: confusion on the test split (% of each true class)")
    t5 = {p.name: records[p.name] for p in plans if "table5" in p.tables and p.name in records}
    curves = {n: ([h["epoch"] for h in r["history"] if h.get("val_miou") is not None],
                  [100 * h["val_miou"] for h in r["history"] if h.get("val_miou") is not None]) for n, r in t5.items()}
    if any(len(c[0]) for c in curves.values()):
        pictures["table5_curves"] = "table5_val_curves.png"
        plot_val_curves(curves, results / pictures["table5_curves"], "Table V runs: validation mIoU per epoch")
    by_row = rows(plans)
    bars = []
    for ps in by_row.values():
        s = spread(ps, records)
        if "table5" in ps[0].tables and s is not None:
            name = PAPER_TABLE_V[ps[0].model][0] if ps[0].model in PAPER_TABLE_V else ps[0].model
            bars.append((name + (" (long budget)" if ps[0].name.endswith("-long") else ""),
                         100 * s.mean, 100 * s.lo, 100 * s.hi))
    if any(len(ps) > 1 for ps in by_row.values()) and bars:
        pictures["table5_bars"] = "table5_bars.png"
        plot_row_bars(bars, results / pictures["table5_bars"], "Table V at an equal budget: test mIoU")
    ratio = sorted(((ps[0].ratio, s) for ps in by_row.values() if ps[0].ratio is not None
                    and (s := spread(ps, records)) is not None), key=lambda rs: rs[0])
    if ratio:
        pictures["ratio"] = "ratio_curve.png"
        first = next(records[p.name] for p in plans if p.ratio is not None and p.name in records)
        xs = [r for r, _ in ratio]
        several = any(s.n > 1 for _, s in ratio)
        plot_ratio_curve({"DABNet-Lite (ours)" + (": mean over seeds" if several else ""):
                          (xs, [100 * s.mean for _, s in ratio])},
                         results / pictures["ratio"], f"test mIoU vs fully labelled share ({first['train_images']} "
                         "training images)",
                         reference={"paper (sketch from its text: >88, +4, flat after 20 %)": PAPER_FIG11_SKETCH},
                         bands={"DABNet-Lite (ours): mean over seeds": ([100 * s.lo for _, s in ratio],
                                                                         [100 * s.hi for _, s in ratio])}
                         if several else None)
    return pictures


__all__ = ["StudiesResults", "draw_pictures", "load_results"]
