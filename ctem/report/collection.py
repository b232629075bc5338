"""The collection pages: an overview of the trials and a page per trial.

A trial page has a timeline of every frame (coverage, mean confidence and contested share from
``propagation.json``, the doubt score of ``review.json`` when there is one, accuracy against the ground truth on
the frames shown, key frames marked) drawn as inline SVG, a strip of thumbnails of the frames shown (every frame,
or ``max_frames`` of them evenly spaced) and a viewer that opens a frame large with toggles for its layers:
colour, depth, confidence, labels, partial labels and (synthetic data) the error against the ground truth. The
propagation and partial-label reports follow, with their numbers as the JSON files hold them; then what is
missing (which frames lack a label, a confidence map, a partial label).

Pictures: ``<trial>/<layer>/<frame>.jpg|png`` beside the page; the viewer loads them when a frame is opened.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, read_rgb
from ctem.io.layout import IMAGE_FOLDER, LABEL_SOURCES, Collection, Trial, frame_name
from ctem.io.recording import Recording
from ctem.report import images
from ctem.report.common import Section, copy_file, try_read_json
from ctem.report.html import cell, esc, fmt, frame_ranges, page, raw, swatch, table

# layers of the viewer, bottom to top: (name, label, extension)
LAYERS = (
    ("color", "colour", "jpg"),
    ("depth", "depth", "jpg"),
    ("confidence", "confidence", "jpg"),
    ("label", "labels", "png"),
    ("partial", "partial labels", "png"),
    ("error", "error vs ground truth", "png"),
)
DEFAULT_ON = ("color", "label")
SERIES = (  # (key, legend, colour)
    ("coverage", "coverage", "#2b6cb0"),
    ("confidence", "mean confidence", "#2f855a"),
    ("contested", "contested share", "#dd6b20"),
    ("doubt", "doubt (review queue)", "#c53030"),
    ("accuracy", "accuracy vs ground truth (frames shown)", "#6b46c1"),
)
WHAT = {"labels": "a propagated label", "confidence": "a confidence map", "partial": "a partial label",
        "ground_truth": "a ground-truth label", "annotations": "an annotation"}


@dataclass
class TrialInfo:
    """What the trial page shows, read from the trial's folder."""

    trial: Trial
    frames: list[int]
    shape: tuple[int, int] | None
    image_only: bool
    label_source: str | None
    have: dict[str, set[int]] = field(default_factory=dict)  # folder -> frames with a PNG
    propagation: dict[str, Any] | None = None
    partial: dict[str, Any] | None = None
    review: dict[int, float] | None = None
    problems: list[str] = field(default_factory=list)
    missing: dict[str, list[int]] = field(default_factory=dict)  # folder -> frames without a PNG
    absent: list[str] = field(default_factory=list)  # folders other trials have and this one lacks
    shown: list[int] = field(default_factory=list)

    @property
    def id(self) -> str:
        return self.trial.id


def sample_frames(frames: list[int], max_frames: int) -> list[int]:
    """``max_frames`` of ``frames`` evenly spaced (first and last included), or all of them."""
    if len(frames) <= max_frames:
        return list(frames)
    idx = np.unique(np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int))
    return [frames[i] for i in idx]


def _read_review(path: Path, problems: list[str]) -> dict[int, float] | None:
    obj = try_read_json(path, None, problems)
    if obj is None:
        return None
    try:
        out = {}
        for i, f in enumerate(obj["frames"]):
            d = float(f["doubt"])
            if not math.isfinite(d):
                raise ValueError(f"frames[{i}].doubt is {d}")
            out[int(f["frame"])] = d
        return out
    except (KeyError, TypeError, ValueError) as e:
        problems.append(f"{path}: no doubt scores read ({e}); expected {{\"frames\": [{{\"frame\", \"doubt\"}}]}}")
        return None


