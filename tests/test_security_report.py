"""Reports opened by others (issue 30): ``ctem report`` over hostile inputs. Trial folders, class names, file
names, benchmark and dataset fields carry HTML, script, ``javascript:`` URLs, template braces and U+2028; the
inputs hold links out of the input, a FIFO, a PNG that declares 100000x100000 pixels, an SVG and paths with
``..``. The report must show the text as text (never as markup), run none of it in a browser (each payload
would set ``window.__pwned``), copy only regular files inside the inputs, write nothing outside OUT, carry the
Content Security Policy on every page and keep its viewer working. The browser tests use Debian's headless
Chromium as tests/test_report_browser.py does (skip locally without it, fail under CI)."""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import time
import zlib
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest
from PIL import Image
from report_fixtures import FRAMES, make_inputs

from ctem.cli.report import plain
from ctem.report import ReportParams, run_report
from ctem.report.html import CSP, esc, json_for_script
from ctem.report.safe import Namer, href

T_IMG = 'x"><img src=x onerror="window.__pwned=1">'
T_JS = "javascript:window.__pwned=2;{{7*7}}\u2028"
T_SVG = "<svg onload=window.__pwned=3>'&amp;"
TRIALS = (T_SVG, T_IMG, T_JS)  # in place of trial_000, trial_001, trial_002
CLASS_NAMES = [
    "</script><script>window.__pwned=4</script>",
    '"><img src=x onerror=window.__pwned=5>',
    "{{constructor.constructor('window.__pwned=6')()}}",
    "javascript:window.__pwned=7",
    "a\u2028b\u2029c</style><style>body{display:none}</style>",
    "<!--",
]
FIGURE = '"><img src=x onerror=window.__pwned=9>'
ANNOTATION = '"><img src=x onerror=window.__pwned=8>'
RUNS = ['"><img src=x onerror=window.__pwned=11>', "</script><script>window.__pwned=12</script>"]
NOTE = "<img src=x onerror=window.__pwned=14> toy budget"
STEM = "<svg/onload=window.__pwned=15>"
COLL = "<b onmouseover=window.__pwned=17>coll"  # the collection's own folder: its section's name and title
PAYLOADS = [*TRIALS, *CLASS_NAMES, FIGURE, ANNOTATION, *RUNS, NOTE, STEM, COLL]
SECRET = "SECRET-CONTENT-OUTSIDE-THE-INPUT-42"


def _png(path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), "RGB").save(path)


