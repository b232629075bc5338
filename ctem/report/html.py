"""Small HTML helpers: escaping, number formatting, tables, inline SVG bars and the page frame.

Every page is plain HTML5 with our own CSS and JavaScript (``assets/``), nothing from the network. Numbers
that the tests compare with the JSON files carry ``data-field`` (what they are) and ``data-value`` (the value
as read, full precision).

Safety (the inputs may come from elsewhere, the report may be opened by others): every string from data goes
through :func:`esc` (HTML text and quoted attributes; SVG text alike); data for the page's script only as JSON
in a ``<script type="application/json">`` element with ``<``, ``>``, ``&`` and U+2028/U+2029 escaped
(:func:`json_for_script`); URLs through :func:`ctem.report.safe.href`. Every page carries :data:`CSP`: no
inline script, no inline style, no event handler attribute, nothing remote; so colours from data are SVG
``fill`` attributes (:func:`swatch`) and sizes are set by ``report.js`` from ``data-*`` attributes.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

ASSETS = "assets"
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; base-uri 'none'; "
       "form-action 'none'")
"""The Content Security Policy of every page: scripts and style sheets only from the report's own files (no
inline script, style or event handler), pictures from its files (and the empty ``data:`` icon), nothing else."""


def esc(text: Any) -> str:
    """``text`` for HTML text or a quoted attribute: ``& < > " '`` escaped; a lone surrogate (a file name that
    is not UTF-8) shown as ``\\udcxx`` instead of failing the write."""
    s = str(text)
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        s = s.encode("utf-8", "backslashreplace").decode("utf-8")
    return html.escape(s, quote=True)


def json_for_script(data: Any) -> str:
    """``data`` as JSON that is safe inside ``<script type="application/json">``: ASCII only (U+2028/2029 and
    every other non-ASCII character escaped), ``<``, ``>`` and ``&`` as ``\\u003c`` etc., so no ``</script>``
    or ``<!--`` can end or change the element."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def fmt(value: Any, digits: int = 3, scale: float = 1.0, unit: str = "") -> str:
    """A number for a table: ``digits`` decimals after multiplying by ``scale``; None / NaN as a dash."""
    if value is None or isinstance(value, bool):
        return "–" if value is None else ("yes" if value else "no")
    if isinstance(value, int) and scale == 1.0:
        return f"{value:,}".replace(",", "\u2009") + unit
    v = float(value) * scale
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}f}{unit}"


def cell(value: Any, *, field: str | None = None, digits: int = 3, scale: float = 1.0, unit: str = "",
         cls: str | None = None, title: str | None = None, tag: str = "td") -> str:
    """A table cell with a number (right-aligned, ``data-value`` = the value) or text."""
    attrs = []
    if field is not None:
        attrs.append(f'data-field="{esc(field)}"')
    numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
    if numeric or value is None:
        attrs.append(f'data-value="{esc(json.dumps(value))}"')
        text = fmt(value, digits, scale, unit)
        cls = f"num {cls}" if cls else "num"
    else:
        text = esc(value)
    if cls:
        attrs.append(f'class="{esc(cls)}"')
    if title:
        attrs.append(f'title="{esc(title)}"')
    return f"<{tag} {' '.join(attrs)}>{text}</{tag}>" if attrs else f"<{tag}>{text}</{tag}>"


def raw(html_text: str) -> RawCell:
    return RawCell(html_text)


class RawCell(str):
    """A cell whose HTML is given as is (a link, a swatch)."""


