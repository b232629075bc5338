"""``docs/results.md``: the studies' results folder (``studies.json``, ``runs/*.json`` and the pictures) rendered
as Markdown, here on the command line's side (the library draws the pictures and judges the goals:
:mod:`ctem.seg.studies`). :func:`write_page` writes the document; :func:`results_markdown` is its text."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from statistics import fmean
from typing import Any
from urllib.parse import quote

import numpy as np

from ctem.io.atomic import write_bytes
from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.benchmark_table import crop_words, fmt
from ctem.seg.config import BLOCKS_GRID
from ctem.seg.studies import (
    HEADLINE,
    PAPER_FIG11_TEXT,
    PAPER_FULL_MIOU,
    PAPER_RECALL,
    PAPER_TABLE_IV,
    PAPER_TABLE_V,
    StudiesResults,
    compare_text,
    goals,
    headline_record,
    load_results,
    minutes,
    pct,
    rows,
    saturating_fit,
    spread,
)
from ctem.seg.studies.spread import headline_row
from ctem.seg.studies.terrain_goals import marsscapes_goals


def code(text: str) -> str:
    """``text`` as a Markdown code span on one line: a path from elsewhere cannot close the span or start a line of
    its own markup."""
    return "`" + " ".join(str(text).replace("`", "'").split()) + "`"


def _rel(path: Path, doc: Path) -> str:
    return Path(os.path.relpath(path, doc.parent)).as_posix()


def write_page(results: Path | str, doc: Path | str, loaded: StudiesResults, pictures: dict[str, str]) -> str:
    """Write ``doc`` from the results folder ``results`` (``loaded``: its JSON; ``pictures``: the files that
    :func:`ctem.seg.studies.draw_pictures` drew there, by kind), with links relative to ``doc``; return its text."""
    results, doc = Path(results), Path(doc)
    subs = sorted(p.parent for p in results.glob("*/studies.json"))
    text = results_markdown(loaded.meta, loaded.plans, loaded.records,
                            {k: _rel(results / v, doc) for k, v in pictures.items()},
                            {n: {k: _rel(results / v, doc) for k, v in r.get("pictures", {}).items()}
                             for n, r in loaded.records.items()},
                            at_one_budget=[(sub.name, heading_anchor(section_heading(sub.name, r.meta)))
                                           for sub in subs if _table5_at_one_budget(r := load_results(sub))])
    for sub in subs:
        text += "\n" + terrain_section(sub, doc)
    write_bytes(doc, text.encode())
    return text


def section_heading(name: str, meta: dict[str, Any]) -> str:
    """The heading of the section of the results folder ``name`` (its studies.json's ``meta``), without the
    ``##``."""
    prm, ds = meta["params"], meta["dataset"]
    seeds = prm.get("seeds") or [prm.get("seed")]
    what = ("real Mars terrain (MarsScapes)" if prm.get("goals") == "marsscapes"
            else f"the synthetic yard, every run at one budget, {len(seeds)} seed(s) ({Path(ds['path']).name})")
    return f"{what[0].upper() + what[1:]}: `{name}`"


def heading_anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading: lower case, without the characters that are neither word
    characters, hyphens nor spaces (backticks, emphasis marks and underscores dropped first), spaces as
    hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def terrain_section(results: Path, doc: Path) -> str:
    """A section of ``doc`` for the studies of another dataset kept inside the results folder (``results``: its own
    studies.json and runs, e.g. the real-terrain study): its command, dataset, budget, goals and per-class table, and
    a link to its own page where there is one."""
    loaded = load_results(results)
    meta, plans, records = loaded.meta, loaded.plans, loaded.records
    classes, prm, ds = meta["dataset"]["classes"], meta["params"], meta["dataset"]
    judge = marsscapes_goals if prm.get("goals") == "marsscapes" else goals
    L = [f"## {section_heading(results.name, meta)}", ""]
    L.append(f"Command: `{meta['command'] or 'ctem studies'}`; dataset `{ds['path']}` (fingerprint "
             f"`{ds['fingerprint']}`): {ds['images']['train']} train / {ds['images']['val']} val / "
             f"{ds['images']['test']} test images; classes {', '.join(classes)}. {_budget_text(meta, plans)}")
    L.append("")
    page = results.with_suffix(".md")
    if page.is_file():
        L += [f"Its own page, with the learning curves and pictures: [{page.name}]({_rel(page, doc)}).", ""]
    L += ["| goal | target | measured | verdict |", "|---|---|---|---|"]
    gl = judge(plans, records, classes)
    L += [f"| {g['goal']} | {g['target']} | {g['measured']} | {g['verdict']} |" for g in gl]
    L.append("")
    L += [f"- {g['goal']}: {g['outlook']}" for g in gl if g["outlook"]]
    L += ["", "| Method | mIoU (%) | " + " | ".join(f"{c} IoU" for c in classes) + " | epochs | train (min) |",
          "|" + "---|" * (4 + len(classes))]
    colour = None
    for row, group in rows(plans).items():  # the runs of a row differ by seed only: mean (min-max) and mean IoUs
        done_here = [records[p.name] for p in group if p.name in records]
        if not done_here:
            L.append(f"| {row} | not run yet |" + " - |" * (len(classes) + 2))
            continue
        paper = PAPER_TABLE_V.get(group[0].model)
        name = paper[0] if paper and row == group[0].model else row  # the long run, Fig. 11's: their own names
        per_class = np.mean([[np.nan if v is None else v for v in r["iou"]] for r in done_here], axis=0)
        L.append(f"| {name} | {spread(group, records).text()} | "
                 + " | ".join(pct(None if np.isnan(v) else float(v)) for v in per_class)
                 + f" | {_epochs(done_here)} | {minutes(fmean(r['train_seconds'] for r in done_here))} |")
        colour = colour or done_here[0]["colour"]
    if colour is not None:
        L.append(f"| colour classifier (same training set) | {pct(colour['miou'])} | "
                 + " | ".join(pct(v) for v in colour["iou"]) + " | - | - |")
    return "\n".join(L) + "\n"


def results_markdown(meta: dict[str, Any], plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
                     pictures: dict[str, str], run_pictures: dict[str, dict[str, str]],
                     at_one_budget: Sequence[tuple[str, str]] = ()) -> str:
    """The text of ``docs/results.md`` (pure: the same inputs give the same text). ``at_one_budget``: the sections
    below (results folders inside this one) whose Table V ran every row at one budget, linked from the warning
    where this one's did not: (folder name, anchor of its heading) each."""
    classes = meta["dataset"]["classes"]
    devices = sorted({d for r in records.values() for d in r["fps"]}, key=lambda d: (d != "cpu", d))
    done = [p for p in plans if p.name in records]
    L: list[str] = []
    add = L.append
    add("# Results: the paper's segmentation studies at a stated budget" if meta["params"].get("goals") != "marsscapes"
        else "# Results: segmentation of real Mars terrain (MarsScapes) at a stated budget")
    add("")
    add("<!-- Generated by ctem studies from studies.json and runs/*.json of its results folder; do not edit. "
        "Regenerate the text and pictures from the kept JSON alone with: ctem studies --report-only -->")
    add("")
    add(f"Command: `{meta['command'] or 'ctem studies'}`")
    add("")
    dates = sorted(r["date"] for r in records.values())
    commits = sorted({r["commit"] or "unknown" for r in records.values()})
    add(f"Generated {meta['date']} (UTC) at commit `{meta['commit'] or 'unknown'}`. "
        + (f"{len(done)} of {len(plans)} runs finished, between {dates[0]} and {dates[-1]}, at commit(s) "
           + ", ".join(f"`{c}`" for c in commits) + "." if done else f"None of the {len(plans)} runs has finished."))
    add("")
    ds, mach, prm = meta["dataset"], meta["machine"], meta["params"]
    im = ds["images"]
    add(f"Dataset: {code(ds['path'])} (fingerprint {code(ds['fingerprint'])}): {im['train']} train / {im['val']} val / "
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
    gl = (marsscapes_goals if prm.get("goals") == "marsscapes" else goals)(plans, records, classes)
    for g in gl:
        add(f"| {g['goal']} | {g['target']} | {g['measured']} | {g['verdict']} |")
    add("")
    for g in gl:
        if g["outlook"]:
            add(f"- {g['goal']}: {g['outlook']}")
    if any(g["outlook"] for g in gl):
        add("")

    head = headline_record(plans, records)
    head_plan = next((p for p in plans if p.headline), None)
    if head_plan is not None and head_plan.name != HEADLINE:
        add(f"## Headline run: DABNet-Lite at the long budget ({head_plan.name}: its own row of Table V)")
    else:
        add("## Headline run: DABNet-Lite (Table V's last row, Table IV's (2, 2) batch-8 row)")
    add("")
    if head is None:
        add("Not run yet.")
    else:
        seeds = headline_row(plans)
        if len(seeds) > 1:
            add(f"The run of the first seed ({seeds[0].seed}) of the row's {len(seeds)}, with its pictures; the "
                "goals and the tables read the mean of the seeds.")
            add("")
        add(f"{head['epochs']} epoch(s) on {head['train_images']} training images in {minutes(head['train_seconds'])} "
            f"min of training ({_limit(head)}; stopped by {head['stopped_by'].replace('_', ' ')}); test mIoU "
            f"**{pct(head['miou'])} %** (paper: {PAPER_FULL_MIOU} %), pixel accuracy {pct(head['pixel_accuracy'])} "
            f"%, colour classifier on the same training set {pct(head['colour']['miou'])} %.")
        add("")
        add("| class | IoU (%) | recall (%) | colour classifier IoU (%) | colour classifier recall (%) |")
        add("|---|---|---|---|---|")
        for i, c in enumerate(classes):
            add(f"| {c} | {pct(head['iou'][i])} | {pct(head['recall'][i])} | {pct(head['colour']['iou'][i])} | "
                f"{pct(head['colour']['recall'][i])} |")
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
        pred = run_pictures.get(head["name"], {}).get("predictions")
        if pred:
            add(f"![DABNet-Lite test predictions]({pred})")
            add("")
        add("| epoch | loss | lr | validation mIoU (%) | seconds |")
        add("|---|---|---|---|---|")
        for h in head["history"]:
            add(f"| {h['epoch']} | {h['loss']:.4f} | {h['lr']:.3g} | {pct(h.get('val_miou'))} | {h['seconds']:.0f} |")
        add("")

    add("## Table V: comparison with the state of the art")
    add("")
    fps_cols = " | ".join(f"FPS ({d})" for d in devices)
    add(f"| Method | mIoU (%) | paper mIoU (%) | Params (M) | paper | FLOPs (G) | paper | {fps_cols} | paper FPS "
        "(GTX 1080) | epochs | train (min) |")
    add("|" + "---|" * (10 + len(devices)))
    by_row = rows(plans)
    for row, ps in by_row.items():
        p = ps[0]
        if "table5" not in p.tables:
            continue
        paper = PAPER_TABLE_V.get(p.model)
        name = (paper[0] if paper else p.model) + (" (long budget: the headline run)" if row.endswith("-long") else "")
        pm = (f"{paper[1]:.1f}", f"{paper[2]:.2f}", f"{paper[3]:.2f}", f"{paper[4]:.1f}") if paper else ("-",) * 4
        done_here = [records[q.name] for q in ps if q.name in records]
        s = spread(ps, records)
        if not done_here or s is None:
            add(f"| {name} | not run yet | {pm[0]} | - | {pm[1]} | - | {pm[2]} | "
                + " | ".join("-" for _ in devices) + f" | {pm[3]} | - | - |")
            continue
        r = done_here[0]
        fps = " | ".join(fmt(r["fps"].get(d)) for d in devices)
        miou = s.text() + (f", {len(ps) - s.n} not run yet" if s.n < len(ps) else "")
        add(f"| {name} | {miou} | {pm[0]} | {r['params'] / 1e6:.2f} | {pm[1]} | {r['gmac']:.2f} | {pm[2]} "
            f"| {fps} | {pm[3]} | {_epochs(done_here)} | {minutes(fmean(r['train_seconds'] for r in done_here))} |")
    add("")
    add(_conventions(meta))
    add("")
    unequal = _unequal_budgets([p for p in plans if "table5" in p.tables and not p.row.endswith("-long")], records)
    if unequal:
        fair = ", ".join(f"[`{n}`](#{quote(a)})" for n, a in at_one_budget)
        add(f"**Not a comparison of networks: the rows had unequal budgets** ({unequal}). A row ranks its budget as "
            "much as its network; rerun the studies with this version of ctem for every row at one budget."
            + (f" Table V of the yard with every row at one budget: {fair} below." if fair else ""))
        add("")
    repeated = [ps for ps in by_row.values() if len(ps) > 1 and "table5" in ps[0].tables]
    if len(repeated) >= 2 and all(spread(ps, records) for ps in repeated[:2]):
        a, b = (spread(ps, records) for ps in repeated[:2])
        add(f"At the equal budget, {repeated[0][0].row} against {repeated[1][0].row}: {compare_text(a, b)}. "
            "Rows with several seeds give the mean and the lowest and highest run; a row of one run has no spread, "
            "and a difference to it within the other rows' spread is not a ranking.")
        add("")
    if "table5_bars" in pictures:
        add(f"![Table V at an equal budget]({pictures['table5_bars']})")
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
        add(f"| {m} | {n} | {b} | {pct(r['miou'])} | {pm} | {r['params'] / 1e6:.2f} | {paper4[1]:.2f} | "
            f"{r['gmac']:.2f} | {paper4[2]:.1f} | {fps} | {paper4[3]:.1f} | {r['epochs']} | {p.name} |")
    add("")
    unequal = _unequal_budgets([p for p in plans if "table4" in p.tables and not p.row.endswith("-long")], records)
    if unequal:
        add(f"**Not a comparison of module counts: the rows had unequal budgets** ({unequal}).")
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
        for ps in (ps for ps in rows(plans).values() if ps[0].ratio is not None):
            p = ps[0]
            done_here = [records[q.name] for q in ps if q.name in records]
            s = spread(ps, records)
            paper = PAPER_FIG11_TEXT.get(p.ratio, "-")
            if not done_here or s is None:
                add(f"| {p.ratio:g} | - | - | not run yet | {paper} | - | - | - |")
                continue
            r = done_here[0]
            colour = spread(ps, {q: {"miou": v["colour"]["miou"]} for q, v in records.items()})
            miou = s.text() + (f", {len(ps) - s.n} not run yet" if s.n < len(ps) else "")
            add(f"| {p.ratio:g} | {r['n_full']} | {r['n_partial']} | {miou} | {paper} | "
                f"{colour.text() if colour else '-'} | {_epochs(done_here)} | "
                f"{minutes(fmean(r['train_seconds'] for r in done_here))} |")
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
        add(f"| {p.name} | {pct(r['miou'])} | " + " | ".join(pct(v) for v in r["iou"]) + " | "
            + " | ".join(pct(v) for v in r["recall"]) + f" | {pct(r['colour']['miou'])} |")
    add("")

    add("## Runs and their budget")
    add("")
    add("| run | tables | training images | limit (min) | trained (min) | epochs | stopped by | resumed after epoch | "
        "outside the budget (min) | date | commit |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    earlier = []
    for p in plans:
        r = records.get(p.name)
        lim = minutes(p.time_limit_s) if p.time_limit_s is not None else "none"
        tables = ", ".join({"table5": "V", "table4": "IV", "fig11": "Fig. 11"}[t] for t in p.tables)
        if r is None:
            add(f"| {p.name} | {tables} | - | {lim} | not run yet | - | - | - | - | - | - |")
            continue
        if r["time_limit_s"] != p.time_limit_s or r["max_epochs"] != prm["max_epochs"]:
            earlier.append(p.name)
            lim = minutes(r["time_limit_s"]) if r["time_limit_s"] is not None else "none"
        extra = sum(r["seconds"].values())
        add(f"| {p.name} | {tables} | {r['train_images']} | {lim} | {minutes(r['train_seconds'])} | {r['epochs']} | "
            f"{r['stopped_by'].replace('_', ' ')} | {r['resumed_from_epoch'] or '-'} | {minutes(extra)} | "
            f"{r['date']} | `{(r['commit'] or 'unknown')[:12]}` |")
    add("")
    if earlier:
        add(f"**From an earlier plan** (another time limit or epoch cap; their limit is shown): {', '.join(earlier)}. "
            "Run the command again with --overwrite to redo them under this one.")
        add("")
    used = sum(r["train_seconds"] for r in records.values())
    extra = sum(sum(r["seconds"].values()) for r in records.values())
    add(f"Training used {minutes(used)} min in all; validation is inside each run's training time; evaluation on the "
        f"test split, profiling and the colour classifier took {minutes(extra)} min more. Parameters: "
        + ", ".join(f"{k} {json.dumps(v)}" for k, v in prm.items()) + ".")
    return "\n".join(L) + "\n"


def _table5_at_one_budget(loaded: StudiesResults) -> bool:
    """Whether a results folder of the yard (not of real terrain) holds finished Table V runs of more than one
    network, all at one budget."""
    if loaded.meta["params"].get("goals") == "marsscapes":
        return False
    t5 = [p for p in loaded.plans if "table5" in p.tables and not p.row.endswith("-long")]
    done = {p.model for p in t5 if p.name in loaded.records}
    return len(done) > 1 and not _unequal_budgets(t5, loaded.records)


def _unequal_budgets(plans: Sequence[RunPlan], records: dict[str, dict[str, Any]]) -> str:
    """Where the finished runs of one table had different time limits: each limit with its rows' epochs, e.g.
    ``9 rows: 6.3 min, 1-5 epochs; dabnet-lite: 60.0 min, 30 epochs`` (most rows first); else the empty
    string."""
    by_limit: dict[float | None, list[RunPlan]] = {}
    for p in plans:
        if p.name in records:
            by_limit.setdefault(records[p.name]["time_limit_s"], []).append(p)
    if len(by_limit) < 2:
        return ""
    parts = []
    for limit, ps in sorted(by_limit.items(), key=lambda kv: (-len(kv[1]), kv[0] or 0.0)):
        rows = sorted({p.row for p in ps})
        who = rows[0] if len(rows) == 1 else f"{len(rows)} rows"
        lim = "no time limit" if limit is None else f"{minutes(limit)} min"
        parts.append(f"{who}: {lim}, {_epochs([records[p.name] for p in ps])} epochs")
    return "; ".join(parts)


def _epochs(recs: Sequence[dict[str, Any]]) -> str:
    """Epochs of a row's runs: ``3``, or ``2-3`` where its seeds differ."""
    lo, hi = min(r["epochs"] for r in recs), max(r["epochs"] for r in recs)
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def _fit_shown(head: dict[str, Any]) -> bool:
    fit = saturating_fit(head["history"])
    return fit is not None and fit.determined


def _limit(r: dict[str, Any]) -> str:
    return f"limit {minutes(r['time_limit_s'])} min" if r["time_limit_s"] is not None else "no time limit"


def _budget_text(meta: dict[str, Any], plans: Sequence[RunPlan]) -> str:
    prm, ds = meta["params"], meta["dataset"]
    size = f"{ds['training_size'][0]}x{ds['training_size'][1]}"
    head = next((p for p in plans if p.headline), plans[0])
    if head.time_limit_s is None:
        budget = (f"Budget: no time limit: every run trains {prm['max_epochs']} epochs (the paper's training budget; "
                  "the paper gives no epoch count, 100 is ours)")
    else:
        total = sum(p.time_limit_s or 0.0 for p in plans) / 60
        other = [p.time_limit_s for p in plans if p is not head]
        budget = (f"Budget: {total:.4g} min of training wall time for the whole set: the headline run up to "
                  f"{minutes(head.time_limit_s)} min, each of the {len(other)} other runs up to "
                  f"{minutes(other[0])} min" if other else
                  f"Budget: {total:.4g} min of training wall time: the headline run up to {minutes(head.time_limit_s)} "
                  "min")
        budget += (f", at most {prm['max_epochs']} epochs per run. A run stops before an epoch that would end past its "
                   "limit at its mean pace so far (at least one epoch, so a run whose first epoch is longer than its "
                   "limit overshoots it: the runs table shows limit and use)")
    c = prm.get("class_weight_c", 1.1)  # a record made before c was a setting has the paper's
    weights = "" if c == 1.1 else f", class weights with c = {c:g}"
    if prm.get("init"):
        weights += f", every run started from the weights of {code(prm['init'])} (classes matched by name)"
    seeds = prm.get("seeds") or [prm["seed"]]  # a record made before seeds were planned has one
    seed_text = (f"seed {seeds[0]}" if len(seeds) == 1 else
                 f"seeds {', '.join(map(str, seeds))} for DABNet-Lite, {prm.get('peer') or 'no peer'} and every "
                 f"Fig. 11 share (seed {seeds[0]} for the other runs)")
    return (budget + f". Training at {size}, batch {prm['batch_size']} (Table IV: its grid's), {seed_text}, "
            f"augmentation {'on' if prm['augment'] else 'off'}{crop_words(prm.get('crop'))}{weights}"
            ", the paper's recipe otherwise (weighted cross-entropy, "
            "Adam lr 1e-3, weight decay 5e-4, lr x0.96 per epoch); validation mIoU after every epoch; test scores in "
            "the mmsegmentation convention at the labels' own resolution. Times on a shared machine are noisy, and a "
            "time budget makes the epoch counts (so the scores) depend on the machine's speed.")


def _conventions(meta: dict[str, Any]) -> str:
    prm = meta["params"]
    ph, pw = prm["profile_size"]
    return (f"FLOPs (G): ptflops multiply-adds at {ph}x{pw} (the paper's convention). FPS: batch 1 at {ph}x{pw}, "
            f"median of {prm['fps_repeats']} after {prm['fps_warmup']} warm-up, CPU with {prm['profile_threads']} "
            "thread(s) (the paper's FPS are on a GTX 1080). Paper figures: Tables IV and V of the reference paper.")
