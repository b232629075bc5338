"""The timeline of a trial page: the per-frame series (coverage, mean confidence, contested share, doubt,
accuracy against the ground truth) against the frame position, key frames marked, as inline SVG. Only
numbers go into the SVG (no text from data)."""

from __future__ import annotations

import math
from typing import Any

from ctem.report.trials import TrialInfo

SERIES = (  # (key, legend, colour)
    ("coverage", "coverage", "#2b6cb0"),
    ("confidence", "mean confidence", "#2f855a"),
    ("contested", "contested share", "#dd6b20"),
    ("doubt", "doubt (review queue)", "#c53030"),
    ("accuracy", "accuracy vs ground truth (frames shown)", "#6b46c1"),
)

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


def _num(v: Any) -> float | None:
    """A finite number of a series, or None (a NaN or a string in a hostile JSON file is no point)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def series_of(info: TrialInfo, pictures: dict[int, dict[str, Any]]) -> tuple[dict[str, list[float | None]], float]:
    """The timeline's series, one value (or None) per frame, and the scale the doubt is divided by."""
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
                cov[i], conf[i], cont[i] = _num(fr["coverage"]), _num(fr["mean_confidence"]), _num(fr["contested"])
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


__all__ = ["SERIES", "TL_LEFT", "TL_RIGHT", "TL_W", "series_of", "timeline_svg"]
