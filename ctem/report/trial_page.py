"""A trial page: the timeline, the strip of thumbnails, the frame viewer with its layer toggles, the
propagation and partial-label reports with their numbers as the JSON files hold them, the review queue and
what is missing. Every string from data is escaped (:func:`ctem.report.html.esc`), every URL made by
:func:`ctem.report.safe.href`; the viewer's data goes to ``report.js`` as JSON."""

from __future__ import annotations

from typing import Any

import numpy as np

from ctem.io.classes import ClassMap
from ctem.io.layout import frame_name
from ctem.report.calibration import calibration_section
from ctem.report.common import Section
from ctem.report.html import cell, esc, fmt, page, raw, swatch, table
from ctem.report.safe import href
from ctem.report.timeline import SERIES, TL_LEFT, TL_RIGHT, TL_W, series_of, timeline_svg
from ctem.report.trials import DEFAULT_ON, LAYERS, TrialInfo, missing_lines


def _prop_tables(prop: dict[str, Any]) -> str:
    s = prop["summary"]
    rows = [
        ("frames", s["frames"], "frames"), ("key frames", s["key_frames"], "key_frames"),
        ("targets (not key frames)", s["targets"], "targets"),
        ("targets without a key in the window", s["targets_without_keys"], "targets_without_keys"),
        ("mean coverage", s["mean_coverage"], "mean_coverage"), ("min coverage", s["min_coverage"], "min_coverage"),
        ("mean contested share", s["mean_contested"], "mean_contested"),
        ("mean confidence", s["mean_confidence"], "mean_confidence"),
    ]
    named = {key for _label, _v, key in rows}
    rows += [(key.replace("_", " "), v, key) for key, v in s.items() if key not in named]  # newer fields
    summary = table(["propagation.json summary", "value"],
                    [[label, cell(v, field=f"propagation.summary.{key}", digits=4)] for label, v, key in rows],
                    id="propagation-summary")
    params = table(["parameter", "value"],
                   [[k, cell(v, field=f"propagation.parameters.{k}", digits=4)] for k, v in prop["parameters"].items()],
                   id="propagation-parameters")
    keys = ", ".join(str(k) for k in prop["key_frames"])
    return (f'<div class="cols">{summary}{params}</div>'
            f'<p class="note">Key frames ({len(prop["key_frames"])}): {esc(keys)}</p>')


def _partial_tables(part: dict[str, Any], classes: ClassMap) -> str:
    s = part["summary"]
    rows = [
        ("frames", s["frames"], "frames"), ("shapes", s["shapes"], "shapes"),
        ("mean coverage", s["coverage"]["mean"], "coverage.mean"),
        ("min coverage", s["coverage"]["min"], "coverage.min"),
        ("max coverage", s["coverage"]["max"], "coverage.max"),
        ("frames below the coverage range", s["frames_below_coverage"], "frames_below_coverage"),
        ("frames without definitive area", s["frames_without_definitive_area"], "frames_without_definitive_area"),
    ]
    summary = table([f"partial.json summary (source: {part['source']})", "value"],
                    [[label, cell(v, field=f"partial.summary.{key}", digits=4)] for label, v, key in rows],
                    id="partial-summary")
    names = {c.id: c for c in classes.classes}
    total = sum(s["class_pixels"].values()) or 1
    crow = []
    for cid in sorted(s["class_pixels"], key=int):
        c = names.get(int(cid))
        label = raw(f"{swatch(c.color)}{esc(c.name)}") if c else raw(esc(f"class {cid}"))
        crow.append([label, cell(s["class_pixels"][cid], field=f"partial.summary.class_pixels.{cid}"),
                     cell(s["class_pixels"][cid] / total, digits=1, scale=100, unit=" %"),
                     cell(s["class_frames"].get(cid, 0), field=f"partial.summary.class_frames.{cid}")])
    by_class = table(["class", "labelled pixels", "share", "frames"], crow, id="partial-classes")
    srow = []
    for kind, st in part["shape_stats"].items():
        srow.append([kind, cell(st["count"], field=f"partial.shape_stats.{kind}.count"),
                     cell(st["area"]["median"], digits=0), cell(st["solidity"]["median"], digits=3),
                     cell(st["eccentricity"]["median"], digits=3)])
    shapes = table(["shape kind", "count", "median area (px)", "median solidity", "median eccentricity"], srow,
                   id="partial-shapes")
    p = part["params"]
    lo, hi = p["coverage"]
    note = (f"Coverage drawn from [{lo:g}, {hi:g}] per frame, margin {p['margin']} px, shapes "
            f"{', '.join(p['shapes'])}, seed {p['seed']}.")
    return f'<div class="cols">{summary}{by_class}</div>{shapes}<p class="note">{esc(note)}</p>'


