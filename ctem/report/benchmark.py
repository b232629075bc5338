"""The benchmark page (ctem benchmark-models): the study's table (Table V, Table IV or the partial-ratio
curve), per-class IoU and recall, a confusion matrix per run, the budget line (a toy budget's note stays in
view) and the pictures the benchmark drew. Every number is read from ``benchmark.json``."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ctem.report.common import Section, try_read_json
from ctem.report.html import cell, details, esc, fmt, page, problems_section, raw, table
from ctem.report.safe import MAX_TEXT_BYTES, PICTURE_SUFFIXES, Namer, copy_input, href, read_input

TITLES = {"none": "Comparison of segmentation models (cf. Table V)",
          "blocks": "DABNet with different DAB module counts (cf. Table IV)",
          "partial-ratio": "Full vs partial annotation (cf. Fig. 11)"}


def _main_table(b: dict[str, Any]) -> str:
    study, devices = b["study"], b["profile"]["devices"]
    if study == "blocks":
        head = ["M", "N", "batch size"]
    elif study == "partial-ratio":
        head = ["model", "full (%)", "full images", "partial images"]
    else:
        head = ["method"]
    head += ["mIoU (%)", "pixel acc. (%)", "mean acc. (%)", "params (M)", "FLOPs (G)", "torch GFLOPs"]
    head += [f"FPS ({d})" for d in devices] + [f"latency ms ({d})" for d in devices] + ["train s", "final loss"]
    rows = []
    for r in b["runs"]:
        n = r["name"]
        if study == "blocks":
            key = [cell(r["modules"][0]), cell(r["modules"][1]), cell(r["batch_size"])]
        elif study == "partial-ratio":
            key = [r["model"], cell(r["full_ratio"], digits=0), cell(r["n_full"]), cell(r["n_partial"])]
        else:
            key = [n]
        rows.append(key + [
            cell(r["miou"], field=f"{n}.miou", digits=2, scale=100),
            cell(r["pixel_accuracy"], field=f"{n}.pixel_accuracy", digits=2, scale=100),
            cell(r["mean_accuracy"], field=f"{n}.mean_accuracy", digits=2, scale=100),
            cell(r["params"] / 1e6, field=f"{n}.params_m", digits=2),
            cell(r["gmac"], field=f"{n}.gmac", digits=2), cell(r["torch_gflops"], digits=2),
        ] + [cell(r["fps"].get(d), field=f"{n}.fps.{d}", digits=1) for d in devices]
          + [cell(r["latency_ms"].get(d), digits=1) for d in devices]
          + [cell(r["train_seconds"], digits=1), cell(r["final_loss"], digits=4)])
    return table(head, rows, id="runs")


def _per_class(b: dict[str, Any], what: str) -> str:
    head = ["run"] + list(b["classes"])
    rows = [[r["name"]] + [cell(v, field=f"{r['name']}.{what}.{k}", digits=1, scale=100)
                           for k, v in enumerate(r[what])] for r in b["runs"]]
    return table(head, rows, id=f"per-class-{what}")


def _curve(b: dict[str, Any]) -> str:
    """The partial-ratio curve as a table: full share against mIoU, one column per model."""
    models = sorted({r["model"] for r in b["runs"]})
    ratios = sorted({r["full_ratio"] for r in b["runs"] if r["full_ratio"] is not None})
    by = {(r["model"], r["full_ratio"]): r for r in b["runs"]}
    rows = []
    for q in ratios:
        rows.append([cell(q, digits=0, unit=" %")] + [cell(by[(m, q)]["miou"] if (m, q) in by else None,
                                                            field=f"curve.{m}.{q:g}", digits=2, scale=100)
                                                       for m in models])
    return table(["full labels"] + [f"{m} mIoU (%)" for m in models], rows, id="curve")


def _confusion(r: dict[str, Any], classes: list[str]) -> str:
    cm = r["confusion"]
    head = ["true \\ predicted"] + classes + ["recall (%)"]
    rows = []
    for i, row in enumerate(cm):
        total = sum(row)
        cells = []
        for j, v in enumerate(row):
            share = v / total if total else 0.0
            shade = f"cm-{round(min(1.0, max(0.0, share)) * 20)}" + (" cm-dark" if share > 0.55 else "")
            true = classes[i] if i < len(classes) else i
            cells.append(f'<td class="num {shade}" data-field="{esc(r["name"])}.confusion.{i}.{j}" '
                         f'data-value="{esc(json.dumps(v))}" title="{share * 100:.1f}% of true {esc(true)}">'
                         f"{fmt(v)}</td>")
        rows.append([f"<th>{esc(classes[i] if i < len(classes) else i)}</th>"] + cells
                    + [cell(r["recall"][i] if i < len(r["recall"]) else None, digits=1, scale=100)])
    return table(head, rows, cls="confusion")


def _pictures(src: Path, sdir: Path, names: list[Any], namer: Namer, problems: list[str]) -> list[str]:
    """Copy the pictures ``benchmark.json`` lists (PNG or JPEG files inside the benchmark folder only) under
    safe names; the figures' HTML."""
    figs = []
    for name in names:
        p = src / str(name)
        suffix = p.suffix.lower()
        if suffix not in PICTURE_SUFFIXES:
            problems.append(f"{p}: listed in benchmark.json files.pictures but not a PNG or JPEG file: not copied")
            continue
        if not os.path.lexists(p):
            problems.append(f"{p}: listed in benchmark.json files.pictures but absent")
            continue
        dst = namer(p.stem, suffix)
        if copy_input(p, src, sdir / dst, problems):
            figs.append(f'<figure><img src="{esc(href(dst))}" alt="{esc(name)}" loading="lazy">'
                        f"<figcaption>{esc(name)}</figcaption></figure>")
    return figs