def _huge_png(path: Path) -> None:
    """A valid PNG header that declares 100000x100000 pixels (in 60 bytes)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))


def _snapshot(root: Path, skip: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for dirpath, dirs, files in os.walk(root):
        if Path(dirpath) == skip or skip in Path(dirpath).parents:
            continue
        for n in dirs + files:
            p = Path(dirpath) / n
            if p == skip:  # OUT's parent: the report is renamed into it
                continue
            st = p.lstat()
            out[str(p)] = (st.st_size, st.st_mtime_ns)
    return out


def make_hostile(root: Path, base: dict[str, Path]) -> dict[str, Path]:
    """Copies of the report fixtures made hostile; ``outside`` holds what no report may copy or show."""
    outside = root / "outside"
    _png(outside / "outside.png", 99)
    (outside / "secret.md").write_text(SECRET)
    inputs = root / "inputs"
    # the collection: hostile trial ids, class names, annotation and figure names; links out, a FIFO, a bomb
    coll = inputs / COLL
    shutil.copytree(base["collection"], coll)
    for i, name in enumerate(TRIALS):
        (coll / "trials" / f"trial_00{i}").rename(coll / "trials" / name)
    cmap = json.loads((coll / "classes.json").read_text())
    for c, name in zip(cmap["classes"], CLASS_NAMES, strict=False):
        c["name"] = name
    (coll / "classes.json").write_text(json.dumps(cmap))
    t = coll / "trials" / T_IMG
    _png(t / "annotations" / f"{ANNOTATION}.png", 1)
    _png(t / f"{FIGURE}.png", 2)
    (t / "leak.png").symlink_to(outside / "outside.png")
    os.mkfifo(coll / "fifo.png")
    _huge_png(coll / "huge.png")
    _png(coll / "javascript:window.__pwned=10.png", 3)
    shutil.copytree(coll / "trials" / T_JS, outside / "elsewhere_trial")
    (coll / "trials" / "linked").symlink_to(outside / "elsewhere_trial")
    # the benchmark: hostile run and class names, a note, pictures and a table that lead out of the folder
    bench = inputs / "bench"
    shutil.copytree(base["benchmark"], bench)
    b = json.loads((bench / "benchmark.json").read_text())
    for r, name in zip(b["runs"], RUNS, strict=True):
        r["name"] = name
    b["classes"] = CLASS_NAMES
    b["dataset"] = "javascript:window.__pwned=13"
    b["budget"]["note"] = NOTE
    _png(bench / f"{FIGURE}.png", 4)
    (bench / "evil.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg" onload="window.__pwned=16"/>')
    b["files"]["pictures"] = ["confusion_dabnet-lite.png", "../../outside/outside.png",
                              str(outside / "outside.png"), "evil.svg", f"{FIGURE}.png"]
    b["files"]["table"] = "../../outside/secret.md"
    (bench / "benchmark.json").write_text(json.dumps(b))
    # the dataset: hostile class names (the SVG chart), a hostile sample stem, a sample image outside
    ds = inputs / "ds"
    shutil.copytree(base["dataset"], ds)
    cmap = json.loads((ds / "classes.json").read_text())
    for c, name in zip(cmap["classes"], CLASS_NAMES, strict=False):
        c["name"] = name
    (ds / "classes.json").write_text(json.dumps(cmap))
    stats = json.loads((ds / "stats.json").read_text())
    stats["classes"] = CLASS_NAMES[:len(stats["classes"])]
    (ds / "stats.json").write_text(json.dumps(stats))
    splits = json.loads((ds / "splits.json").read_text())
    splits["samples"][0]["stem"] = STEM
    splits["samples"][1]["image"] = "../../outside/outside.png"
    (ds / "splits.json").write_text(json.dumps(splits))
    # the properties: a hostile class name, a folder that links out
    props = inputs / "props"
    shutil.copytree(base["properties"], props)
    pj = json.loads((props / "fit" / "properties.json").read_text())
    pj["classes"][0]["name"] = CLASS_NAMES[1]
    (props / "fit" / "properties.json").write_text(json.dumps(pj))
    shutil.copytree(props / "fit", outside / "props")
    _png(outside / "props" / "leak.png", 5)
    (props / "linked").symlink_to(outside / "props")
    return {"outside": outside, "collection": coll, "benchmark": bench, "dataset": ds, "properties": props}


@pytest.fixture(scope="module")
def built(tmp_path_factory, small_yard):
    base = make_inputs(tmp_path_factory, small_yard)
    root = tmp_path_factory.mktemp("hostile")
    inputs = make_hostile(root, base)
    out = root / "out" / "report"
    out.parent.mkdir()
    before = _snapshot(root, root / "out")
    result = run_report([inputs["collection"], inputs["dataset"], inputs["benchmark"], inputs["properties"]], out,
                        params=ReportParams(workers=1))
    return out, result, inputs, before, root


class _Markup(HTMLParser):
    """The tags and attributes of a page, the text of its elements."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_startendtag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


def markup(path: Path) -> _Markup:
    m = _Markup()
    m.feed(path.read_text(encoding="utf-8"))
    m.close()
    return m


# --- without a browser ----------------------------------------------------------------------------------------