def table(head: Sequence[str], rows: Iterable[Sequence[Any]], *, id: str | None = None, cls: str = "",
          caption: str | None = None) -> str:
    """A table; a row item that is already a ``<td``/``<th`` string (from :func:`cell`) or a :class:`RawCell`
    is used as is, anything else becomes :func:`cell`."""
    id_attr = f' id="{esc(id)}"' if id else ""
    out = [f'<table{id_attr} class="data {esc(cls)}">']
    if caption:
        out.append(f"<caption>{esc(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr></thead><tbody>")
    for row in rows:
        tds = []
        for item in row:
            if isinstance(item, RawCell):
                tds.append(f"<td>{item}</td>")
            elif isinstance(item, str) and (item.startswith("<td") or item.startswith("<th")):
                tds.append(item)
            else:
                tds.append(cell(item))
        out.append("<tr>" + "".join(tds) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def swatch(rgb: Sequence[int]) -> str:
    """A small square of colour ``rgb`` (inline SVG: a ``fill`` attribute is not an inline style, so the CSP
    allows it; the three numbers are ints, never text from data)."""
    r, g, b = (max(0, min(255, int(c))) for c in rgb)
    return (f'<svg class="swatch" viewBox="0 0 12 12" aria-hidden="true"><rect width="12" height="12" '
            f'fill="rgb({r},{g},{b})"/></svg>')


def bars_svg(names: Sequence[str], groups: dict[str, Sequence[float]], colors: Sequence[Sequence[int]] | None = None,
             width: int = 640, height: int = 180) -> str:
    """A grouped bar chart (groups = split -> one value in [0, 1] per name) as inline SVG."""
    n, g = len(names), max(1, len(groups))
    left, bottom, top = 36, 34, 8
    pw, ph = width - left - 8, height - bottom - top
    slot = pw / max(1, n)
    bw = slot * 0.8 / g
    vmax = max([max(v, default=0.0) for v in groups.values()] + [1e-9])
    vmax = min(1.0, math.ceil(vmax * 10) / 10) or 1.0
    parts = [f'<svg class="bars" viewBox="0 0 {width} {height}" role="img" aria-label="class proportions">']
    for t in (0.0, vmax / 2, vmax):
        y = top + ph * (1 - t / vmax)
        parts.append(f'<line x1="{left}" x2="{width - 8}" y1="{y:.1f}" y2="{y:.1f}" class="grid"/>'
                     f'<text x="{left - 4}" y="{y + 4:.1f}" class="axis" text-anchor="end">{t * 100:.0f}%</text>')
    shades = ("#3b6ea8", "#e39b35", "#5aa469", "#a05195", "#888")
    for gi, (gname, values) in enumerate(groups.items()):
        for i, v in enumerate(values):
            x = left + i * slot + slot * 0.1 + gi * bw
            h = ph * float(v) / vmax
            parts.append(f'<rect x="{x:.1f}" y="{top + ph - h:.1f}" width="{bw:.1f}" height="{h:.1f}" '
                         f'fill="{shades[gi % len(shades)]}"><title>{esc(gname)} {esc(names[i])}: '
                         f'{float(v) * 100:.1f}%</title></rect>')
    for i, name in enumerate(names):
        x = left + (i + 0.5) * slot
        sw = ""
        if colors is not None:
            r, gg, b = (max(0, min(255, int(c))) for c in colors[i])
            sw = f'<rect x="{x - 4:.1f}" y="{height - bottom + 4}" width="8" height="8" fill="rgb({r},{gg},{b})"/>'
        parts.append(f'{sw}<text x="{x:.1f}" y="{height - 8}" class="axis" text-anchor="middle">{esc(name)}</text>')
    parts.append("</svg>")
    legend = "".join(f'<span class="key"><span class="swatch shade-{gi % len(shades)}"></span>{esc(gname)}</span>'
                     for gi, gname in enumerate(groups))
    return "".join(parts) + f'<div class="legend">{legend}</div>'


def problems_section(problems: Sequence[str]) -> str:
    """The page's "Problems" section listing ``problems`` (escaped), or '' when there are none."""
    if not problems:
        return ""
    return ('<section id="missing"><h2>Problems</h2><ul class="problems">'
            + "".join(f"<li>{esc(p)}</li>" for p in problems) + "</ul></section>")


def page(title: str, body: str, *, root: str, nav: Sequence[tuple[str, str]], current: str | None = None,
         data: Any = None, subtitle: str = "") -> str:
    """A whole page. ``root`` is the relative path from the page to OUT (``""`` or ``"../"``); ``nav`` lists
    (href relative to OUT, made by :func:`ctem.report.safe.href`, label); ``data`` (JSON) goes in
    ``<script id="ctem-data" type="application/json">`` for report.js; ``subtitle`` is HTML (escape its data).
    The CSP comes first in ``<head>``: it applies to everything after it."""
    links = []
    for href, label in nav:
        here = ' aria-current="page"' if href == current else ""
        links.append(f'<a href="{esc(root + href)}"{here}>{esc(label)}</a>')
    data_tag = ""
    if data is not None:
        data_tag = f'<script id="ctem-data" type="application/json">{json_for_script(data)}</script>\n'
    sub = f'<p class="subtitle">{subtitle}</p>' if subtitle else ""
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f'<meta http-equiv="Content-Security-Policy" content="{esc(CSP)}">\n'
        '<meta name="referrer" content="no-referrer">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{esc(title)} · ctem report</title>\n"
        f'<link rel="stylesheet" href="{root}{ASSETS}/report.css">\n'
        f'<link rel="icon" href="data:,">\n'
        "</head>\n<body>\n"
        f'<nav class="top">{"".join(links)}</nav>\n'
        f"<main>\n<h1>{esc(title)}</h1>\n{sub}\n{body}\n</main>\n"
        f"{data_tag}"
        f'<script src="{root}{ASSETS}/report.js"></script>\n'
        "</body>\n</html>\n"
    )


def details(summary: str, inner: str, open_: bool = False) -> str:
    return f"<details{' open' if open_ else ''}><summary>{esc(summary)}</summary>{inner}</details>"


def pre_json(obj: Any) -> str:
    return f"<pre>{esc(json.dumps(obj, indent=2))}</pre>"


def frame_ranges(frames: Sequence[int], limit: int = 40) -> str:
    """``[1, 2, 3, 7, 9, 10]`` -> ``000001-000003, 000007, 000009-000010`` (at most ``limit`` runs, then "...")."""
    runs: list[tuple[int, int]] = []
    for f in sorted(frames):
        if runs and f == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], f)
        else:
            runs.append((f, f))
    text = [f"{a:06d}" if a == b else f"{a:06d}-{b:06d}" for a, b in runs[:limit]]
    if len(runs) > limit:
        text.append(f"... ({len(runs) - limit} more runs)")
    return ", ".join(text)


__all__ = ["ASSETS", "bars_svg", "cell", "CSP", "details", "esc", "fmt", "frame_ranges", "json_for_script", "page",
           "pre_json", "problems_section", "raw", "swatch", "table"]