def _table_file(src: Path, sdir: Path, name: Any, namer: Namer, problems: list[str]) -> str | None:
    """The text of the benchmark's table file (inside the benchmark folder, at most MAX_TEXT_BYTES), copied as
    ``.md`` (or ``.txt``: never as a file a browser would run); None when absent or refused."""
    p = src / str(name)
    if not os.path.lexists(p):
        return None
    data = read_input(p, src, problems, what="table", limit=MAX_TEXT_BYTES)
    if data is None:
        return None
    dst = sdir / namer(p.stem, ".md" if p.suffix.lower() == ".md" else ".txt")
    dst.write_bytes(data)
    return data.decode("utf-8", errors="replace")


def build_benchmark(section: Section, out: Path, params: Any, nav: list[tuple[str, str]]) -> None:
    src = section.source
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    b = try_read_json(src / "benchmark.json", "benchmark", section.problems, root=src)
    body = []
    if b is None:
        body.append('<ul class="problems">' + "".join(f"<li>{esc(p)}</li>" for p in section.problems) + "</ul>")
        title = "Benchmark (unreadable)"
    else:
        title = TITLES[b["study"]]
        bud, prof = b["budget"], b["profile"]
        if bud["note"]:
            body.append(f'<p class="budget-note" id="budget-note">{esc(bud["note"])}</p>')
        ph, pw = prof["size"]
        body.append(
            f'<p class="budget" id="budget">Budget: {bud["epochs"]} epoch(s) at {bud["size"][0]}x{bud["size"][1]} on '
            f'{esc(bud["device"])}, batch {bud["batch_size"]}, seed {bud["seed"]}, augmentation '
            f'{"on" if bud["augment"] else "off"}; evaluated on the test split of {esc(b["dataset"])} '
            f"(mIoU and IoU in the mmsegmentation convention). Speed: batch 1 at {ph}x{pw}, median of "
            f'{prof["repeats"]} after {prof["warmup"]} warm-up, CPU with {prof["cpu_threads"]} thread(s).</p>')
        body.append(f"<section><h2>{esc(title)}</h2>{_main_table(b)}</section>")
        if b["study"] == "partial-ratio":
            body.append(f"<section><h2>Partial-ratio curve</h2>{_curve(b)}</section>")
        body.append(f"<section><h2>IoU per class (%)</h2>{_per_class(b, 'iou')}"
                    f"<h3>Recall per class (%)</h3>{_per_class(b, 'recall')}</section>")
        cms = "".join(f"<h3>{esc(r['name'])}</h3>{_confusion(r, b['classes'])}" for r in b["runs"])
        body.append(f'<section id="confusion"><h2>Confusion matrices (rows: true class; shade: share of the row)'
                    f"</h2>{cms}</section>")
        namer = Namer(reserved=("index", "index.html"))
        figs = _pictures(src, sdir, b["files"]["pictures"], namer, section.problems)
        if figs:
            body.append(f'<section><h2>Pictures</h2>{"".join(figs)}</section>')
        table_text = _table_file(src, sdir, b["files"]["table"], namer, section.problems)
        if table_text is not None:
            body.append("<section><h2>Table</h2>" + details(
                f"{b['files']['table']} (as ctem benchmark-models wrote it)", f"<pre>{esc(table_text)}</pre>")
                + "</section>")
        if section.problems:
            body.append(problems_section(section.problems))
        best = max(b["runs"], key=lambda r: -1 if r["miou"] is None else r["miou"])
        section.summary = [("study", esc(b["study"])), ("runs", esc(len(b["runs"]))),
                           ("best mIoU", raw(f"{esc(best['name'])} {(best['miou'] or 0) * 100:.2f} %"))]
        if bud["note"]:
            section.summary.append(("budget", esc(bud["note"])))
    sub = esc(section.shown)
    (sdir / "index.html").write_text(page(title, "\n".join(body), root="../", nav=nav,
                                          current=f"{section.slug}/index.html", subtitle=sub), encoding="utf-8")
    section.pages.insert(0, f"{section.slug}/index.html")


__all__ = ["build_benchmark"]
