"""The terrain maps page: an output folder of ``ctem map`` (``OUT/<trial>/map.json``, ``map.h5``, pictures), one
section per trial (:func:`ctem.report.terrain_map.terrain_map_section`: its pictures with the driven route, a
legend, a summary), the pictures copied under the trial's safe name."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ctem.report.common import Section
from ctem.report.html import esc, page, problems_section
from ctem.report.safe import Namer, href, inside
from ctem.report.terrain_map import find_maps, terrain_map_section


def build_maps(section: Section, out: Path, params: Any, nav: list[tuple[str, str]]) -> None:
    src = section.source
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    names = Namer(reserved=("index",))
    body, trials = [], []
    for trial, folder in find_maps(src).items():
        if not inside(folder, src):
            section.problems.append(f"{folder}: a link that leads outside the input {src}: not read")
            continue
        name = names(trial)
        body.append(terrain_map_section(folder, sdir / name, href(name)))
        trials.append(trial)
    if section.problems:
        body.append(problems_section(section.problems))
    (sdir / "index.html").write_text(page(section.title, "\n".join(body), root="../", nav=nav,
                                          current=f"{section.slug}/index.html", subtitle=esc(section.shown)),
                                     encoding="utf-8")
    section.pages.insert(0, f"{section.slug}/index.html")
    section.summary = [("trials mapped", esc(", ".join(trials) or "none"))]


__all__ = ["build_maps"]
