"""The terrain-properties page: Table VI (the per-class fits of N and phi, beside the paper's values and, on
synthetic data, the truth), the property-map pictures, the route plots and the route metrics beside the
paper's. Numbers come from ``properties.json`` and ``routes.json``; pictures are copied as they are."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ctem.io.classes import default_ctem
from ctem.report.common import Section, try_read_json
from ctem.report.discover import PROPERTY_FILES
from ctem.report.html import cell, details, esc, page, pre_json, problems_section, table
from ctem.report.safe import Namer, copy_input, href, inside


def _folders(src: Path, problems: list[str]) -> list[Path]:
    """``src`` or its subfolders that hold a properties output; a subfolder that leads outside ``src`` (a link)
    is not read (a line in ``problems``)."""
    if any((src / f).is_file() for f in PROPERTY_FILES):
        return [src]
    out = []
    for p in sorted(src.iterdir()):
        if p.is_dir() and any((p / f).is_file() for f in PROPERTY_FILES):
            if inside(p, src):
                out.append(p)
            else:
                problems.append(f"{p}: a link that leads outside the input {src}: not read")
    return out


def _paper() -> dict[str, dict[str, Any]]:
    """Table VI of the paper, as the CTEM default class map carries it (by class name)."""
    return {c.name: c.properties for c in default_ctem().classes if c.properties}


def _table_vi(props: dict[str, Any]) -> str:
    paper = _paper()
    truth = props.get("truth_check") or {}
    head = ["id", "class", "drivable", "source", "samples", "N μ", "N σ", "φ μ (°)", "φ σ (°)",
            "paper N μ", "paper N σ", "paper φ μ", "paper φ σ"]
    if truth:
        head += ["true N μ", "true φ μ"]
    rows = []
    for c in props["classes"]:
        n = c["name"]
        p = paper.get(n)
        row = [cell(c["id"]), n, "yes" if c["drivable"] else "no", c["source"],
               cell(c["samples"], field=f"{n}.samples"),
               cell(c["N"]["mu"], field=f"{n}.N.mu", digits=3), cell(c["N"]["sigma"], field=f"{n}.N.sigma", digits=3),
               cell(c["phi"]["mu"], field=f"{n}.phi.mu", digits=2),
               cell(c["phi"]["sigma"], field=f"{n}.phi.sigma", digits=2)]
        row += ([cell(p["N"]["mu"], digits=2), cell(p["N"]["sigma"], digits=2), cell(p["phi"]["mu"], digits=1),
                 cell(p["phi"]["sigma"], digits=1)] if p else [cell(None)] * 4)
        if truth:
            t = truth.get(n)
            row += [cell(t["N"]["mu"] if t else None, digits=3), cell(t["phi"]["mu"] if t else None, digits=2)]
        rows.append(row)
    return table(head, rows, id="table-vi")


def _routes(r: dict[str, Any]) -> str:
    paper = r.get("paper", {})
    head = ["predictor", "property", "samples", "full-scale error", "paper", "coverage (±σ)", "paper",
            "implied coverage"]
    rows = []
    for block in ("network", "oracle", "network_on_oracle_pairs"):
        b = r.get(block)
        if not b:
            continue
        for prop in ("N", "phi"):
            s = b[prop]
            rows.append([block.replace("_", " "), "φ" if prop == "phi" else "N",
                         cell(s["samples"], field=f"{block}.{prop}.samples"),
                         cell(s["full_scale_error"], field=f"{block}.{prop}.full_scale_error", digits=3),
                         cell(paper.get("full_scale_error", {}).get(prop), digits=3),
                         cell(s["coverage"], field=f"{block}.{prop}.coverage", digits=3),
                         cell(paper.get("coverage", {}).get(prop), digits=3),
                         cell(s.get("implied_coverage"), digits=3)])
    counts = table(["count", "value"], [[k, cell(v, field=f"counts.{k}")] for k, v in r["counts"].items()],
                   id="route-counts")
    defs = "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in r["definitions"].items())
    nominal = r.get("gaussian_nominal_coverage")
    note = (f"Look-ahead {r['lookahead_s']:g} s; a well-calibrated Gaussian covers {nominal:.3f}."
            if nominal is not None else f"Look-ahead {r['lookahead_s']:g} s.")
    return (f'{table(head, rows, id="routes")}<p class="note">{esc(note)}</p>'
            f'<div class="cols">{counts}<dl class="defs">{defs}</dl></div>')


def build_properties(section: Section, out: Path, params: Any, nav: list[tuple[str, str]]) -> None:
    src = section.source
    sdir = out / section.slug
    sdir.mkdir(parents=True, exist_ok=True)
    body = []
    props = routes = None
    pictures: list[tuple[str, list[tuple[str, str]]]] = []  # (folder shown, [(URL, name shown)])
    folder_names = Namer()
    for folder in _folders(src, section.problems):
        rel = folder.relative_to(src)
        if props is None and os.path.lexists(folder / "properties.json"):
            props = try_read_json(folder / "properties.json", "properties", section.problems, root=src)
        if routes is None and os.path.lexists(folder / "routes.json"):
            routes = try_read_json(folder / "routes.json", "routes", section.problems, root=src)
        parts = ("pictures",) + ((folder_names(rel.as_posix()),) if rel.parts else ())
        names = []
        for sub in ((), ("pictures",)):
            namer = Namer()
            for png in sorted(folder.joinpath(*sub).glob("*.png")):
                dst = (*parts, *sub, namer(png.stem, ".png"))
                if copy_input(png, src, sdir.joinpath(*dst), section.problems):
                    names.append((href(*dst), png.relative_to(folder).as_posix()))
        if names:
            pictures.append((str(rel) if rel.parts else folder.name, names))
    if props is not None:
        d = props.get("data", {})
        used = f" from {d['used_samples']:,} of {d['wheel_samples']:,} wheel samples" if (
            "used_samples" in d and "wheel_samples" in d) else ""
        body.append(f'<section><h2>Table VI: terrain properties per class</h2>{_table_vi(props)}'
                    f'<p class="note">Gaussian fits of the sinkage exponent N and the internal friction angle φ'
                    f"{esc(used)}; the paper's values are those of the CTEM class map.</p>")
        lc = props.get("label_check")
        if lc:
            body.append(f'<p class="note">Labels under the wheel agree with the true class on '
                        f'{(lc.get("agreement") or 0) * 100:.1f}% of {lc.get("samples", 0):,} samples.</p>')
        if d.get("skipped"):
            body.append(details("wheel samples skipped, by reason", table(
                ["reason", "samples"], [[k, cell(v)] for k, v in d["skipped"].items()], id="skipped")))
        body.append("</section>")
    if routes is not None:
        body.append(f"<section><h2>Routes: predicted properties of the ground ahead vs in-situ</h2>{_routes(routes)}"
                    "</section>")
    for name, names in pictures:
        figs = "".join(f'<figure><img src="{esc(url)}" alt="{esc(shown)}" loading="lazy"><figcaption>'
                       f"{esc(Path(shown).name)}</figcaption></figure>" for url, shown in names)
        body.append(f'<section><h2>Pictures: {esc(name)}</h2><div class="figs">{figs}</div></section>')
    if props is not None and props.get("estimator"):
        body.append("<section><h2>Estimator</h2>" + details("properties.json estimator", pre_json(props["estimator"]))
                    + "</section>")
    if section.problems:
        body.append(problems_section(section.problems))
    (sdir / "index.html").write_text(page(section.title, "\n".join(body), root="../", nav=nav,
                                          current=f"{section.slug}/index.html", subtitle=esc(section.shown)),
                                     encoding="utf-8")
    section.pages.insert(0, f"{section.slug}/index.html")
    section.summary = []
    if props is not None:
        section.summary.append(("classes fitted", esc(sum(c["source"] == "fit" for c in props["classes"]))))
    if routes is not None:
        net = routes["network"]
        section.summary.append(("route error N / φ", f"{net['N']['full_scale_error']:.3f} / "
                                                     f"{net['phi']['full_scale_error']:.3f}"))
    section.summary.append(("pictures", esc(sum(len(n) for _, n in pictures))))


__all__ = ["build_properties"]