def read_trial(trial: Trial, max_frames: int, folders_seen: set[str]) -> TrialInfo:
    """Read what is on disk for ``trial``; missing or unreadable pieces become problems, not errors."""
    problems: list[str] = []
    image_only = trial.image_only
    shape = None
    if image_only:
        frames = trial.frames_in(IMAGE_FOLDER)
    elif trial.recording_path.is_file():
        with Recording(trial.recording_path) as rec:
            frames = list(range(rec.num_frames))
            shape = rec.shape
    else:
        frames = []
        problems.append(f"{trial.dir}: no recording.h5 and no images/: nothing to show")
    have: dict[str, set[int]] = {}
    for kind in ("annotations", "ground_truth", "labels", "confidence", "partial"):
        if trial.folder(kind).is_dir():
            try:
                have[kind] = set(trial.frames_in(kind))
            except CtemError as e:
                problems.append(str(e))
                have[kind] = set()
    label_source = next((k for k in LABEL_SOURCES if k in have), None)
    info = TrialInfo(trial, frames, shape, image_only, label_source, have, problems=problems)
    info.propagation = try_read_json(trial.dir / "propagation.json", "propagation", problems)
    info.partial = try_read_json(trial.dir / "partial.json", "partial", problems)
    info.review = _read_review(trial.dir / "review.json", problems) if (trial.dir / "review.json").is_file() else None
    every = set(frames)
    for kind in ("labels", "confidence", "partial", "ground_truth"):
        if kind in have:
            lack = sorted(every - have[kind])
            if lack:
                info.missing[kind] = lack
    for kind in sorted(folders_seen - set(have)):
        if kind != "annotations":
            info.absent.append(kind)
    if "labels" in have and info.propagation is None and not any("propagation.json" in p for p in problems):
        problems.append(f"{trial.dir}: labels/ but no propagation.json: the timeline has no coverage")
    info.shown = sample_frames(frames, max_frames)
    return info


def missing_lines(info: TrialInfo) -> list[str]:
    """One line per folder of what the trial lacks: ``labels: 6 of 12 frames lack a propagated label (...)``."""
    n = len(info.frames)
    lines = []
    for kind, lack in info.missing.items():
        lines.append(f"{info.id}: {kind}/: {len(lack)} of {n} frames lack {WHAT[kind]} ({frame_ranges(lack, 12)})")
    for kind in info.absent:
        lines.append(f"{info.id}: no {kind}/ folder (other trials have one): every frame lacks {WHAT[kind]}")
    return lines


