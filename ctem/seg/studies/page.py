"""``docs/results.md`` and its pictures from ``RESULTS/studies.json`` and the run records alone
(:func:`write_results`; the text: :func:`results_markdown`)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ctem.io.atomic import write_bytes
from ctem.io.schema import read_json
from ctem.seg.benchmark_table import fmt
from ctem.seg.config import BLOCKS_GRID
from ctem.seg.studies.fit import saturating_fit
from ctem.seg.studies.goals import GOAL_MIOU, goals
from ctem.seg.studies.paper import (
    PAPER_FIG11_SKETCH,
    PAPER_FIG11_TEXT,
    PAPER_FULL_MIOU,
    PAPER_RECALL,
    PAPER_TABLE_IV,
    PAPER_TABLE_V,
)
from ctem.seg.studies.params import HEADLINE
from ctem.seg.studies.plan import RunPlan
from ctem.seg.studies.store import read_records
from ctem.seg.studies.text import _min, _pct


def _rel(path: Path, doc: Path) -> str:
    return Path(os.path.relpath(path, doc.parent)).as_posix()


def write_results(results: Path | str, doc: Path | str | None = None) -> str:
    """Regenerate the pictures (those that need no network) and the Markdown from ``results/studies.json`` and
    the run records alone; write ``doc`` (default ``results`` + ``.md``); return its text."""
    from ctem.seg.plots import plot_confusion, plot_learning_curve, plot_ratio_curve, plot_val_curves

    results = Path(results)
    doc = Path(doc) if doc is not None else results.with_suffix(".md")
    meta = read_json(results / "studies.json", "studies")
    plans = [RunPlan(name=p["name"], model=p["model"], options=tuple(sorted(
        (k, tuple(v) if isinstance(v, list) else v) for k, v in p["options"].items())), batch_size=p["batch_size"],
        tables=tuple(p["tables"]), ratio=p["ratio"], headline=p["headline"], time_limit_s=p["time_limit_s"])
        for p in meta["plan"]]
    records = read_records(results, plans)
    classes = meta["dataset"]["classes"]
    pictures: dict[str, str] = {}
    head = records.get(HEADLINE)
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
        pictures["confusion"] = f"confusion_{HEADLINE}.png"
        plot_confusion(np.asarray(head["confusion"]), classes, results / pictures["confusion"],
                       "DABNet-Lite: confusion on the test split (% of each true class)")
    t5 = {p.name: records[p.name] for p in plans if "table5" in p.tables and p.name in records}
    curves = {n: ([h["epoch"] for h in r["history"] if h.get("val_miou") is not None],
                  [100 * h["val_miou"] for h in r["history"] if h.get("val_miou") is not None]) for n, r in t5.items()}
    if any(len(c[0]) for c in curves.values()):
        pictures["table5_curves"] = "table5_val_curves.png"
        plot_val_curves(curves, results / pictures["table5_curves"], "Table V runs: validation mIoU per epoch")
    ratio = sorted((r for r in records.values() if r.get("full_ratio") is not None), key=lambda r: r["full_ratio"])
    ratio = [r for r in ratio if r["miou"] is not None]
    if ratio:
        pictures["ratio"] = "ratio_curve.png"
        n_img = ratio[0]["train_images"]
        plot_ratio_curve({"DABNet-Lite (ours)": ([r["full_ratio"] for r in ratio], [100 * r["miou"] for r in ratio])},
                         results / pictures["ratio"], f"test mIoU vs fully labelled share ({n_img} training images)",
                         reference={"paper (sketch from its text: >88, +4, flat after 20 %)": PAPER_FIG11_SKETCH})
    text = results_markdown(meta, plans, records, {k: _rel(results / v, doc) for k, v in pictures.items()},
                            {n: {k: _rel(results / v, doc) for k, v in r.get("pictures", {}).items()}
                             for n, r in records.items()})
    write_bytes(doc, text.encode())
    return text


def results_markdown(meta: dict[str, Any], plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
                     pictures: dict[str, str], run_pictures: dict[str, dict[str, str]]) -> str:
    """The text of ``docs/results.md`` (pure: the same inputs give the same text)."""
    classes = meta["dataset"]["classes"]
    devices = sorted({d for r in records.values() for d in r["fps"]}, key=lambda d: (d != "cpu", d))
    done = [p for p in plans if p.name in records]
    L: list[str] = []
    add = L.append
    add("# Results: the paper's segmentation studies at a stated budget")
    add("")
    add("<!-- Generated by tools/run_studies.py from studies.json and runs/*.json of its results folder; do not edit. "
        "Regenerate the text and pictures from the kept JSON alone with: python tools/run_studies.py --report-only "
        "-->")
    add("")
    add(f"Command: `{meta['command'] or 'tools/run_studies.py'}`")
    add("")
    dates = sorted(r["date"] for r in records.values())
    commits = sorted({r["commit"] or "unknown" for r in records.values()})
    add(f"Generated {meta['date']} (UTC) at commit `{meta['commit'] or 'unknown'}`. "
        + (f"{len(done)} of {len(plans)} runs finished, between {dates[0]} and {dates[-1]}, at commit(s) "
           + ", ".join(f"`{c}`" for c in commits) + "." if done else f"None of the {len(plans)} runs has finished."))
    add("")
    ds, mach, prm = meta["dataset"], meta["machine"], meta["params"]
    im = ds["images"]
    add(f"Dataset: `{ds['path']}` (fingerprint `{ds['fingerprint']}`): {im['train']} train / {im['val']} val / "
        f"{im['test']} test images at {ds['native_size'][0]}x{ds['native_size'][1]}, "
        f"{ds['partial_train_images']} train images with both a full label and a partial mask; classes "
        f"{', '.join(classes)}.")
    add("")
    cuda = f" ({mach['cuda_device']})" if mach.get("cuda_device") else ""
    add(f"Machine: {mach['device']}{cuda}, {mach['cpus']} CPU core(s) for this process, torch {mach['torch']}.")
    add("")
    add(_budget_text(meta, plans))
    add("")
    if len(done) < len(plans):
        missing = [p.name for p in plans if p.name not in records]
        add(f"**Not finished yet:** {', '.join(missing)} (their rows say so; run the command again to go on).")
        add("")

    add("## Goals")
    add("")
    add("| goal | target | measured | verdict |")
    add("|---|---|---|---|")
    gl = goals(records, classes)
    for g in gl:
        add(f"| {g['goal']} | {g['target']} | {g['measured']} | {g['verdict']} |")
    add("")
    for g in gl:
        if g["outlook"]:
            add(f"- {g['goal']}: {g['outlook']}")
    if any(g["outlook"] for g in gl):
        add("")

    head = records.get(HEADLINE)
    add("## Headline run: DABNet-Lite (Table V's last row, Table IV's (2, 2) batch-8 row)")
    add("")
    if head is None:
        add("Not run yet.")
    else:
        add(f"{head['epochs']} epoch(s) on {head['train_images']} training images in {_min(head['train_seconds'])} "
            f"min of training ({_limit(head)}; stopped by {head['stopped_by'].replace('_', ' ')}); test mIoU "
            f"**{_pct(head['miou'])} %** (paper: {PAPER_FULL_MIOU} %), pixel accuracy {_pct(head['pixel_accuracy'])} "
            f"%, colour classifier on the same training set {_pct(head['colour']['miou'])} %.")
        add("")
        add("| class | IoU (%) | recall (%) | colour classifier IoU (%) | colour classifier recall (%) |")
        add("|---|---|---|---|---|")
        for i, c in enumerate(classes):
            add(f"| {c} | {_pct(head['iou'][i])} | {_pct(head['recall'][i])} | {_pct(head['colour']['iou'][i])} | "
                f"{_pct(head['colour']['recall'][i])} |")
        add("")
        add(f"The paper (Fig. 8) reports a recall above {PAPER_RECALL:g} % for every terrain class.")
        add("")
        if "learning" in pictures:
            add(f"![DABNet-Lite learning curve]({pictures['learning']})")
            add("")
            add("Training loss and validation mIoU per epoch of the headline run"
                + (", with the saturating fit extended past the last epoch (dashed: an extrapolation, not a "
                   "measurement)." if _fit_shown(head) else "."))
            add("")
        if "confusion" in pictures:
            add(f"![DABNet-Lite confusion matrix]({pictures['confusion']})")
            add("")
        pred = run_pictures.get(HEADLINE, {}).get("predictions")
        if pred:
            add(f"![DABNet-Lite test predictions]({pred})")
            add("")
        add("| epoch | loss | lr | validation mIoU (%) | seconds |")
        add("|---|---|---|---|---|")
        for h in head["history"]:
            add(f"| {h['epoch']} | {h['loss']:.4f} | {h['lr']:.3g} | {_pct(h.get('val_miou'))} | {h['seconds']:.0f} |")
        add("")

    add("## Table V: comparison with the state of the art")
    add("")
    fps_cols = " | ".join(f"FPS ({d})" for d in devices)
    add(f"| Method | mIoU (%) | paper mIoU (%) | Params (M) | paper | FLOPs (G) | paper | {fps_cols} | paper FPS "
        "(GTX 1080) | epochs | train (min) |")
    add("|" + "---|" * (10 + len(devices)))
    for p in plans:
        if "table5" not in p.tables:
            continue
        paper = PAPER_TABLE_V.get(p.model)
        name = paper[0] if paper else p.model
        pm = (f"{paper[1]:.1f}", f"{paper[2]:.2f}", f"{paper[3]:.2f}", f"{paper[4]:.1f}") if paper else ("-",) * 4
        r = records.get(p.name)
        if r is None:
            add(f"| {name} | not run yet | {pm[0]} | - | {pm[1]} | - | {pm[2]} | "
                + " | ".join("-" for _ in devices) + f" | {pm[3]} | - | - |")
            continue
        fps = " | ".join(fmt(r["fps"].get(d)) for d in devices)
        add(f"| {name} | {_pct(r['miou'])} | {pm[0]} | {r['params'] / 1e6:.2f} | {pm[1]} | {r['gmac']:.2f} | {pm[2]} "
            f"| {fps} | {pm[3]} | {r['epochs']} | {_min(r['train_seconds'])} |")
    add("")
    add(_conventions(meta))
    add("")
    if "table5_curves" in pictures:
        add(f"![Table V validation curves]({pictures['table5_curves']})")
        add("")

    add("## Table IV: DABNet with different DAB module counts")
    add("")
    add(f"| M | N | Batch-size | mIoU (%) | paper mIoU (%) | Params (M) | paper | FLOPs (G) | paper | {fps_cols} | "
        "paper FPS (GTX 1080) | epochs | run |")
    add("|" + "---|" * (12 + len(devices)))
    for m, n, b in BLOCKS_GRID:
        paper4 = PAPER_TABLE_IV[(m, n, b)]
        p = next((q for q in plans if "table4" in q.tables and q.modules == (m, n) and q.batch_size == b), None)
        r = records.get(p.name) if p is not None else None
        pm = f"{paper4[0]:.1f}"
        if r is None:
            add(f"| {m} | {n} | {b} | {'not run yet' if p else 'not planned'} | {pm} | - | {paper4[1]:.2f} | - | "
                f"{paper4[2]:.1f} | " + " | ".join("-" for _ in devices) + f" | {paper4[3]:.1f} | - | "
                f"{p.name if p else '-'} |")
            continue
        fps = " | ".join(fmt(r["fps"].get(d)) for d in devices)
        add(f"| {m} | {n} | {b} | {_pct(r['miou'])} | {pm} | {r['params'] / 1e6:.2f} | {paper4[1]:.2f} | "
            f"{r['gmac']:.2f} | {paper4[2]:.1f} | {fps} | {paper4[3]:.1f} | {r['epochs']} | {p.name} |")
    add("")

    add("## Fig. 11: full vs partial annotation")
    add("")
    ratio_plans = [p for p in plans if p.ratio is not None]
    if not ratio_plans:
        add("Not planned (no ratios, or fig11 left out of the studies).")
    else:
        add("| Full (%) | Full imgs | Partial imgs | mIoU (%) | paper (its text) | colour classifier mIoU (%) | epochs "
            "| train (min) |")
        add("|---|---|---|---|---|---|---|---|")
        for p in ratio_plans:
            r = records.get(p.name)
            paper = PAPER_FIG11_TEXT.get(p.ratio, "-")
            if r is None:
                add(f"| {p.ratio:g} | - | - | not run yet | {paper} | - | - | - |")
                continue
            add(f"| {p.ratio:g} | {r['n_full']} | {r['n_partial']} | {_pct(r['miou'])} | {paper} | "
                f"{_pct(r['colour']['miou'])} | {r['epochs']} | {_min(r['train_seconds'])} |")
        add("")
        add("The paper prints no values for Fig. 11; its text says: above 88 % mIoU with partial labels only, about "
            "+4 points at 10 % full, the rise slowing at 20 % and about +1 point more up to 100 %, on 500 training "
            "images. The dashed curve in the picture is a sketch of that text, not the paper's data.")
        add("")
        if "ratio" in pictures:
            add(f"![Fig. 11 ratio curve]({pictures['ratio']})")
            add("")

    add("## Per-class IoU and recall of every run")
    add("")
    add("| run | mIoU (%) | " + " | ".join(f"IoU {c}" for c in classes) + " | "
        + " | ".join(f"recall {c}" for c in classes) + " | colour mIoU (%) |")
    add("|" + "---|" * (3 + 2 * len(classes)))
    for p in done:
        r = records[p.name]
        add(f"| {p.name} | {_pct(r['miou'])} | " + " | ".join(_pct(v) for v in r["iou"]) + " | "
            + " | ".join(_pct(v) for v in r["recall"]) + f" | {_pct(r['colour']['miou'])} |")
    add("")

    add("## Runs and their budget")
    add("")
    add("| run | tables | training images | limit (min) | trained (min) | epochs | stopped by | resumed after epoch | "
        "outside the budget (min) | date | commit |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    earlier = []
    for p in plans:
        r = records.get(p.name)
        lim = _min(p.time_limit_s) if p.time_limit_s is not None else "none"
        tables = ", ".join({"table5": "V", "table4": "IV", "fig11": "Fig. 11"}[t] for t in p.tables)
        if r is None:
            add(f"| {p.name} | {tables} | - | {lim} | not run yet | - | - | - | - | - | - |")
            continue
        if r["time_limit_s"] != p.time_limit_s or r["max_epochs"] != prm["max_epochs"]:
            earlier.append(p.name)
            lim = _min(r["time_limit_s"]) if r["time_limit_s"] is not None else "none"
        extra = sum(r["seconds"].values())
        add(f"| {p.name} | {tables} | {r['train_images']} | {lim} | {_min(r['train_seconds'])} | {r['epochs']} | "
            f"{r['stopped_by'].replace('_', ' ')} | {r['resumed_from_epoch'] or '-'} | {_min(extra)} | {r['date']} | "
            f"`{(r['commit'] or 'unknown')[:12]}` |")
    add("")
    if earlier:
        add(f"**From an earlier plan** (another time limit or epoch cap; their limit is shown): {', '.join(earlier)}. "
            "Run the command again with --overwrite to redo them under this one.")
        add("")
    used = sum(r["train_seconds"] for r in records.values())
    extra = sum(sum(r["seconds"].values()) for r in records.values())
    add(f"Training used {_min(used)} min in all; validation is inside each run's training time; evaluation on the "
        f"test split, profiling and the colour classifier took {_min(extra)} min more. Parameters: "
        + ", ".join(f"{k} {json.dumps(v)}" for k, v in prm.items()) + ".")
    return "\n".join(L) + "\n"


def _fit_shown(head: dict[str, Any]) -> bool:
    fit = saturating_fit(head["history"])
    return fit is not None and fit.determined


def _limit(r: dict[str, Any]) -> str:
    return f"limit {_min(r['time_limit_s'])} min" if r["time_limit_s"] is not None else "no time limit"


def _budget_text(meta: dict[str, Any], plans: Sequence[RunPlan]) -> str:
    prm, ds = meta["params"], meta["dataset"]
    size = f"{ds['training_size'][0]}x{ds['training_size'][1]}"
    head = plans[0]
    if head.time_limit_s is None:
        budget = (f"Budget: no time limit: every run trains {prm['max_epochs']} epochs (the paper's training budget; "
                  "the paper gives no epoch count, 100 is ours)")
    else:
        total = sum(p.time_limit_s or 0.0 for p in plans) / 60
        other = [p.time_limit_s for p in plans[1:]]
        budget = (f"Budget: {total:.4g} min of training wall time for the whole set: the headline run up to "
                  f"{_min(head.time_limit_s)} min, each of the {len(other)} other runs up to "
                  f"{_min(other[0])} min" if other else
                  f"Budget: {total:.4g} min of training wall time: the headline run up to {_min(head.time_limit_s)} "
                  "min")
        budget += (f", at most {prm['max_epochs']} epochs per run. A run stops before an epoch that would end past its "
                   "limit at its mean pace so far (at least one epoch, so a run whose first epoch is longer than its "
                   "limit overshoots it: the runs table shows limit and use)")
    return (budget + f". Training at {size}, batch {prm['batch_size']} (Table IV: its grid's), seed {prm['seed']}, "
            f"augmentation {'on' if prm['augment'] else 'off'}, the paper's recipe otherwise (weighted cross-entropy, "
            "Adam lr 1e-3, weight decay 5e-4, lr x0.96 per epoch); validation mIoU after every epoch; test scores in "
            "the mmsegmentation convention at the labels' own resolution. Times on a shared machine are noisy, and a "
            "time budget makes the epoch counts (so the scores) depend on the machine's speed.")


def _conventions(meta: dict[str, Any]) -> str:
    prm = meta["params"]
    ph, pw = prm["profile_size"]
    return (f"FLOPs (G): ptflops multiply-adds at {ph}x{pw} (the paper's convention). FPS: batch 1 at {ph}x{pw}, "
            f"median of {prm['fps_repeats']} after {prm['fps_warmup']} warm-up, CPU with {prm['profile_threads']} "
            "thread(s) (the paper's FPS are on a GTX 1080). Paper figures: Tables IV and V of the reference paper.")