def _toggles(classes: ClassMap) -> str:
    boxes = []
    for name, label, _ext in LAYERS:
        checked = " checked" if name in DEFAULT_ON else ""
        boxes.append(f'<label class="toggle" data-for="{name}"><input type="checkbox" data-layer="{name}"'
                     f"{checked}> {esc(label)}</label>")
    legend = "".join(f'<span class="key">{swatch(c.color)}{esc(c.name)}</span>' for c in classes.classes)
    return (f'<div class="toggles" id="toggles">{"".join(boxes)}</div>'
            f'<div class="legend classes">{legend}<span class="key"><span class="swatch err"></span>'
            "label differs from ground truth</span></div>")


def trial_page(info: TrialInfo, pictures: dict[int, dict[str, Any]], classes: ClassMap, section: Section,
               nav: list[tuple[str, str]], figures: list[tuple[str, str]]) -> str:
    """The trial's page (HTML); ``figures``: (URL relative to the page, name shown) of the figures copied."""
    tid, name = info.id, info.name
    n = len(info.frames)
    series, doubt_scale = series_of(info, pictures)
    keys = list(info.propagation["key_frames"]) if info.propagation else sorted(info.have.get("annotations", ()))
    missing_labels = info.missing.get(info.label_source, []) if info.label_source else list(info.frames)
    svg = timeline_svg(info.frames, series, keys, info.shown, missing_labels, doubt_scale)
    legend = []
    for key, label, _colour in SERIES:
        if key in series:
            if key == "doubt" and doubt_scale != 1.0:
                label = f"{label} ÷ {doubt_scale:g}"
            legend.append(f'<span class="key"><span class="line s-{key}"></span>{esc(label)}</span>')
    legend.append('<span class="key"><span class="tri"></span>key frame</span>')
    if missing_labels:
        legend.append('<span class="key"><span class="tick nolabel"></span>no label</span>')
    if len(info.shown) < n:
        legend.append('<span class="key"><span class="tick shown"></span>frame with pictures</span>')
    if "coverage" not in series:
        legend.append('<span class="key warn">no propagation.json: no coverage, confidence or contested share</span>')

    layers: dict[str, dict[str, Any]] = {}
    for layer, _label, ext in LAYERS:
        have = [f for f in info.shown if layer in pictures[f]["layers"]]
        layers[layer] = {"dir": href(name, layer), "ext": ext, "frames": have}
    keyset = set(keys)
    label_missing = set(missing_labels)
    thumbs = []
    for f in info.shown:
        w, h = pictures[f]["thumb"]
        cls = "thumb" + (" key" if f in keyset else "") + (" nolabel" if f in label_missing else "")
        thumbs.append(f'<a class="{cls}" href="#f={f}" data-frame="{f}"><img loading="lazy" decoding="async" '
                      f'src="{esc(href(name, "thumb", frame_name(f) + ".jpg"))}" width="{w}" height="{h}" '
                      f'alt="frame {f}"><span>{f}</span></a>')
    first = pictures[info.shown[0]]["size"] if info.shown else (160, 90)
    stage = "".join(f'<img class="layer" data-layer="{layer}" alt="{esc(label)}">' for layer, label, _ext in LAYERS)
    depth_range = next((r["depth_range"] for r in pictures.values() if r.get("depth_range")), None)
    depth_note = (f"depth colours: {depth_range[0]:.2f} m (dark) to {depth_range[1]:.2f} m (yellow), holes black; "
                  if depth_range else "")
    viewer = (
        f'<div class="viewer-head"><button id="prev" type="button" title="previous frame (←)">◀</button>'
        f'<span id="frame-title" class="frame-title">frame</span>'
        f'<button id="next" type="button" title="next frame (→)">▶</button>'
        f'<span id="frame-info" class="frame-info"></span></div>'
        f"{_toggles(classes)}"
        f'<div class="stage" id="stage" data-width="{int(first[0])}" data-height="{int(first[1])}" '
        f'data-max-width="{max(int(first[0]) * 2, 720)}">{stage}</div>'
        f'<p class="note">{esc(depth_note)}confidence: viridis, 0 dark to 1 yellow; ← and → step through the '
        "frames shown; click the timeline or a thumbnail to open a frame.</p>")
    parts = []
    problems = missing_lines(info) + info.problems
    calibration = calibration_section(info.trial.dir, problems)  # ctem calibrate's report, if any
    if problems:
        parts.append('<section id="missing"><h2>Missing</h2><ul class="problems">'
                     + "".join(f"<li>{esc(p)}</li>" for p in problems) + "</ul></section>")
    parts += [
        '<section><h2>Timeline</h2>'
        f'<div class="tl-wrap">{svg}</div><div class="legend">{"".join(legend)}</div>'
        '<p id="tl-readout" class="readout">point at the timeline to read a frame\'s numbers</p></section>',
        f'<section><h2>Frames <span class="count">{len(info.shown)} of {n} shown</span></h2>'
        f'<div class="strip" id="strip">{"".join(thumbs)}</div></section>',
        f'<section id="viewer"><h2>Frame</h2>{viewer}</section>',
    ]
    if info.propagation is not None:
        parts.append(f'<section id="propagation"><h2>Label propagation</h2>{_prop_tables(info.propagation)}</section>')
    if calibration:
        parts.append(calibration)
    if info.partial is not None:
        gallery = _partial_gallery(info, pictures)
        parts.append(f'<section id="partial"><h2>Partial labels</h2>{_partial_tables(info.partial, classes)}'
                     f"{gallery}</section>")
    if info.review is not None:
        top = sorted(info.review.items(), key=lambda kv: -kv[1])[:10]
        rows = [[raw(f'<a href="#f={f}" data-frame="{f}">{frame_name(f)}</a>'), cell(d, digits=4)] for f, d in top]
        parts.append('<section id="review"><h2>Review queue (review.json)</h2>'
                     + table(["frame", "doubt"], rows, id="review-top") + "</section>")
    if figures:
        parts.append("<section><h2>Figures</h2>" + "".join(
            f'<figure><img src="{esc(url)}" alt="{esc(shown)}" loading="lazy"><figcaption>'
            f"{esc(shown)}</figcaption></figure>" for url, shown in figures) + "</section>")
    data = {
        "kind": "trial", "trial": tid, "frames": info.frames, "keys": keys, "shown": info.shown,
        "series": {k: v for k, v in series.items()}, "doubt_scale": doubt_scale,
        "layers": layers, "default": list(DEFAULT_ON),
        "thumbs": {"dir": href(name, "thumb"), "ext": "jpg"},
        "missing": {k: v for k, v in info.missing.items()},
        "label_source": info.label_source,
        "timeline": {"width": TL_W, "left": TL_LEFT, "right": TL_RIGHT},
    }
    sub = (f"collection {esc(section.shown)} · {n} frames ({len(info.shown)} shown) · {len(keys)} key frames"
           f" · labels from {esc(info.label_source or 'nowhere')}/"
           + (" · image-only trial" if info.image_only else ""))
    return page(tid, "\n".join(parts), root="../", nav=nav, current=f"{section.slug}/index.html", data=data,
                subtitle=sub)


