"""The terrain map of a trial (``ctem map``'s ``OUT/<trial>/``) as a section of the HTML report: its pictures
(classes with the route, height, N, phi, uncertainty, observations), a legend of the classes in the collection's
colours and a summary of the map and the driven route.

Safety as in the rest of the report: every string from data goes through :func:`html.escape`, URLs are
percent-encoded, colours are SVG ``fill`` attributes (no inline style, no script); a map folder whose files are
missing or invalid gives a section saying so, never a failure.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any
from urllib.parse import quote

from ctem.errors import CtemError
from ctem.mapping.write import read_map_attrs
from ctem.report.common import try_read_json
from ctem.report.safe import copy_input

REPORT_FILE = "map.json"
MAP_FILE = "map.h5"
PICTURE_CAPTIONS = (
    ("classes.png", "terrain classes, the driven route on top"),
    ("height.png", "height (mean and spread)"),
    ("N.png", "N: mixture mean and std per cell (eq. 7-9)"),
    ("phi.png", "phi: mixture mean and std per cell (eq. 7-9)"),
    ("uncertainty.png", "class uncertainty (entropy)"),
    ("observations.png", "observations: frames that saw each cell"),
)


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _swatch(rgb) -> str:
    r, g, b = (int(v) for v in rgb)
    return (f'<svg class="swatch" width="14" height="14" viewBox="0 0 14 14" aria-hidden="true">'
            f'<rect width="14" height="14" fill="rgb({r},{g},{b})"/></svg>')


def find_maps(root: Path | str) -> dict[str, Path]:
    """Trial id -> its map folder, for every ``root/<trial>/map.json`` (the output of ``ctem map``)."""
    root = Path(root)
    if not root.is_dir():
        return {}
    return {p.name: p for p in sorted(root.iterdir()) if p.is_dir() and (p / REPORT_FILE).is_file()}


def _legend(map_dir: Path) -> tuple[str, list[str]]:
    try:
        attrs = read_map_attrs(map_dir / MAP_FILE)
    except CtemError as e:
        return "", [str(e).splitlines()[0][:300]]
    items = [f"<li>{_swatch(rgb)} {_e(name)}</li>" for name, rgb in
             zip(attrs["classes"], attrs["class_colors"], strict=False)]
    return '<ul class="legend">' + "".join(items) + "</ul>", []


def terrain_map_section(map_dir: Path | str, out_dir: Path | str, url_prefix: str = "") -> str:
    """The HTML ``<section>`` of one trial's map.

    ``map_dir``: ``OUT/<trial>/`` of ``ctem map``; ``out_dir``: the report folder the pictures are copied into
    (``out_dir/<file>``); ``url_prefix``: the URL of ``out_dir`` relative to the page (``""``: the page's own
    folder). Returns the section's HTML (all data escaped)."""
    map_dir, out_dir = Path(map_dir), Path(out_dir)
    problems: list[str] = []
    rep = try_read_json(map_dir / REPORT_FILE, "map_report", problems, root=map_dir)
    title = f"Terrain map: {rep['trial']}" if rep else f"Terrain map: {map_dir.name}"
    out = [f'<section class="terrain-map"><h2>{_e(title)}</h2>']
    if rep:
        g, c, fr, route = rep["grid"], rep["cells"], rep["frames"], rep["route"]
        rows = [
            ("source", rep["source"]),
            ("ground plane", f"{rep['ground']['method']}: {rep['ground']['note']}"),
            ("cell", f"{g['cell']:g} m; grid {g['shape'][1]} x {g['shape'][0]} from ({g['origin'][0]:.2f}, "
                     f"{g['origin'][1]:.2f}) m, map frame"),
            ("frames fused", f"{fr['used']} of {fr['source']} ({fr['without_pose']} without pose)"),
            ("cells", f"{c['observed']} observed, {c['observed_3']} in >= 3 frames, {c['labelled']} labelled"),
            ("route", f"{route['frames']} poses, {route['length_m']:.2f} m driven"),
        ]
        if rep["height"]:
            h = rep["height"]
            rows.append(("height", f"{h['min']:.3f} .. {h['max']:.3f} m (mean {h['mean']:.3f})"))
        if rep["properties"]:
            p = rep["properties"]
            for prop, unit in (("N", ""), ("phi", " deg")):
                m = p[f"{prop}_mean"]
                if m:
                    rows.append((f"{prop} mean", f"{m['min']:.3f} .. {m['max']:.3f}{unit} (mean {m['mean']:.3f})"))
        out.append('<table class="data"><tbody>' + "".join(
            f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in rows) + "</tbody></table>")
        counts = rep["class_cells"]
        legend, more = _legend(map_dir)
        problems += more
        if legend:
            out.append("<h3>Legend</h3>" + legend)
        out.append('<table class="data"><thead><tr><th>class</th><th>cells</th></tr></thead><tbody>' + "".join(
            f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in counts.items()) + "</tbody></table>")
    figs = []
    for name, caption in PICTURE_CAPTIONS:
        src = map_dir / name
        if not os.path.lexists(src):
            continue
        if not copy_input(src, map_dir, out_dir / name, problems):  # inside the map folder, a regular PNG
            continue
        url = (url_prefix.rstrip("/") + "/" if url_prefix else "") + quote(name, safe="")
        figs.append(f'<figure><img src="{_e(url)}" alt="{_e(caption)}" loading="lazy">'
                    f"<figcaption>{_e(caption)}</figcaption></figure>")
    if figs:
        out.append('<div class="figures">' + "".join(figs) + "</div>")
    if problems:
        out.append('<ul class="problems">' + "".join(f"<li>{_e(p)}</li>" for p in problems) + "</ul>")
    out.append("</section>")
    return "\n".join(out)


__all__ = ["PICTURE_CAPTIONS", "find_maps", "terrain_map_section"]
