"""``ctem report``: one offline HTML report of collections, datasets, benchmarks and properties folders.

``run_report(paths, out, params=ReportParams())`` recognises each path by its files
(:mod:`ctem.report.discover`), writes ``OUT/index.html``, a page per input (and per trial of a collection), the
pictures they show and ``OUT/assets/`` (our CSS and JavaScript): a static folder that opens from disk with no
server and no network. OUT is built under a temporary name and renamed into place.

The inputs may come from elsewhere and the report may be opened by others: every page escapes the strings of
the data and carries a Content Security Policy (:mod:`ctem.report.html`); file names made from data, URLs and the
files copied from the inputs are checked in :mod:`ctem.report.safe`.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ctem import __version__
from ctem.compute import available_cpus
from ctem.console import make_progress
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.report.benchmark import build_benchmark
from ctem.report.collection import build_collection, frames_to_show
from ctem.report.common import Section
from ctem.report.dataset import build_dataset
from ctem.report.discover import Source, discover
from ctem.report.html import ASSETS, esc, page, table
from ctem.report.maps import build_maps
from ctem.report.properties import build_properties
from ctem.report.safe import href
from ctem.stage import Params, Report, not_in_json, param

ASSET_DIR = Path(__file__).parent / "assets"
TITLES = {"collection": "Collection", "dataset": "Dataset", "benchmark": "Benchmark", "properties": "Properties",
          "maps": "Terrain maps"}
BUILDERS: dict[str, Callable[..., None]] = {
    "dataset": build_dataset, "benchmark": build_benchmark, "properties": build_properties, "maps": build_maps}
"""The page builder of each kind of input but a collection (which also advances the progress bar): one module
per section, ``build_x(section, out, params, nav)`` writing ``out/<section.slug>/`` and filling ``section``. A
new section is a new module, a kind in :mod:`ctem.report.discover` and a line here."""


@dataclass(frozen=True)
class ReportParams(Params):
    """How much of the inputs the report shows, and at what size."""

    max_frames: int = param(500, "Frames per trial shown as pictures; longer trials are sampled evenly (the "
                                 "timeline shows every frame).", ge=1)
    thumb_width: int = param(128, "Width of the thumbnails, pixels.", ge=16, le=640)
    frame_width: int = param(960, "Largest width of a frame opened large, pixels (wider frames are scaled down).",
                             ge=64, le=8192)
    sample_width: int = param(240, "Width of the dataset samples, pixels.", ge=32, le=2048)
    samples_per_split: int = param(12, "Dataset samples shown per split (evenly spaced).", ge=0, le=1000)
    jpeg_quality: int = param(82, "JPEG quality of the frames shown large (colour, depth, confidence).", ge=10,
                              le=100)
    thumb_quality: int = param(70, "JPEG quality of the thumbnails.", ge=10, le=100)
    workers: int | None = param(None, "Threads that encode pictures (default: the CPU count).", ge=1, le=256,
                                optional=True, record=False)


@dataclass
class ReportSection(Report):
    kind: str
    source: str
    pages: list[str]
    frames: int
    frames_shown: int
    problems: list[str]


@dataclass
class ReportResult(Report):
    """What ``ctem report`` wrote: the index, every page, per input its kind and problems, files and bytes."""

    index: str
    params: dict
    sections: list[ReportSection] = field(default_factory=list)
    files: int = 0
    bytes: int = 0
    out: Path = not_in_json(None)

    @property
    def pages(self) -> list[str]:
        return ["index.html"] + [p for s in self.sections for p in s.pages]

    @property
    def problems(self) -> list[str]:
        return [p for s in self.sections for p in s.problems]


def _slug(kind: str, path: Path, used: set[str]) -> str:
    """The section's folder in OUT: ``<kind>-<folder name>`` reduced to ``[A-Za-z0-9_.-]`` (at most 80
    characters), distinct (ignoring case) from the other sections'."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", path.resolve().name).strip("-.")[:80].strip("-.") or "input"
    slug = f"{kind}-{name}"
    k = 2
    while slug.casefold() in used:
        slug, k = f"{kind}-{name}-{k}", k + 1
    used.add(slug.casefold())
    return slug