def test_payloads_appear_only_escaped_on_every_page(built):
    out, result, _, _, _ = built
    pages = [out / p for p in result.pages]
    assert len(pages) == 1 + 4 + 3  # index, four sections, a page per trial: distinct names stayed distinct
    shown_as_text = set()
    for page in pages:
        raw = page.read_text(encoding="utf-8")
        for payload in PAYLOADS:
            special = [c for c in payload if c in "<>\"'&"]
            assert not special or payload not in raw, f"{page.name}: {payload!r} raw"
            if esc(payload) in raw:
                shown_as_text.add(payload)
        m = markup(page)
        text = "".join(m.text)
        shown_as_text |= {p for p in PAYLOADS if p in text}
        for tag, attrs in m.tags:
            assert tag not in ("iframe", "object", "embed", "base", "form", "style"), (page.name, tag)
            for name, value in attrs.items():
                assert not name.startswith("on"), (page.name, tag, name)
                if name in ("href", "src"):
                    assert urlparse(value or "").scheme in ("", "data"), (page.name, tag, value)
                assert name != "style", (page.name, tag, value)  # the CSP allows no inline style
            if tag == "script":
                assert attrs.get("type") == "application/json" or attrs.get("src", "").endswith("assets/report.js")
        metas = [a for t, a in m.tags if t == "meta" and a.get("http-equiv") == "Content-Security-Policy"]
        assert [a["content"] for a in metas] == [CSP], page.name
        assert [t for t, _ in m.tags[:4]] == ["html", "head", "meta", "meta"] and m.tags[3][1] is metas[0]
    # every payload is on some page, as text: the report shows what it was given, escaped
    assert shown_as_text >= {*TRIALS, *CLASS_NAMES, FIGURE, *RUNS, NOTE, STEM, COLL}


def test_the_viewer_data_is_inert_json(built):
    out, result, _, _, _ = built
    for page in result.pages[1:]:
        raw = (out / page).read_text(encoding="utf-8")
        found = re.findall(r'<script id="ctem-data" type="application/json">(.*?)</script>', raw, re.S)
        if not found:
            continue
        (text,) = found
        assert not set(text) & set("<>&\u2028\u2029"), page
        data = json.loads(text)
        assert data["trial"] in TRIALS  # the id as it is, for the script only, as data
        assert data["layers"]["color"]["dir"].split("/")[0] == Path(page).stem


def test_file_names_are_safe_and_nothing_outside_is_copied_or_written(built):
    out, result, inputs, before, root = built
    names = [p for p in out.rglob("*")]
    for p in names:
        assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", p.name), p.relative_to(out)
    trial_pages = sorted(Path(p).name for p in result.sections[0].pages[1:])
    assert len(set(n.casefold() for n in trial_pages)) == 3
    # nothing of outside/ reached the report: not its picture, not its text, not the linked trial
    leak = (inputs["outside"] / "outside.png").read_bytes()
    prop_leak = (inputs["outside"] / "props" / "leak.png").read_bytes()
    for p in names:
        if p.is_file():
            data = p.read_bytes()
            assert data != leak and data != prop_leak, p
            assert SECRET.encode() not in data, p
    assert not [p for p in names if p.suffix == ".svg"]
    # and nothing was written (or changed) outside OUT
    assert _snapshot(root, root / "out") == before
    assert sorted(p.name for p in (root / "out").iterdir()) == ["report"]


def test_what_was_refused_is_said(built):
    _, result, inputs, _, _ = built
    text = "\n".join(result.problems)
    coll, bench = inputs["collection"], inputs["benchmark"]
    assert f"{coll / 'trials' / T_IMG / 'leak.png'}: figure not copied: a link that leads outside the input" in text
    assert f"{coll / 'fifo.png'}" in text and "named pipe" in text
    assert "huge.png" in text and "100000x100000" in text
    assert f"{coll / 'trials' / 'linked'}: a link that leads outside the collection: trial not shown" in text
    assert f"{bench / 'evil.svg'}: listed in benchmark.json files.pictures but not a PNG or JPEG file" in text
    assert f"{bench / '../../outside/outside.png'}: picture not copied: a path that lies outside the input" in text
    assert "secret.md: table not copied: a path that lies outside the input" in text
    assert "leads outside the dataset" in text
    assert f"{inputs['properties'] / 'linked'}: a link that leads outside the input" in text
    assert ANNOTATION in text  # the annotation that is no frame name, named (escaped on the page)