class _Frames:
    """Writes the pictures of the frames shown of one trial."""

    def __init__(self, info: TrialInfo, classes: ClassMap, out: Path, params: Any):
        self.info, self.classes, self.out, self.params = info, classes, out, params
        self.colors = classes.colors()
        self.ignore = classes.ignore_index
        self.depth_range: tuple[float, float] | None = None
        self.size: tuple[int, int] | None = None

    def _label(self, kind: str, frame: int) -> np.ndarray | None:
        if kind not in self.info.have or frame not in self.info.have[kind]:
            return None
        path = self.info.trial.frame_path(kind, frame)
        try:
            return read_label(path, classes=None if kind == "confidence" else self.classes)
        except CtemError as e:
            self.info.problems.append(str(e))
            return None

    def depth_scale_of(self, rec: Recording | None) -> None:
        """A fixed depth range for the trial (2nd-98th percentile of three frames), so colours do not flicker."""
        if rec is None or not self.info.shown:
            return
        picks = sorted({self.info.shown[0], self.info.shown[len(self.info.shown) // 2], self.info.shown[-1]})
        vals = np.concatenate([d[d > 0] for d in (rec.depth(i) for i in picks)] + [np.zeros(0, np.float32)])
        if vals.size:
            lo, hi = np.percentile(vals, [2, 98])
            self.depth_range = (float(lo), float(max(hi, lo + 1e-3)))

    def write(self, frame: int, color: np.ndarray, depth: np.ndarray | None) -> dict[str, Any]:
        """Write every layer of ``frame``; returns the layers written and the accuracy against ground truth."""
        p, ignore, colors = self.params, self.ignore, self.colors
        h, w = color.shape[:2]
        size = images.scaled_size((h, w), p.frame_width)
        stem = frame_name(frame)
        d = self.out
        done: dict[str, Any] = {"layers": [], "accuracy": None, "size": size}
        label = self._label(self.info.label_source, frame) if self.info.label_source else None
        conf = self._label("confidence", frame)
        partial = self._label("partial", frame)
        truth = self._label("ground_truth", frame) if self.info.label_source != "ground_truth" else None
        shapes_ok = True
        for name, arr in (("label", label), ("confidence", conf), ("partial", partial), ("ground truth", truth)):
            if arr is not None and arr.shape != (h, w):
                self.info.problems.append(f"{self.info.trial.dir}: frame {stem}: {name} is {arr.shape[1]}x"
                                          f"{arr.shape[0]}, the frame {w}x{h}: not shown")
                shapes_ok = False
        if not shapes_ok:
            label = conf = partial = truth = None
        tw = images.scaled_size((h, w), p.thumb_width)
        done["thumb"] = tw
        thumb = images.blend(color, label, colors, ignore, 0.35)
        images.write(d / "thumb" / f"{stem}.jpg", images.jpeg_bytes(thumb, tw, p.thumb_quality))
        images.write(d / "color" / f"{stem}.jpg", images.jpeg_bytes(color, size, p.jpeg_quality))
        done["layers"].append("color")
        if depth is not None and self.depth_range is not None:
            lo, hi = self.depth_range
            rgb = images.colormap((depth - lo) / (hi - lo), invalid=depth <= 0)
            images.write(d / "depth" / f"{stem}.jpg", images.jpeg_bytes(rgb, size, p.jpeg_quality))
            done["layers"].append("depth")
        if conf is not None:
            rgb = images.colormap(conf, invalid=None if label is None else label == ignore)
            images.write(d / "confidence" / f"{stem}.jpg", images.jpeg_bytes(rgb, size, p.jpeg_quality))
            done["layers"].append("confidence")
        if label is not None:
            images.write(d / "label" / f"{stem}.png", images.label_png(label, colors, ignore, size))
            done["layers"].append("label")
        if partial is not None:
            images.write(d / "partial" / f"{stem}.png", images.label_png(partial, colors, ignore, size))
            done["layers"].append("partial")
        if label is not None and truth is not None:
            data, acc = images.error_png(label, truth, ignore, size)
            images.write(d / "error" / f"{stem}.png", data)
            done["layers"].append("error")
            done["accuracy"] = acc
        return done


def write_trial_pictures(info: TrialInfo, classes: ClassMap, out: Path, params: Any,
                         advance: Callable[[], None] | None = None) -> dict[int, dict[str, Any]]:
    """Write the pictures of every frame shown (threads encode, the recording is read in order)."""
    writer = _Frames(info, classes, out, params)
    results: dict[int, dict[str, Any]] = {}
    rec = Recording(info.trial.recording_path) if not info.image_only and info.trial.recording_path.is_file() else None
    try:
        writer.depth_scale_of(rec)

        def load(frame: int) -> tuple[np.ndarray, np.ndarray | None]:
            if rec is not None:
                return rec.color(frame), rec.depth(frame)
            return read_rgb(info.trial.frame_path(IMAGE_FOLDER, frame)), None

        workers = max(1, int(params.workers or 1))
        if workers == 1:
            for f in info.shown:
                results[f] = writer.write(f, *load(f))
                if advance:
                    advance()
        else:
            with ThreadPoolExecutor(workers) as pool:
                pending = []
                for f in info.shown:
                    pending.append((f, pool.submit(writer.write, f, *load(f))))
                    if len(pending) > 2 * workers:
                        g, fut = pending.pop(0)
                        results[g] = fut.result()
                        if advance:
                            advance()
                for g, fut in pending:
                    results[g] = fut.result()
                    if advance:
                        advance()
    finally:
        if rec is not None:
            rec.close()
    for r in results.values():
        r["depth_range"] = writer.depth_range
    return results


# --- the timeline ----------------------------------------------------------------------------------------------

TL_W, TL_H = 1000, 178
TL_LEFT, TL_RIGHT, TL_TOP, TL_PLOT = 40, 10, 10, 118


def _x(pos: int, n: int) -> float:
    pw = TL_W - TL_LEFT - TL_RIGHT
    return TL_LEFT + (pw * pos / (n - 1) if n > 1 else pw / 2)


def _y(v: float) -> float:
    return TL_TOP + TL_PLOT * (1.0 - min(1.0, max(0.0, v)))


def _path(values: list[float | None], n: int) -> str:
    out, pen = [], False
    for i, v in enumerate(values):
        if v is None:
            pen = False
            continue
        out.append(f"{'L' if pen else 'M'}{_x(i, n):.1f} {_y(v):.1f}")
        pen = True
    return "".join(out)


def timeline_svg(frames: list[int], series: dict[str, list[float | None]], keys: list[int], shown: list[int],
                 missing_labels: list[int], doubt_scale: float) -> str:
    """Inline SVG of the per-frame series (values in [0, 1], None = no value) against the frame position."""
    n = len(frames)
    pos = {f: i for i, f in enumerate(frames)}
    parts = [f'<svg id="timeline" class="timeline" viewBox="0 0 {TL_W} {TL_H}" '
             f'role="img" aria-label="per-frame timeline">']
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        y = _y(t)
        parts.append(f'<line class="grid" x1="{TL_LEFT}" x2="{TL_W - TL_RIGHT}" y1="{y:.1f}" y2="{y:.1f}"/>')
        if t in (0.0, 0.5, 1.0):
            parts.append(f'<text class="axis" x="{TL_LEFT - 4}" y="{y + 4:.1f}" text-anchor="end">{t:g}</text>')
    if keys:
        d = "".join(f"M{_x(pos[k], n):.1f} {TL_TOP}V{TL_TOP + TL_PLOT}" for k in keys if k in pos)
        parts.append(f'<path class="keyline" d="{d}"/>')
        tri = "".join(f"M{_x(pos[k], n):.1f} {TL_TOP + TL_PLOT + 3}l-4 7h8z" for k in keys if k in pos)
        parts.append(f'<path class="keymark" d="{tri}"><title>key frames</title></path>')
    if missing_labels:
        d = "".join(f"M{_x(pos[f], n):.1f} {TL_TOP + TL_PLOT + 14}v6" for f in missing_labels if f in pos)
        parts.append(f'<path class="nolabel" d="{d}"><title>frames without a label</title></path>')
    if len(shown) < n:
        d = "".join(f"M{_x(pos[f], n):.1f} {TL_TOP + TL_PLOT + 23}v4" for f in shown)
        parts.append(f'<path class="shownmark" d="{d}"><title>frames with pictures</title></path>')
    for key, _legend, colour in SERIES:
        values = series.get(key)
        if values is None or all(v is None for v in values):
            continue
        if key == "doubt" and doubt_scale != 1.0:
            values = [None if v is None else v / doubt_scale for v in values]
        d = _path(values, n)
        parts.append(f'<path class="series" data-series="{key}" stroke="{colour}" d="{d}"/>')
        if key == "accuracy" or n == 1:
            for i, v in enumerate(values):
                if v is not None:
                    parts.append(f'<circle cx="{_x(i, n):.1f}" cy="{_y(v):.1f}" r="2.2" fill="{colour}"/>')
    # frame numbers along the bottom
    for i in sorted({0, n // 4, n // 2, 3 * n // 4, n - 1}):
        if 0 <= i < n:
            parts.append(f'<text class="axis" x="{_x(i, n):.1f}" y="{TL_H - 2}" text-anchor="middle">'
                         f"{frames[i]}</text>")
    parts.append(f'<line id="tl-cursor" class="cursor" x1="-10" x2="-10" y1="{TL_TOP}" y2="{TL_TOP + TL_PLOT}"/>')
    parts.append(f'<rect id="tl-hit" x="{TL_LEFT - 6}" y="0" width="{TL_W - TL_LEFT - TL_RIGHT + 12}" '
                 f'height="{TL_H}" fill="transparent"/>')
    parts.append("</svg>")
    return "".join(parts)


# --- the pages -------------------------------------------------------------------------------------------------

def _series(info: TrialInfo, pictures: dict[int, dict[str, Any]]) -> tuple[dict[str, list[float | None]], float]:
    pos = {f: i for i, f in enumerate(info.frames)}
    n = len(info.frames)
    out: dict[str, list[float | None]] = {}
    if info.propagation is not None:
        cov: list[float | None] = [None] * n
        conf: list[float | None] = [None] * n
        cont: list[float | None] = [None] * n
        for fr in info.propagation["frames"]:
            i = pos.get(int(fr["frame"]))
            if i is not None:
                cov[i], conf[i], cont[i] = fr["coverage"], fr["mean_confidence"], fr["contested"]
        out.update(coverage=cov, confidence=conf, contested=cont)
    scale = 1.0
    if info.review is not None:
        dv: list[float | None] = [None] * n
        for f, v in info.review.items():
            if f in pos:
                dv[pos[f]] = v
        vals = [v for v in dv if v is not None]
        top = max(vals, default=0.0)
        lowest = min(vals, default=0.0)
        if top > 1.0 or lowest < 0.0:
            scale = max(abs(top), abs(lowest), 1e-12)
        out["doubt"] = dv
    acc: list[float | None] = [None] * n
    for f, r in pictures.items():
        if r["accuracy"] is not None:
            acc[pos[f]] = r["accuracy"]
    if any(v is not None for v in acc):
        out["accuracy"] = acc
    return out, scale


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
               nav: list[tuple[str, str]], out_dir: Path, figures: list[str]) -> str:
    tid = info.id
    n = len(info.frames)
    series, doubt_scale = _series(info, pictures)
    keys = list(info.propagation["key_frames"]) if info.propagation else sorted(info.have.get("annotations", ()))
    missing_labels = info.missing.get(info.label_source, []) if info.label_source else list(info.frames)
    svg = timeline_svg(info.frames, series, keys, info.shown, missing_labels, doubt_scale)
    legend = []
    for key, label, colour in SERIES:
        if key in series:
            if key == "doubt" and doubt_scale != 1.0:
                label = f"{label} ÷ {doubt_scale:g}"
            legend.append(f'<span class="key"><span class="line" style="background:{colour}"></span>'
                          f"{esc(label)}</span>")
    legend.append('<span class="key"><span class="tri"></span>key frame</span>')
    if missing_labels:
        legend.append('<span class="key"><span class="tick nolabel"></span>no label</span>')
    if len(info.shown) < n:
        legend.append('<span class="key"><span class="tick shown"></span>frame with pictures</span>')
    if "coverage" not in series:
        legend.append('<span class="key warn">no propagation.json: no coverage, confidence or contested share</span>')

    layers: dict[str, dict[str, Any]] = {}
    for name, _label, ext in LAYERS:
        have = [f for f in info.shown if name in pictures[f]["layers"]]
        layers[name] = {"dir": f"{tid}/{name}", "ext": ext, "frames": have}
    keyset = set(keys)
    label_missing = set(missing_labels)
    thumbs = []
    for f in info.shown:
        w, h = pictures[f]["thumb"]
        cls = "thumb" + (" key" if f in keyset else "") + (" nolabel" if f in label_missing else "")
        thumbs.append(f'<a class="{cls}" href="#f={f}" data-frame="{f}"><img loading="lazy" decoding="async" '
                      f'src="{tid}/thumb/{frame_name(f)}.jpg" width="{w}" height="{h}" alt="frame {f}">'
                      f"<span>{f}</span></a>")
    first = pictures[info.shown[0]]["size"] if info.shown else (160, 90)
    stage = "".join(f'<img class="layer" data-layer="{name}" alt="{esc(label)}">' for name, label, _ext in LAYERS)
    depth_range = next((r["depth_range"] for r in pictures.values() if r.get("depth_range")), None)
    depth_note = (f"depth colours: {depth_range[0]:.2f} m (dark) to {depth_range[1]:.2f} m (yellow), holes black; "
                  if depth_range else "")
    viewer = (
        f'<div class="viewer-head"><button id="prev" type="button" title="previous frame (←)">◀</button>'
        f'<span id="frame-title" class="frame-title">frame</span>'
        f'<button id="next" type="button" title="next frame (→)">▶</button>'
        f'<span id="frame-info" class="frame-info"></span></div>'
        f"{_toggles(classes)}"
        f'<div class="stage" id="stage" style="aspect-ratio:{first[0]}/{first[1]};'
        f'max-width:{max(first[0] * 2, 720)}px">'
        f"{stage}</div>"
        f'<p class="note">{esc(depth_note)}confidence: viridis, 0 dark to 1 yellow; ← and → step through the '
        "frames shown; click the timeline or a thumbnail to open a frame.</p>")
    parts = []
    problems = missing_lines(info) + info.problems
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
            f'<figure><img src="{esc(fig)}" alt="{esc(Path(fig).name)}" loading="lazy"><figcaption>'
            f"{esc(Path(fig).name)}</figcaption></figure>" for fig in figures) + "</section>")
    data = {
        "kind": "trial", "trial": tid, "frames": info.frames, "keys": keys, "shown": info.shown,
        "series": {k: v for k, v in series.items()}, "doubt_scale": doubt_scale,
        "layers": layers, "default": list(DEFAULT_ON),
        "thumbs": {"dir": f"{tid}/thumb", "ext": "jpg"},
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
    tid = info.id
    cells = []
    for f in picks:
        stem = frame_name(f)
        w, h = pictures[f]["size"]
        frames = info.partial["frames"] if info.partial else []
        cov = next((fr["coverage"] for fr in frames if fr["frame"] == f), None)
        cells.append(f'<figure class="stack-fig"><div class="stack" style="aspect-ratio:{w}/{h}">'
                     f'<img src="{tid}/color/{stem}.jpg" loading="lazy" alt="frame {f}">'
                     f'<img class="over" src="{tid}/partial/{stem}.png" loading="lazy" alt="partial label {f}"></div>'
                     f"<figcaption>frame {stem}: partial coverage {fmt(cov, 3)}</figcaption></figure>")
    return f'<div class="gallery">{"".join(cells)}</div>'


def build_collection(section: Section, out: Path, params: Any, nav: list[tuple[str, str]],
                     advance: Callable[[], None] | None = None) -> None:
    """Write ``out/<slug>/index.html`` and a page per trial."""
    coll = Collection.open(section.source)
    classes = coll.classes
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    trials = coll.trials()
    seen: set[str] = set()
    for t in trials:
        seen |= {k for k in ("labels", "confidence", "partial", "ground_truth") if t.folder(k).is_dir()}
    infos = [read_trial(t, params.max_frames, seen) for t in trials]
    rows = []
    for info in infos:
        pictures = write_trial_pictures(info, classes, sdir / info.id, params, advance)
        figures = []
        for png in sorted(info.trial.dir.glob("*.png")):
            copy_file(png, sdir / info.id / "figures" / png.name)
            figures.append(f"{info.id}/figures/{png.name}")
        html_text = trial_page(info, pictures, classes, section, nav, sdir, figures)
        (sdir / f"{info.id}.html").write_text(html_text, encoding="utf-8")
        section.pages.append(f"{section.slug}/{info.id}.html")
        section.frames += len(info.frames)
        section.frames_shown += len(info.shown)
        section.problems += missing_lines(info) + info.problems
        prop = info.propagation["summary"] if info.propagation else None
        part = info.partial["summary"] if info.partial else None
        glance = "".join(
            f'<a href="{info.id}.html#f={f}"><img src="{info.id}/thumb/{frame_name(f)}.jpg" width="{w // 2}" '
            f'height="{h // 2}" loading="lazy" alt="{info.id} frame {f}"></a>'
            for f in sample_frames(info.shown, 5) for w, h in [pictures[f]["thumb"]])
        rows.append([
            raw(f'<a href="{info.id}.html">{esc(info.id)}</a>'), raw(f'<span class="glance">{glance}</span>'),
            cell(len(info.frames), field=f"{info.id}.frames"), cell(len(info.shown)),
            cell(prop["key_frames"] if prop else None, field=f"{info.id}.key_frames"),
            cell(prop["mean_coverage"] if prop else None, field=f"{info.id}.mean_coverage", digits=3),
            cell(prop["min_coverage"] if prop else None, field=f"{info.id}.min_coverage", digits=3),
            cell(prop["mean_confidence"] if prop else None, field=f"{info.id}.mean_confidence", digits=3),
            cell(prop["mean_contested"] if prop else None, field=f"{info.id}.mean_contested", digits=3),
            cell(part["coverage"]["mean"] if part else None, field=f"{info.id}.partial_coverage", digits=3),
            cell("; ".join(ln.split(": ", 1)[1] for ln in missing_lines(info)) or "nothing",
                 cls="missing" if info.missing or info.absent else None),
        ])
    head = ["trial", "a glance", "frames", "shown", "key frames", "mean coverage", "min coverage", "mean confidence",
            "contested", "partial coverage", "missing"]
    legend = "".join(f'<span class="key">{swatch(c.color)}{esc(c.name)} ({c.id})</span>' for c in classes.classes)
    body = []
    if section.problems:
        body.append('<section id="missing"><h2>Missing</h2><ul class="problems">'
                    + "".join(f"<li>{esc(p)}</li>" for p in section.problems) + "</ul></section>")
    body += [f'<section><h2>Trials</h2>{table(head, rows, id="trials")}</section>',
             f'<section><h2>Classes</h2><div class="legend classes">{legend}</div>'
             f"<p class=\"note\">ignore / unlabelled: {classes.ignore_index}</p></section>"]
    for png in sorted(section.source.glob("*.png")):
        copy_file(png, sdir / "figures" / png.name)
        body.append(f'<figure><img src="figures/{esc(png.name)}" alt="{esc(png.name)}"><figcaption>'
                    f"{esc(png.name)}</figcaption></figure>")
    sub = f"{esc(section.shown)} · {len(infos)} trials · {section.frames} frames ({section.frames_shown} shown)"
    (sdir / "index.html").write_text(page(f"Collection {section.title.split(': ', 1)[-1]}", "\n".join(body),
                                          root="../", nav=nav, current=f"{section.slug}/index.html",
                                          subtitle=sub), encoding="utf-8")
    section.pages.insert(0, f"{section.slug}/index.html")
    section.summary = [("trials", esc(len(infos))), ("frames", esc(section.frames)),
                       ("frames shown", esc(section.frames_shown))]
    covs = [i.propagation["summary"]["mean_coverage"] for i in infos if i.propagation]
    if covs:
        section.summary.append(("mean coverage", fmt(float(np.mean(covs)), 3)))


def frames_to_show(source: Path, max_frames: int) -> int:
    """How many frames a collection's report shows (for a progress bar)."""
    coll = Collection.open(source)
    total = 0
    for t in coll.trials():
        if t.image_only:
            n = len(t.frames_in(IMAGE_FOLDER))
        elif t.recording_path.is_file():
            with Recording(t.recording_path) as rec:
                n = rec.num_frames
        else:
            n = 0
        total += min(n, max_frames)
    return total


__all__ = ["LAYERS", "TrialInfo", "build_collection", "frames_to_show", "missing_lines", "read_trial",
           "sample_frames", "timeline_svg"]