def _shown(path: Path, out: Path) -> str:
    """The path as the page names it: relative to OUT's folder when it lies there (``ctem demo``), else as given."""
    base = out.resolve().parent
    try:
        return path.resolve().relative_to(base).as_posix()
    except ValueError:
        return str(path)


def _check_out(out: Path, sources: list[Source]) -> None:
    o = out.resolve()
    for s in sources:
        p = s.path.resolve()
        if o == p or o in p.parents:
            raise CtemError(f"{out}: the report folder would replace its own input {s.path}")


def _index(sections: list[Section], nav: list[tuple[str, str]]) -> str:
    cards = []
    for s in sections:
        summary = "".join(f"<tr><th>{esc(k)}</th><td>{v}</td></tr>" for k, v in s.summary)
        links = ""
        if len(s.pages) > 1:
            links = '<p class="pages">' + " ".join(
                f'<a href="{esc(p)}">{esc(Path(p).stem)}</a>' for p in s.pages[1:]) + "</p>"
        problems = ""
        if s.problems:
            problems = (f'<p class="warn"><a href="{esc(s.pages[0])}#missing">{len(s.problems)} problem(s)</a>: '
                        f"{esc(s.problems[0])}{' ...' if len(s.problems) > 1 else ''}</p>")
        cards.append(f'<article class="card {esc(s.kind)}"><h2><a href="{esc(s.pages[0])}">{esc(s.title)}</a></h2>'
                     f'<p class="source">{esc(s.kind)} · {esc(s.shown)}</p>'
                     f'<table class="summary">{summary}</table>{links}{problems}</article>')
    rows = [[s.kind, s.shown, len(s.pages), len(s.problems)] for s in sections]
    body = (f'<div class="cards">{"".join(cards)}</div>'
            f"<section><h2>Inputs</h2>{table(['kind', 'folder', 'pages', 'problems'], rows, id='inputs')}</section>"
            f'<p class="note">Made by ctem {esc(__version__)} (ctem report). The folder opens from disk: no server '
            "and no network.</p>")
    return page("ctem report", body, root="", nav=nav, current="index.html")


def run_report(paths: list[Path | str], out: Path | str, *, params: ReportParams | None = None,
               overwrite: bool = False) -> ReportResult:
    """Write the report of ``paths`` (collections, datasets, benchmark and properties folders) to ``out``."""
    params = params or ReportParams()
    if not paths:
        raise CtemError("a report needs at least one collection, dataset, benchmark or properties folder")
    out = Path(out)
    sources = [discover(p) for p in paths]
    _check_out(out, sources)
    if params.workers is None:
        params = dataclasses.replace(params, workers=available_cpus())
    used: set[str] = set()
    sections = []
    for s in sources:
        slug = _slug(s.kind, s.path, used)
        sections.append(Section(s.kind, s.path, slug, f"{TITLES[s.kind]}: {s.path.resolve().name}",
                                _shown(s.path, out)))
    nav = [("index.html", "Overview")] + [(href(s.slug, "index.html"), s.title) for s in sections]
    with atomic_dir(out, overwrite) as tmp:
        shutil.copytree(ASSET_DIR, tmp / ASSETS, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
        total = sum(frames_to_show(s.source, params.max_frames) for s in sections if s.kind == "collection")
        with make_progress() as progress:
            task = progress.add_task("report: pictures", total=total)
            for s in sections:
                if s.kind == "collection":
                    build_collection(s, tmp, params, nav, advance=lambda: progress.advance(task))
                else:
                    BUILDERS[s.kind](s, tmp, params, nav)
        (tmp / "index.html").write_text(_index(sections, nav), encoding="utf-8")
        files = nbytes = 0
        for root, _dirs, names in os.walk(tmp):
            for n in names:
                files += 1
                nbytes += (Path(root) / n).stat().st_size
    return ReportResult(
        index="index.html", params=params.to_json(),
        sections=[ReportSection(s.kind, s.shown, s.pages, s.frames, s.frames_shown, s.problems) for s in sections],
        files=files, bytes=nbytes, out=out)


__all__ = ["ReportParams", "ReportResult", "ReportSection", "run_report"]
