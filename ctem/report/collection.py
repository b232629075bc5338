"""The collection pages: an overview of the trials and a page per trial.

A trial page has a timeline of every frame (coverage, mean confidence and contested share from
``propagation.json``, the doubt score of ``review.json`` when there is one, accuracy against the ground truth on
the frames shown, key frames marked) drawn as inline SVG, a strip of thumbnails of the frames shown (every frame,
or ``max_frames`` of them evenly spaced) and a viewer that opens a frame large with toggles for its layers:
colour, depth, confidence, labels, partial labels and (synthetic data) the error against the ground truth. The
propagation and partial-label reports follow, with their numbers as the JSON files hold them; then what is
missing (which frames lack a label, a confidence map, a partial label).

Pictures: ``<trial>/<layer>/<frame>.jpg|png`` beside the page; the viewer loads them when a frame is opened.
Pages and folders are named by the trial's safe name (:class:`ctem.report.safe.Namer`): ``trial_000`` stays
``trial_000``, a name with other characters becomes a slug plus a short hash. The modules: what a trial holds
(:mod:`ctem.report.trials`), its pictures (:mod:`ctem.report.pictures`), its timeline
(:mod:`ctem.report.timeline`), its page (:mod:`ctem.report.trial_page`); this one writes the overview.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ctem.io.layout import IMAGE_FOLDER, Collection, frame_name
from ctem.io.recording import Recording
from ctem.report.common import Section
from ctem.report.html import cell, esc, fmt, page, raw, swatch, table
from ctem.report.pictures import write_trial_pictures
from ctem.report.safe import Namer, copy_input, href, inside
from ctem.report.timeline import timeline_svg
from ctem.report.trial_page import trial_page
from ctem.report.trials import LAYERS, TrialInfo, missing_lines, read_trial, sample_frames

RESERVED = ("index", "index.html", "figures")
"""Names of the collection's folder that no trial may take (its overview page, its figures)."""


def _figures(src: Path, root: Path, dst: Path, url: tuple[str, ...], problems: list[str]) -> list[tuple[str, str]]:
    """Copy the PNG figures of the folder ``src`` (of the input ``root``) into ``dst``: (URL, name shown) each.
    A figure is copied only if it is a regular PNG file inside the input (see :func:`copy_input`)."""
    namer = Namer()
    out = []
    for png in sorted(src.glob("*.png")):
        name = namer(png.stem, ".png")
        if copy_input(png, root, dst / name, problems, what="figure"):
            out.append((href(*url, name), png.name))
    return out


def _trial_row(info: TrialInfo, pictures: dict[int, dict[str, Any]]) -> list[Any]:
    tid, page_url = info.id, href(info.name + ".html")
    prop = info.propagation["summary"] if info.propagation else None
    part = info.partial["summary"] if info.partial else None
    glance = "".join(
        f'<a href="{esc(page_url)}#f={f}"><img src="{esc(href(info.name, "thumb", frame_name(f) + ".jpg"))}" '
        f'width="{w // 2}" height="{h // 2}" loading="lazy" alt="{esc(tid)} frame {f}"></a>'
        for f in sample_frames(info.shown, 5) for w, h in [pictures[f]["thumb"]])
    lacks = "; ".join(ln[len(tid) + 2:] for ln in missing_lines(info))
    return [
        raw(f'<a href="{esc(page_url)}">{esc(tid)}</a>'), raw(f'<span class="glance">{glance}</span>'),
        cell(len(info.frames), field=f"{tid}.frames"), cell(len(info.shown)),
        cell(prop["key_frames"] if prop else None, field=f"{tid}.key_frames"),
        cell(prop["mean_coverage"] if prop else None, field=f"{tid}.mean_coverage", digits=3),
        cell(prop["min_coverage"] if prop else None, field=f"{tid}.min_coverage", digits=3),
        cell(prop["mean_confidence"] if prop else None, field=f"{tid}.mean_confidence", digits=3),
        cell(prop["mean_contested"] if prop else None, field=f"{tid}.mean_contested", digits=3),
        cell(part["coverage"]["mean"] if part else None, field=f"{tid}.partial_coverage", digits=3),
        cell(lacks or "nothing", cls="missing" if info.missing or info.absent else None),
    ]


def build_collection(section: Section, out: Path, params: Any, nav: list[tuple[str, str]],
                     advance: Callable[[], None] | None = None) -> None:
    """Write ``out/<slug>/index.html`` and a page per trial (``<safe name>.html``, pictures in ``<safe name>/``).
    A trial whose folder leads out of the collection (a link) is left out, with a problem line."""
    coll = Collection.open(section.source)
    classes = coll.classes
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    trials = []
    for t in coll.trials():
        if inside(t.dir, coll.root):
            trials.append(t)
        else:
            section.problems.append(f"{t.dir}: a link that leads outside the collection: trial not shown")
    seen: set[str] = set()
    for t in trials:
        seen |= {k for k in ("labels", "confidence", "partial", "ground_truth") if t.folder(k).is_dir()}
    namer = Namer(reserved=RESERVED)
    infos = [read_trial(t, params.max_frames, seen, namer(t.id, ".html").removesuffix(".html")) for t in trials]
    rows = []
    for info in infos:
        pictures = write_trial_pictures(info, classes, sdir / info.name, params, advance)
        figures = _figures(info.trial.dir, coll.root, sdir / info.name / "figures", (info.name, "figures"),
                           info.problems)
        html_text = trial_page(info, pictures, classes, section, nav, figures)
        (sdir / f"{info.name}.html").write_text(html_text, encoding="utf-8")
        section.pages.append(f"{section.slug}/{info.name}.html")
        section.frames += len(info.frames)
        section.frames_shown += len(info.shown)
        section.problems += missing_lines(info) + info.problems
        rows.append(_trial_row(info, pictures))
    head = ["trial", "a glance", "frames", "shown", "key frames", "mean coverage", "min coverage", "mean confidence",
            "contested", "partial coverage", "missing"]
    legend = "".join(f'<span class="key">{swatch(c.color)}{esc(c.name)} ({c.id})</span>' for c in classes.classes)
    figures = _figures(section.source, coll.root, sdir / "figures", ("figures",), section.problems)
    body = []
    if section.problems:
        body.append('<section id="missing"><h2>Missing</h2><ul class="problems">'
                    + "".join(f"<li>{esc(p)}</li>" for p in section.problems) + "</ul></section>")
    body += [f'<section><h2>Trials</h2>{table(head, rows, id="trials")}</section>',
             f'<section><h2>Classes</h2><div class="legend classes">{legend}</div>'
             f"<p class=\"note\">ignore / unlabelled: {esc(classes.ignore_index)}</p></section>"]
    body += [f'<figure><img src="{esc(url)}" alt="{esc(shown)}"><figcaption>{esc(shown)}</figcaption></figure>'
             for url, shown in figures]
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
        if not inside(t.dir, coll.root):  # left out by build_collection
            continue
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
