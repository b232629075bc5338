"""The calibration of a trial for the report: ``trials/<t>/calibrate.json`` (``ctem calibrate``) as an HTML
section: the parameters (prior, estimate, standard error, observable?), the depth consistency before and after,
the unobservable directions in words, and the robust cost along each parameter as small inline SVG plots (the
residuals around the estimate). Every data string is escaped; no script."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ctem.report.common import try_read_json
from ctem.report.html import cell, esc, table

REPORT_NAME = "calibrate.json"
SVG_W, SVG_H = 180, 90


def _svg(curve: dict[str, Any], estimate: float | None) -> str:
    """A small line plot of one cost curve (x: change from the prior, y: mean robust cost), the estimate marked."""
    xs = [float(v) for v in curve.get("values", [])]
    ys = [float(v) for v in curve.get("cost", [])]
    pts = [(x, y) for x, y in zip(xs, ys, strict=False) if math.isfinite(x) and math.isfinite(y)]
    if len(pts) < 2:
        return ""
    x0, x1 = min(p[0] for p in pts), max(p[0] for p in pts)
    y0, y1 = min(p[1] for p in pts), max(p[1] for p in pts)
    sx = (SVG_W - 10) / ((x1 - x0) or 1.0)
    sy = (SVG_H - 24) / ((y1 - y0) or 1.0)

    def px(x: float, y: float) -> str:
        return f"{5 + (x - x0) * sx:.1f},{SVG_H - 18 - (y - y0) * sy:.1f}"

    line = " ".join(px(x, y) for x, y in pts)
    mark = ""
    if estimate is not None and math.isfinite(estimate) and x0 <= estimate <= x1:
        ex = 5 + (estimate - x0) * sx
        mark = f'<line x1="{ex:.1f}" y1="4" x2="{ex:.1f}" y2="{SVG_H - 18}" stroke="#55a868" stroke-width="1.5"/>'
    label = f"{curve.get('parameter', '')} ({curve.get('unit', '')})"
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{SVG_W}" height="{SVG_H}" role="img" '
            f'aria-label="{esc(label)}"><title>{esc(label)}</title>{mark}'
            f'<polyline points="{line}" fill="none" stroke="#4c72b0" stroke-width="1.5"/>'
            f'<text x="5" y="{SVG_H - 4}" font-size="9">{esc(label)}</text></svg>')


def calibration_section(trial_dir: Path, problems: list[str], *, picture: str | None = None) -> str:
    """The HTML section of a trial's calibration ('' when the trial has none); an unreadable report is a line
    in ``problems``. ``picture``: the report-relative address of a copy of ``calibrate.png``, shown when given."""
    trial_dir = Path(trial_dir)
    cal = try_read_json(trial_dir / REPORT_NAME, "calibrate", problems, root=trial_dir)
    if cal is None:
        return ""
    rows = []
    for p in cal["parameters"]:
        if not p["estimated"]:
            rows.append([p["name"], cell(p["prior"], unit=f" {p['unit']}"), "not estimated", cell(None), "–"])
            continue
        rows.append([p["name"], cell(p["prior"], unit=f" {p['unit']}"), cell(p["estimate"], unit=f" {p['unit']}"),
                     cell(p["stderr"], unit=f" {p['unit']}"), "yes" if p["observable"] else "no"])
    out = [f"<section class=\"calibration\"><h3>calibration of trial {esc(cal['trial'])}</h3>"]
    pooled = [t for t in cal["pooled_with"] if t != cal["trial"]]
    facts = [f"consistency {cal['consistency']['before']:.4f} before, {cal['consistency']['after']:.4f} after",
             "stored in the recording" if cal["stored"] else "not stored",
             f"{cal['iterations']} iterations" + ("" if cal["converged"] else " (not converged)")]
    if any(p["estimated"] and p["name"].startswith("depth registration") for p in cal["parameters"]):
        facts.append("the depth registration is the sensor's, reported and never stored")
    if pooled:
        facts.append("one extrinsic with " + ", ".join(pooled))
    if cal["at_edge"]:
        facts.append("the estimate lies beyond the search range")
    out.append(f"<p>{esc('; '.join(facts))}</p>")
    out.append(table(["parameter", "prior", "estimate", "standard error", "observable?"], rows, cls="calibration"))
    if cal["unobservable"]:
        out.append("<p>Not observable (kept at the prior):</p><ul>"
                   + "".join(f"<li>{esc(d)}</li>" for d in cal["unobservable"]) + "</ul>")
    rel = {p["name"]: p["estimate_rel"] for p in cal["parameters"]}
    plots = "".join(_svg(c, rel.get(c.get("parameter"))) for c in cal["curves"])
    if plots:
        out.append(f"<p>Mean robust cost along each parameter (change from the prior; green: the estimate):</p>"
                   f"<div class=\"curves\">{plots}</div>")
    if picture:
        out.append(f'<p><img src="{esc(picture)}" alt="{esc("cost curves of trial " + cal["trial"])}"></p>')
    out.append("</section>")
    return "\n".join(out)


__all__ = ["REPORT_NAME", "calibration_section"]
