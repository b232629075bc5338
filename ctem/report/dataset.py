"""The dataset page (ctem build-splits): the split table, class proportions per split, a grid of samples per
split with their labels, the frame selection per trial and the validate verdict. Numbers come from
``stats.json`` and ``splits.json``; the verdict from :func:`ctem.splits.validate_dataset`."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.report import images
from ctem.report.common import Section, try_read_json
from ctem.report.html import bars_svg, cell, details, esc, page, pre_json, problems_section, raw, swatch, table
from ctem.report.safe import Namer, copy_input, href, input_file, inside
from ctem.splits import validate_dataset

SPLITS = ("train", "val", "test")


def _verdict(path: Path) -> tuple[bool | None, list[str]]:
    try:
        problems = validate_dataset(path)
    except CtemError as e:
        return False, [str(e)]
    except Exception as e:  # the verdict is one part of the page: show why it is missing
        return None, [f"validate could not run: {type(e).__name__}: {e}"]
    return not problems, [str(p) for p in problems]


def _samples(section: Section, sdir: Path, samples: list[dict[str, Any]], classes: ClassMap, params: Any,
             split: str) -> str:
    """A grid of samples of ``split``: image and label re-encoded (read only from inside the dataset), written
    under safe names (:class:`ctem.report.safe.Namer`)."""
    chosen = [s for s in samples if s["split"] == split]
    if not chosen or params.samples_per_split == 0:
        return '<p class="note">no samples</p>' if not chosen else ""
    idx = np.unique(np.round(np.linspace(0, len(chosen) - 1, min(params.samples_per_split, len(chosen)))).astype(int))
    colors, ignore = classes.colors(), classes.ignore_index
    cells = []
    namer = Namer()
    for i in idx:
        s = chosen[int(i)]
        root = section.source
        outside = [p for p in (root / s["image"], root / s["annotation"]) if not inside(p, root)]
        if outside:
            section.problems.append(f"{outside[0]}: sample {s['stem']!r} leads outside the dataset {root}: not shown")
            continue
        try:
            rgb = read_rgb(root / s["image"])
            label = read_label(root / s["annotation"])
        except CtemError as e:
            section.problems.append(str(e))
            continue
        if label.shape != rgb.shape[:2]:
            section.problems.append(f"{root / s['annotation']}: label size differs from its image: not shown")
            continue
        size = images.scaled_size(rgb.shape[:2], params.sample_width)
        stem, name = s["stem"], namer(str(s["stem"]))
        images.write(sdir / "samples" / split / f"{name}.jpg", images.jpeg_bytes(rgb, size, params.jpeg_quality))
        images.write(sdir / "samples" / split / f"{name}.png", images.label_png(label, colors, ignore, size))
        labelled = float((label != ignore).mean())
        w, h = size
        jpg, png = href("samples", split, f"{name}.jpg"), href("samples", split, f"{name}.png")
        cells.append(
            f'<figure class="sample"><div class="pair">'
            f'<img src="{esc(jpg)}" width="{w}" height="{h}" loading="lazy" alt="{esc(stem)}">'
            f'<img class="lbl" src="{esc(png)}" width="{w}" height="{h}" loading="lazy" '
            f'alt="label of {esc(stem)}"></div>'
            f"<figcaption>{esc(stem)} · {esc(s['kind'])} · {labelled * 100:.0f}% labelled</figcaption></figure>")
    return f'<div class="grid">{"".join(cells)}</div>'


def build_dataset(section: Section, out: Path, params: Any, nav: list[tuple[str, str]]) -> None:
    src = section.source
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    problems = section.problems
    stats = try_read_json(src / "stats.json", "stats", problems, root=src)
    splits = try_read_json(src / "splits.json", "splits", problems, root=src)
    classes = None
    if os.path.lexists(src / "classes.json") and input_file(src / "classes.json", src, problems,
                                                             what="class map", done="read"):
        try:
            classes = ClassMap.load(src / "classes.json")
        except CtemError as e:
            problems.append(str(e))
    samples = splits["samples"] if splits else []
    names = stats["classes"] if stats else (classes.names if classes else [])
    body = []
    ok, verdict = _verdict(src)
    if ok:
        body.append('<p class="verdict ok" id="verdict">validate: the dataset is valid</p>')
    else:
        head = "validate: could not run" if ok is None else f"validate: {len(verdict)} problem(s)"
        body.append(f'<div class="verdict bad" id="verdict"><p>{esc(head)}</p><ul>'
                    + "".join(f"<li>{esc(v)}</li>" for v in verdict[:50]) + "</ul></div>")
    if stats:
        kinds = {sp: Counter(s["kind"] for s in samples if s["split"] == sp) for sp in SPLITS}
        trials = {sp: sorted({s["trial"] for s in samples if s["split"] == sp}) for sp in SPLITS}
        rows = []
        for sp in SPLITS:
            st = stats["splits"][sp]
            tr = st.get("trials", trials[sp])
            rows.append([sp, cell(len(tr), field=f"{sp}.trials"), cell(st["images"], field=f"{sp}.images"),
                         cell(kinds[sp].get("full", 0), field=f"{sp}.full"),
                         cell(kinds[sp].get("partial", 0), field=f"{sp}.partial"),
                         cell(st["labelled_pixels"], field=f"{sp}.labelled_pixels"), ", ".join(tr)])
        body.append("<section><h2>Splits</h2>" + table(
            ["split", "trials", "images", "full", "partial", "labelled pixels", "trial ids"], rows, id="splits")
            + "</section>")
        colors = [c.color for c in classes.classes] if classes and len(classes.classes) == len(names) else None
        prow = []
        for k, name in enumerate(names):
            label = raw(f"{swatch(colors[k])}{esc(name)}") if colors else name
            prow.append([label] + [cell(stats["splits"][sp]["class_proportions"][k], field=f"{sp}.p.{k}", digits=2,
                                        scale=100, unit=" %") for sp in SPLITS])
        chart = bars_svg(names, {sp: stats["splits"][sp]["class_proportions"] for sp in SPLITS}, colors)
        pic = ""
        if os.path.lexists(src / "class_proportions.png") and copy_input(
                src / "class_proportions.png", src, sdir / "class_proportions.png", problems):
            pic = details("class_proportions.png (the chart ctem build-splits drew)",
                          '<figure><img src="class_proportions.png" alt="class proportions" loading="lazy">'
                          "</figure>")
        body.append("<section><h2>Class proportions p<sub>k</sub> of the labelled pixels</h2>"
                    f'<div class="cols">{table(["class"] + list(SPLITS), prow, id="proportions")}'
                    f'<div class="chart">{chart}</div></div>'
                    '<p class="note">The training split\'s proportions weight the loss of the benchmark.</p>'
                    f"{pic}</section>")
    if classes is not None and samples:
        grid = "".join(f"<h3>{sp}</h3>" + _samples(section, sdir, samples, classes, params, sp) for sp in SPLITS)
        body.append(f'<section id="samples"><h2>Samples</h2><p class="note">Image and label (255 transparent) of up '
                    f"to {params.samples_per_split} samples per split, evenly spaced.</p>{grid}</section>")
    if splits and splits.get("trials"):
        head = ["trial", "kind", "split", "frames", "candidates", "kept", "dropped still", "dropped similar",
                "dropped cross-trial"]
        rows = [[t["trial"], t["kind"], t["split"] or "–", cell(t["frames"]), cell(t["candidates"]),
                 cell(t["kept"], field=f"{t['trial']}.kept"), cell(t["dropped_still"]), cell(t["dropped_similar"]),
                 cell(t["dropped_cross_trial"])] for t in splits["trials"]]
        body.append(f"<section><h2>Frame selection per trial</h2>{table(head, rows, id='selection')}</section>")
    if splits:
        body.append("<section><h2>Build parameters</h2>"
                    + details("splits.json parameters", pre_json(splits["parameters"])) + "</section>")
    if problems:
        body.append(problems_section(problems))
    sub = f"{esc(section.shown)} · {len(samples)} samples"
    (sdir / "index.html").write_text(page(section.title, "\n".join(body), root="../", nav=nav,
                                          current=f"{section.slug}/index.html", subtitle=sub), encoding="utf-8")
    section.pages.insert(0, f"{section.slug}/index.html")
    section.summary = [("samples", esc(len(samples))),
                       ("validate", "valid" if ok else ("not run" if ok is None else f"{len(verdict)} problem(s)"))]
    if stats:
        section.summary += [(f"{sp} images", esc(stats["splits"][sp]["images"])) for sp in SPLITS]


__all__ = ["build_dataset"]
