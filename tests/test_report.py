"""`ctem report` without a browser: what it recognises, what it writes, that its numbers are those of the JSON
files (read here independently), that it says what is missing, refuses bad input and is deterministic.
The browser tests are in test_report_browser.py."""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest
from PIL import Image
from report_fixtures import FRAMES, make_inputs

from ctem.cli import main
from ctem.errors import CtemError
from ctem.report import ReportParams, discover, run_report
from ctem.report.collection import sample_frames
from ctem.stage import ParamError


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, small_yard):
    return make_inputs(tmp_path_factory, small_yard)


@pytest.fixture(scope="module")
def built(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "report"
    result = run_report([inputs["collection"], inputs["dataset"], inputs["benchmark"], inputs["properties"]], out,
                        params=ReportParams(workers=2))
    return out, result


class _Refs(HTMLParser):
    """Every src/href of a page, the data script and the data-field cells (field -> text, value)."""

    def __init__(self):
        super().__init__()
        self.refs: list[str] = []
        self.fields: dict[str, tuple[str, object]] = {}
        self._field: tuple[str, object] | None = None
        self._text: list[str] = []
        self._in_data = False
        self.data = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k in ("src", "href"):
            if a.get(k):
                self.refs.append(a[k])
        if "data-field" in a:
            self._field = (a["data-field"], json.loads(a["data-value"]) if "data-value" in a else None)
            self._text = []
        if tag == "script" and a.get("id") == "ctem-data":
            self._in_data = True
            self._text = []

    def handle_data(self, data):
        if self._field is not None or self._in_data:
            self._text.append(data)

    def handle_endtag(self, tag):
        if self._field is not None and tag in ("td", "th"):
            self.fields[self._field[0]] = ("".join(self._text).strip(), self._field[1])
            self._field = None
        if self._in_data and tag == "script":
            self.data = json.loads("".join(self._text))
            self._in_data = False


def parse(path: Path) -> _Refs:
    p = _Refs()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def number(text: str) -> float:
    return float(text.replace("\u2009", "").replace("%", "").replace(",", "").strip())


# --- what a folder is ------------------------------------------------------------------------------------------

def test_each_input_is_recognised_by_its_files(inputs, tmp_path):
    assert {k: discover(p).kind for k, p in inputs.items()} == {
        "collection": "collection", "dataset": "dataset", "benchmark": "benchmark", "properties": "properties"}
    assert discover(inputs["properties"] / "fit").kind == "properties"
    (tmp_path / "stuff").mkdir()
    with pytest.raises(CtemError) as e:
        discover(tmp_path / "stuff")
    msg = str(e.value)
    assert "\n" not in msg and "not a collection" in msg and "benchmark.json" in msg
    shutil.copytree(inputs["benchmark"], tmp_path / "holder" / "bench")
    with pytest.raises(CtemError, match=r"it holds bench \(benchmark\): pass those"):
        discover(tmp_path / "holder")
    with pytest.raises(CtemError, match="no such folder"):
        discover(tmp_path / "nothing")


def test_cli_refuses_bad_input_with_one_line(inputs, tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    assert main(["report", str(tmp_path / "junk"), str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "error:" in err and "not a collection" in err
    assert not (tmp_path / "out").exists()
    assert main(["report", str(tmp_path / "out")]) == 1  # no input
    assert "at least one input folder" in capsys.readouterr().err
    assert main(["report", str(inputs["benchmark"]), "--max-frames", "0", str(tmp_path / "out")]) == 1
    assert "--max-frames must be >= 1, got 0" in capsys.readouterr().err
    assert main(["report", str(inputs["benchmark"]), "--thumb-width", "nan", str(tmp_path / "out")]) != 0
    # the report folder may not be (or hold) one of its inputs: --overwrite would delete it
    with pytest.raises(CtemError, match="would replace its own input"):
        run_report([inputs["benchmark"]], inputs["benchmark"], overwrite=True)
    with pytest.raises(CtemError, match="would replace its own input"):
        run_report([inputs["benchmark"]], inputs["benchmark"].parent, overwrite=True)
    with pytest.raises(ParamError, match="max_frames must be >= 1"):
        ReportParams(max_frames=0)


def test_existing_out_is_refused_without_overwrite(inputs, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["-q", "report", str(inputs["benchmark"]), str(out)]) == 0
    first = (out / "index.html").read_bytes()
    assert main(["report", str(inputs["benchmark"]), str(out)]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    assert (out / "index.html").read_bytes() == first
    assert main(["-q", "report", str(inputs["benchmark"]), str(inputs["properties"]), str(out), "--overwrite"]) == 0
    assert (out / "properties-properties" / "index.html").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


# --- what it writes ------------------------------------------------------------------------------------------

def test_cli_prints_the_index_last_and_writes_every_page(inputs, tmp_path, capsys):
    out = tmp_path / "r"
    args = ["report", str(inputs["collection"]), str(inputs["dataset"]), str(inputs["benchmark"]),
            str(inputs["properties"]), str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines()[-1] == str(out / "index.html")
    for page in ["index.html", "collection-yard/index.html", "dataset-dataset/index.html",
                 "benchmark-benchmark/index.html", "properties-properties/index.html"] + [
                     f"collection-yard/trial_00{i}.html" for i in range(3)]:
        assert (out / page).is_file(), page
    assert (out / "assets" / "report.css").is_file() and (out / "assets" / "report.js").is_file()


def test_every_reference_is_a_local_file_and_nothing_is_fetched(built):
    out, result = built
    assert result.pages[0] == "index.html" and len(result.pages) == 1 + 4 + 3
    for page in result.pages:
        refs = parse(out / page)
        for ref in refs.refs:
            u = urlparse(ref)
            assert u.scheme in ("", "data"), f"{page}: {ref} leaves the folder"
            if u.scheme == "data" or not u.path:
                continue
            assert (out / page).parent.joinpath(unquote(u.path)).resolve().is_file(), f"{page}: {ref} missing"
        if refs.data is not None:  # the viewer's pictures, loaded when a frame is opened
            d = refs.data
            for layer in d["layers"].values():
                for f in layer["frames"]:
                    assert (out / page).parent.joinpath(f"{layer['dir']}/{f:06d}.{layer['ext']}").is_file()
    for f in out.rglob("*"):
        if f.suffix in (".html", ".css", ".js"):
            text = f.read_text(encoding="utf-8")
            assert not re.search(r"(src|href)=\"(https?:)?//", text), f
            assert "@import" not in text and "url(http" not in text, f


def test_trial_numbers_are_those_of_the_json_files(built, inputs):
    out, _ = built
    trial = inputs["collection"] / "trials" / "trial_000"
    prop = json.loads((trial / "propagation.json").read_text())
    part = json.loads((trial / "partial.json").read_text())
    fields = parse(out / "collection-yard" / "trial_000.html").fields
    for key, value in prop["summary"].items():
        text, shown = fields[f"propagation.summary.{key}"]
        assert shown == value
        assert number(text) == pytest.approx(value, abs=5e-5)
    assert number(fields["partial.summary.shapes"][0]) == part["summary"]["shapes"]
    for key in ("mean", "min", "max"):
        assert number(fields[f"partial.summary.coverage.{key}"][0]) == pytest.approx(
            part["summary"]["coverage"][key], abs=5e-5)
    for cid, pixels in part["summary"]["class_pixels"].items():
        assert number(fields[f"partial.summary.class_pixels.{cid}"][0]) == pixels
    overview = parse(out / "collection-yard" / "index.html").fields
    assert number(overview["trial_000.frames"][0]) == FRAMES
    assert number(overview["trial_000.mean_coverage"][0]) == pytest.approx(prop["summary"]["mean_coverage"],
                                                                              abs=5e-4)


def test_timeline_series_are_the_per_frame_numbers(built, inputs):
    """Coverage, confidence and contested share per frame from propagation.json, doubt from review.json, the
    accuracy against the ground truth computed here from the PNGs."""
    out, _ = built
    trial = inputs["collection"] / "trials" / "trial_000"
    prop = json.loads((trial / "propagation.json").read_text())
    review = json.loads((trial / "review.json").read_text())
    page = out / "collection-yard" / "trial_000.html"
    d = parse(page).data
    assert d["frames"] == list(range(FRAMES)) and d["shown"] == list(range(FRAMES))
    assert d["keys"] == prop["key_frames"] == list(range(0, FRAMES, 4))
    for fr in prop["frames"]:
        i = fr["frame"]
        assert d["series"]["coverage"][i] == fr["coverage"]
        assert d["series"]["confidence"][i] == fr["mean_confidence"]
        assert d["series"]["contested"][i] == fr["contested"]
    assert d["series"]["doubt"] == [r["doubt"] for r in review["frames"]]
    assert 'data-series="doubt"' in page.read_text()
    assert "doubt" not in parse(out / "collection-yard" / "trial_001.html").data["series"]
    for f in (1, 6):
        label = np.asarray(Image.open(trial / "labels" / f"{f:06d}.png"))
        truth = np.asarray(Image.open(trial / "ground_truth" / f"{f:06d}.png"))
        both = (label != 255) & (truth != 255)
        assert d["series"]["accuracy"][f] == pytest.approx(float((label == truth)[both].mean()), abs=1e-12)


def test_dataset_benchmark_and_properties_numbers(built, inputs):
    out, _ = built
    stats = json.loads((inputs["dataset"] / "stats.json").read_text())
    fields = parse(out / "dataset-dataset" / "index.html").fields
    for split, st in stats["splits"].items():
        assert number(fields[f"{split}.images"][0]) == st["images"]
        assert number(fields[f"{split}.labelled_pixels"][0]) == st["labelled_pixels"]
        for k, p in enumerate(st["class_proportions"]):
            assert number(fields[f"{split}.p.{k}"][0]) == pytest.approx(100 * p, abs=5e-3)
    html = (out / "dataset-dataset" / "index.html").read_text()
    assert "validate: the dataset is valid" in html
    assert len(list((out / "dataset-dataset" / "samples").rglob("*.jpg"))) == sum(
        min(12, st["images"]) for st in stats["splits"].values())
    bench = json.loads((inputs["benchmark"] / "benchmark.json").read_text())
    page = out / "benchmark-benchmark" / "index.html"
    fields = parse(page).fields
    for r in bench["runs"]:
        assert number(fields[f"{r['name']}.miou"][0]) == pytest.approx(100 * r["miou"], abs=5e-3)
        for k, v in enumerate(r["iou"]):
            assert number(fields[f"{r['name']}.iou.{k}"][0]) == pytest.approx(100 * v, abs=0.05)
        for i, row in enumerate(r["confusion"]):
            for j, v in enumerate(row):
                assert number(fields[f"{r['name']}.confusion.{i}.{j}"][0]) == v
    assert "Toy budget (2 epoch(s) at 45x80 on cpu)" in page.read_text()
    props = json.loads((inputs["properties"] / "fit" / "properties.json").read_text())
    routes = json.loads((inputs["properties"] / "routes" / "routes.json").read_text())
    fields = parse(out / "properties-properties" / "index.html").fields
    for c in props["classes"]:
        assert number(fields[f"{c['name']}.N.mu"][0]) == pytest.approx(c["N"]["mu"], abs=5e-4)
        assert number(fields[f"{c['name']}.phi.sigma"][0]) == pytest.approx(c["phi"]["sigma"], abs=5e-3)
    assert number(fields["network.N.full_scale_error"][0]) == pytest.approx(
        routes["network"]["N"]["full_scale_error"], abs=5e-4)
    pics = {p.name for p in (out / "properties-properties" / "pictures").rglob("*.png")}
    assert pics == {"histograms.png", "route_trial_000.png", "trial_000_000000.png"}


def test_half_missing_labels_are_reported_not_fatal(inputs, tmp_path):
    coll = tmp_path / "coll"
    shutil.copytree(inputs["collection"], coll)
    t0, t1 = coll / "trials" / "trial_000", coll / "trials" / "trial_001"
    gone = [1, 2, 3, 5, 7, 9]
    for f in gone:
        (t0 / "labels" / f"{f:06d}.png").unlink()
        (t0 / "confidence" / f"{f:06d}.png").unlink()
    shutil.rmtree(t1 / "partial")
    (t1 / "partial.json").unlink()
    (coll / "trials" / "trial_002" / "propagation.json").write_text("{not json")
    result = run_report([coll], tmp_path / "r", params=ReportParams(workers=1))
    text = "\n".join(result.problems)
    assert f"trial_000: labels/: 6 of {FRAMES} frames lack a propagated label (000001-000003, 000005, 000007, " \
           "000009)" in text
    assert "trial_000: confidence/: 6 of 12 frames lack a confidence map" in text
    assert "trial_001: no partial/ folder (other trials have one): every frame lacks a partial label" in text
    assert "propagation.json: not valid JSON" in text
    page = (tmp_path / "r" / "collection-coll" / "trial_000.html").read_text()
    assert "6 of 12 frames lack a propagated label" in page
    d = parse(tmp_path / "r" / "collection-coll" / "trial_000.html").data
    assert d["missing"]["labels"] == gone
    assert sorted(set(range(FRAMES)) - set(d["layers"]["label"]["frames"])) == gone
    assert "coverage" not in parse(tmp_path / "r" / "collection-coll" / "trial_002.html").data["series"]
    index = (tmp_path / "r" / "index.html").read_text()
    assert "problem(s)" in index


def test_max_frames_samples_long_trials_evenly(inputs, tmp_path):
    assert sample_frames(list(range(2000)), 5) == [0, 500, 1000, 1499, 1999]
    assert sample_frames(list(range(7)), 10) == list(range(7))
    result = run_report([inputs["collection"]], tmp_path / "r", params=ReportParams(max_frames=4, workers=1))
    d = parse(tmp_path / "r" / "collection-yard" / "trial_001.html").data
    assert d["shown"] == [0, 4, 7, 11] and len(d["frames"]) == FRAMES
    assert len(list((tmp_path / "r" / "collection-yard" / "trial_001" / "thumb").iterdir())) == 4
    assert result.sections[0].frames == 3 * FRAMES and result.sections[0].frames_shown == 12


def test_same_inputs_same_bytes(inputs, tmp_path):
    paths = [inputs["collection"], inputs["benchmark"]]
    a = run_report(paths, tmp_path / "a", params=ReportParams(max_frames=3, workers=2))
    b = run_report(paths, tmp_path / "b", params=ReportParams(max_frames=3, workers=1))
    files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert files_a == files_b
    for f in files_a:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert a.to_json() == b.to_json()