def test_names_urls_and_json_helpers():
    n = Namer(reserved=("index", "index.html"))
    assert n("trial_000") == "trial_000" and n("trial_000") == "trial_000"
    a, b, c = n(T_IMG), n("Trial_000"), n("index")
    assert re.fullmatch(r"x-img-src-x-onerror-window-__pwned-1-[0-9a-f]{10}", a)
    assert b != "Trial_000" and b.casefold() != "trial_000" and c != "index"  # a file system may ignore case
    assert len({n(x) for x in ("a b", "a-b", "a_b", "a/b", "a\\b", "ab", "a\u2028b")}) == 7
    assert Namer()(T_IMG) == a  # the same name, the same file name
    assert n("CON") != "CON" and n(".hidden") != ".hidden" and n("x.") != "x."
    assert n("\udcff") == n("\udcff") and n("\udcff").isascii()
    assert href("javascript:alert(1)", 'x"y.png') == "javascript%3Aalert%281%29/x%22y.png"
    assert href("a", "b", fragment="f=3") == "a/b#f=3"
    text = json_for_script({"s": "</script><!--\u2028&'\"", "t": "\udcff"})
    assert not set(text) & set("<>&\u2028")
    assert json.loads(text) == {"s": "</script><!--\u2028&'\"", "t": "\udcff"}
    assert esc("\udcff<") == "\\udcff&lt;"
    assert plain("a\x1b]0;pwn\x07b\u2028c") == "a\\x1b]0;pwn\\x07b\\u2028c"


# --- in a browser ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    from test_report_browser import start_driver

    d = start_driver(tmp_path_factory)
    yield d
    d.quit()


def _title_of(path: Path) -> list[str]:
    """The text of the page's ``<title>`` as written (what ``document.title`` is unless a script changed it)."""
    class P(HTMLParser):
        def __init__(self):
            super().__init__(convert_charrefs=True)
            self.inside, self.text = False, []

        def handle_starttag(self, tag, attrs):
            self.inside = tag == "title" and not self.text  # the page's, not an SVG <title>

        def handle_endtag(self, tag):
            self.inside = False

        def handle_data(self, data):
            if self.inside:
                self.text.append(data)

    p = P()
    p.feed(path.read_text(encoding="utf-8"))
    return p.text


def open_page(driver, path: Path) -> list[dict]:
    driver.get(path.as_uri())
    driver.execute_script("return document.readyState")
    time.sleep(0.1)
    return driver.get_log("browser")


PWNED = "return [window.__pwned === undefined ? null : String(window.__pwned), document.title]"
DOM_CHECK = """
const bad = [];
for (const e of document.querySelectorAll('*')) {
  for (const a of e.attributes) {
    if (a.name.startsWith('on') || (a.name === 'style' && !e.closest('#stage'))) bad.push(e.tagName + ' ' + a.name);
  }
  if ((e.href && String(e.href.baseVal ?? e.href).startsWith('javascript:'))
      || (e.src && String(e.src).startsWith('javascript:'))) bad.push(e.tagName + ' javascript: URL');
}
const csp = Array.from(document.querySelectorAll('meta[http-equiv="Content-Security-Policy"]')).map(m => m.content);
return [bad, csp, document.scripts.length, Array.from(document.scripts).map(s => s.type || s.src)];
"""


def test_no_script_of_the_data_runs_on_any_page(driver, built):
    out, result, _, _, _ = built
    for page in result.pages:
        log = open_page(driver, out / page)
        pwned, title = driver.execute_script(PWNED)
        assert pwned is None, f"{page}: window.__pwned = {pwned}"
        declared = "".join(t for t in _title_of(out / page)).strip(" \t\n\r\f")
        assert title == re.sub(r"[ \t\n\r\f]+", " ", declared), f"{page}: title {title!r}"  # no script set it
        bad, csp, _, scripts = driver.execute_script(DOM_CHECK)
        assert not bad, f"{page}: {bad}"
        assert csp == [CSP], page
        assert all(s == "application/json" or s.endswith("/assets/report.js") for s in scripts), (page, scripts)
        # nothing was even blocked: no markup of the data reached the DOM to try
        assert not [e for e in log if "Content Security Policy" in e["message"]], f"{page}: {log}"
        severe = [e for e in log if e["level"] == "SEVERE"]
        assert not severe, f"{page}: {severe}"
    # the hostile names are on the pages as text
    open_page(driver, out / result.sections[0].pages[0])
    body = driver.find_element("tag name", "body").text
    assert T_IMG in body and CLASS_NAMES[0] in body and CLASS_NAMES[1] in body


