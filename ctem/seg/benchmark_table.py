"""The tables of a benchmark as data, from the content of ``benchmark.json`` (``BenchmarkReport.to_json()``): the
columns of each study (Table V, Table IV, Fig. 11's table) as text cells, the legend that states the budget and
the conventions, and ``table.md``, the one file of the stage that is Markdown.

The same :func:`columns` and :func:`legend` serve ``table.md`` (:func:`markdown_table`) and the command line's
rich tables, so the two never disagree. This module imports nothing of the benchmark's (no cycle).
"""

from __future__ import annotations

from typing import Any

import numpy as np

TITLES = {"none": "Comparison of segmentation models (cf. Table V)",
          "blocks": "DABNet with different DAB module counts (cf. Table IV)",
          "partial-ratio": "Full vs partial annotation (cf. Fig. 11)"}
#: the columns that name a run (left-aligned)
NAME_COLUMNS = ("Method", "Model")


def fmt(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    """``v * scale`` with ``digits`` decimals; ``-`` for None or NaN."""
    return "-" if v is None or not np.isfinite(v) else f"{v * scale:.{digits}f}"


def columns(report: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the study's table (strings): the identifying columns, mIoU, Params (M), FLOPs (G),
    torch GFLOPs, FPS per device, then IoU per class."""
    study = report["study"]
    devices = report["profile"]["devices"]
    head: list[str]
    if study == "blocks":
        head = ["M", "N", "Batch-size"]
    elif study == "partial-ratio":
        head = ["Model", "Full (%)", "Full imgs", "Partial imgs"]
    else:
        head = ["Method"]
    head += ["mIoU (%)", "Params (M)", "FLOPs (G)", "torch GFLOPs"]
    head += [f"FPS ({d})" for d in devices]
    head += [f"IoU {c}" for c in report["classes"]]
    body = []
    for r in report["runs"]:
        if study == "blocks":
            cells = [str(r["modules"][0]), str(r["modules"][1]), str(r["batch_size"])]
        elif study == "partial-ratio":
            cells = [r["model"], f"{r['full_ratio']:g}", str(r["n_full"]), str(r["n_partial"])]
        else:
            cells = [r["name"]]
        cells += [fmt(r["miou"], 100), f"{r['params'] / 1e6:.2f}", f"{r['gmac']:.2f}", f"{r['torch_gflops']:.2f}"]
        cells += [fmt(r["fps"].get(d)) for d in devices]
        cells += [fmt(v, 100) for v in r["iou"]]
        body.append(cells)
    return head, body


def crop_words(crop: list[int] | None) -> str:
    """`` with HxW random crops`` for a training crop, else nothing."""
    return f" with {crop[0]}x{crop[1]} random crops" if crop else ""


def legend(report: dict[str, Any]) -> list[str]:
    """Lines under the table: the budget (and its note), the conventions of FLOPs and FPS."""
    b, p = report["budget"], report["profile"]
    ph, pw = p["size"]
    lines = [
        f"Dataset {report['dataset']}; trained {b['epochs']} epoch(s) at {b['size'][0]}x{b['size'][1]} on "
        f"{b['device']}, batch {b['batch_size']}, seed {b['seed']}, augmentation {'on' if b['augment'] else 'off'}"
        f"{crop_words(b.get('crop'))}; "
        "evaluated on the test split (mIoU and IoU in the mmsegmentation convention).",
        f"FLOPs (G): ptflops multiply-adds at {ph}x{pw} (the paper's convention); torch GFLOPs: FlopCounterMode "
        f"(2 per multiply-add). FPS: batch 1 at {ph}x{pw}, median of {p['repeats']} after {p['warmup']} warm-up, "
        f"fresh process per model, CPU with {p['cpu_threads']} threads; timings on a shared machine are noisy.",
    ]
    if b["note"]:
        lines.insert(0, f"**{b['note']}**")
    return lines


def markdown_table(report: dict[str, Any]) -> str:
    """The study's table as Markdown (``table.md``), with its budget and conventions."""
    head, body = columns(report)
    lines = [f"# {TITLES[report['study']]}", ""] + [ln + "\n" for ln in legend(report)]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---" for _ in head) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


__all__ = ["NAME_COLUMNS", "TITLES", "columns", "fmt", "legend", "markdown_table"]