def _partial_gallery(info: TrialInfo, pictures: dict[int, dict[str, Any]]) -> str:
    withp = [f for f in info.shown if "partial" in pictures[f]["layers"]]
    if not withp:
        return ""
    picks = sorted({withp[i] for i in np.linspace(0, len(withp) - 1, min(3, len(withp))).round().astype(int)})
    cells = []
    for f in picks:
        stem = frame_name(f)
        w, h = pictures[f]["size"]
        frames = info.partial["frames"] if info.partial else []
        cov = next((fr["coverage"] for fr in frames if fr["frame"] == f), None)
        base, over = href(info.name, "color", f"{stem}.jpg"), href(info.name, "partial", f"{stem}.png")
        cells.append(f'<figure class="stack-fig"><div class="stack">'
                     f'<img class="base" src="{esc(base)}" width="{int(w)}" height="{int(h)}" loading="lazy" '
                     f'alt="frame {f}"><img class="over" src="{esc(over)}" width="{int(w)}" height="{int(h)}" '
                     f'loading="lazy" alt="partial label {f}"></div>'
                     f"<figcaption>frame {stem}: partial coverage {fmt(cov, 3)}</figcaption></figure>")
    return f'<div class="gallery">{"".join(cells)}</div>'


__all__ = ["trial_page"]