def test_the_viewer_still_works_on_a_hostile_trial(driver, built):
    from selenium.webdriver import ActionChains
    from selenium.webdriver.common.keys import Keys

    out, result, _, _, _ = built
    page = next(p for p in result.sections[0].pages[1:] if Path(p).stem.startswith("x-img"))
    open_page(driver, out / page)
    assert driver.find_element("css selector", "h1").text == T_IMG
    stage = driver.find_element("id", "stage")
    assert stage.get_attribute("data-frame") == "0"
    assert driver.execute_script("return getComputedStyle(arguments[0]).aspectRatio", stage) != "auto"
    thumb = driver.find_element("css selector", '#strip a.thumb[data-frame="5"]')
    driver.execute_script("arguments[0].scrollIntoView({inline: 'center', block: 'nearest'})", thumb)
    thumb.click()
    assert stage.get_attribute("data-frame") == "5"
    colour = driver.find_element("css selector", '#stage img[data-layer="color"]')
    assert unquote(urlparse(colour.get_attribute("src")).path).endswith(f"{Path(page).stem}/color/000005.jpg")
    for _ in range(100):
        if driver.execute_script("return Array.from(document.querySelectorAll('#stage img.on'))"
                                 ".every(i => i.complete && i.naturalWidth > 0)"):
            break
        time.sleep(0.05)
    else:
        raise AssertionError("the frame's pictures did not load")
    assert stage.get_attribute("data-layers") == "color label"
    driver.find_element("css selector", '#toggles input[data-layer="label"]').click()
    assert stage.get_attribute("data-layers") == "color"
    driver.find_element("tag name", "body").send_keys(Keys.ARROW_RIGHT)
    assert stage.get_attribute("data-frame") == "6"
    svg = driver.find_element("id", "timeline")
    ActionChains(driver).move_to_element_with_offset(svg, svg.size["width"] // 2 - 12, 0).click().perform()
    assert stage.get_attribute("data-frame") == str(FRAMES - 1)
    legend = driver.find_element("css selector", ".legend.classes").text
    assert CLASS_NAMES[0] in legend and CLASS_NAMES[3] in legend
    assert driver.execute_script(PWNED)[0] is None


def test_the_policy_itself_blocks_what_escaping_would_miss(driver, built):
    """Defence in depth: markup injected into a written page (as a bug in the escaping would) does not run."""
    out, result, _, _, _ = built
    page = out / result.sections[0].pages[1]
    injected = ('<script>window.__pwned="inline"</script>'
                '<img src="nowhere.png" onerror="window.__pwned=\'handler\'">'
                '<a id="jsl" href="javascript:void(window.__pwned=\'url\')">x</a>'
                '<p id="styled" style="color: rgb(1, 2, 3)">styled</p>'
                '<img id="remote" src="https://example.invalid/x.png">')
    bad = page.with_name("zz-injected.html")
    bad.write_text(page.read_text(encoding="utf-8").replace("<body>\n", "<body>\n" + injected, 1), encoding="utf-8")
    try:
        log = open_page(driver, bad)
        assert driver.execute_script(PWNED)[0] is None
        assert driver.execute_script("return getComputedStyle(document.getElementById('styled')).color") \
            != "rgb(1, 2, 3)"
        assert driver.execute_script("return document.getElementById('remote').naturalWidth") == 0
        # the page's own script still ran
        assert driver.find_element("id", "stage").get_attribute("data-frame") == "0"
        driver.find_element("id", "jsl").click()
        time.sleep(0.1)
        log += driver.get_log("browser")
        assert driver.execute_script(PWNED)[0] is None
        blocked = [e["message"] for e in log if "Content Security Policy" in e["message"]]
        assert len(blocked) >= 4, log  # the policy is what stopped them
    finally:
        bad.unlink()
