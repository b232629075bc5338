"""`ctem report` in a real browser: Debian's headless Chromium driven by Selenium through the system
chromedriver (nothing downloads a browser). Without Chromium these tests skip, saying why; under CI (``CI``
set) they fail instead. A screenshot of each page kind goes to the test's temporary folder."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
from report_fixtures import FRAMES, make_inputs

from ctem.report import ReportParams, run_report

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1280,1000", "--hide-scrollbars")


def _browser() -> tuple[str, str] | str:
    """(chromium, chromedriver) paths, or why there are none."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    chromium = next((p for p in (shutil.which(c) for c in CHROMIUM) if p), None)
    driver = shutil.which("chromedriver") or ("/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver")
                                              else None)
    if chromium is None or driver is None:
        return "no chromium/chromedriver (apt-get install chromium chromium-driver)"
    return chromium, driver


def start_driver(tmp_path_factory):
    """Headless Chromium under selenium, with its browser log (skipped locally, failed under CI, without one)."""
    found = _browser()
    if isinstance(found, str):
        if os.environ.get("CI"):
            pytest.fail(f"browser tests must run under CI: {found}")
        pytest.skip(found)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium, chromedriver = found
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(chromedriver), options=opts)
    d.set_page_load_timeout(30)
    return d


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    d = start_driver(tmp_path_factory)
    yield d
    d.quit()


@pytest.fixture(scope="module")
def report(tmp_path_factory, small_yard):
    inputs = make_inputs(tmp_path_factory, small_yard)
    out = tmp_path_factory.mktemp("browser") / "report"
    result = run_report([inputs["collection"], inputs["dataset"], inputs["benchmark"], inputs["properties"]], out,
                        params=ReportParams(workers=2))
    return out, result, inputs


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    return tmp_path_factory.mktemp("screenshots")


def open_page(driver, path: Path) -> list[dict]:
    """Load ``path``; the browser log of the load (console messages, failed loads)."""
    driver.get(path.as_uri())
    driver.execute_script("return document.readyState")
    time.sleep(0.1)
    return driver.get_log("browser")


def frame_of(driver) -> int:
    return int(driver.find_element("id", "stage").get_attribute("data-frame"))


def wait_images(driver, selector: str) -> None:
    script = ("return Array.from(document.querySelectorAll(arguments[0])).every(i => i.complete && "
              "i.naturalWidth > 0)")
    for _ in range(100):
        if driver.execute_script(script, selector):
            return
        time.sleep(0.05)
    raise AssertionError(f"images {selector} did not load")


def number(text: str) -> float:
    return float(text.replace("\u2009", "").replace("%", "").strip())


def test_every_page_loads_without_console_errors(driver, report, shots):
    out, result, _ = report
    kinds = {}
    for page in result.pages:
        log = open_page(driver, out / page)
        bad = [e for e in log if e["level"] in ("SEVERE", "WARNING")]
        assert not bad, f"{page}: {bad}"
        eager = driver.execute_script(
            "return Array.from(document.images).filter(i => i.loading !== 'lazy' && i.getAttribute('src'))"
            ".map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0])")
        assert all(ok for _, ok in eager), f"{page}: {eager}"
        assert driver.find_element("css selector", "h1").text
        kind = "index" if page == "index.html" else ("trial" if "trial_" in page else page.split("-")[0])
        kinds.setdefault(kind, page)
    for kind, page in kinds.items():  # a screenshot of each page kind, the whole page
        open_page(driver, out / page)
        if kind == "trial":
            wait_images(driver, "#stage img.on")
        height = driver.execute_script("return document.documentElement.scrollHeight")
        driver.set_window_size(1280, min(4000, height + 40))
        time.sleep(0.2)
        assert driver.save_screenshot(str(shots / f"{kind}.png"))
        driver.set_window_size(1280, 1000)
    assert set(kinds) == {"index", "collection", "trial", "dataset", "benchmark", "properties"}
    print(f"screenshots in {shots}")


def test_every_image_referenced_exists(driver, report):
    out, result, _ = report
    for page in result.pages:
        open_page(driver, out / page)
        urls = driver.execute_script(
            "return Array.from(document.querySelectorAll('img[src], a[href], link[href], script[src]'))"
            ".map(e => e.src || e.href).concat(window.CTEM.references().map(u => new URL(u, location.href).href))")
        assert urls
        for url in urls:
            u = urlparse(url)
            if u.scheme == "data":
                continue
            assert u.scheme == "file", f"{page}: {url} is not a local file"
            assert Path(unquote(u.path)).is_file(), f"{page}: {url} does not exist"


def test_clicking_a_thumbnail_shows_that_frame(driver, report):
    out, _, _ = report
    open_page(driver, out / "collection-yard" / "trial_000.html")
    assert frame_of(driver) == 0
    thumb = driver.find_element("css selector", '#strip a.thumb[data-frame="5"]')
    driver.execute_script("arguments[0].scrollIntoView({inline: 'center', block: 'nearest'})", thumb)
    thumb.click()
    assert frame_of(driver) == 5
    assert "frame 000005" in driver.find_element("id", "frame-title").text
    colour = driver.find_element("css selector", '#stage img[data-layer="color"]')
    assert colour.get_attribute("src").endswith("trial_000/color/000005.jpg")
    assert "current" in thumb.get_attribute("class")
    wait_images(driver, "#stage img.on")
    # a click on the timeline opens the frame under the pointer (the last one at the right end)
    svg = driver.find_element("id", "timeline")
    from selenium.webdriver import ActionChains

    ActionChains(driver).move_to_element_with_offset(svg, svg.size["width"] // 2 - 12, 0).click().perform()
    assert frame_of(driver) == FRAMES - 1


def test_overlay_toggle_changes_the_picture(driver, report):
    out, _, _ = report
    open_page(driver, out / "collection-yard" / "trial_000.html")
    stage = driver.find_element("id", "stage")
    wait_images(driver, "#stage img.on")
    assert stage.get_attribute("data-layers") == "color label"
    before = stage.screenshot_as_png
    driver.find_element("css selector", '#toggles input[data-layer="label"]').click()
    assert stage.get_attribute("data-layers") == "color"
    time.sleep(0.1)
    without = stage.screenshot_as_png
    assert without != before
    driver.find_element("css selector", '#toggles input[data-layer="error"]').click()
    wait_images(driver, "#stage img.on")
    assert stage.get_attribute("data-layers") == "color error"
    driver.find_element("css selector", '#toggles input[data-layer="label"]').click()
    wait_images(driver, "#stage img.on")
    time.sleep(0.1)
    assert stage.get_attribute("data-layers") == "color label error"


def test_arrow_keys_step_through_the_frames(driver, report):
    from selenium.webdriver.common.keys import Keys

    out, _, _ = report
    open_page(driver, out / "collection-yard" / "trial_001.html")
    body = driver.find_element("tag name", "body")
    assert frame_of(driver) == 0
    body.send_keys(Keys.ARROW_RIGHT)
    assert frame_of(driver) == 1
    body.send_keys(Keys.ARROW_RIGHT, Keys.ARROW_RIGHT)
    assert frame_of(driver) == 3
    assert "frame 000003" in driver.find_element("id", "frame-title").text
    body.send_keys(Keys.ARROW_LEFT)
    assert frame_of(driver) == 2
    assert driver.find_element("css selector", '#stage img[data-layer="color"]').get_attribute("src").endswith(
        "trial_001/color/000002.jpg")


def test_numbers_on_the_pages_equal_the_json_files(driver, report):
    out, _, inputs = report
    trial = inputs["collection"] / "trials" / "trial_000"
    prop = json.loads((trial / "propagation.json").read_text())
    part = json.loads((trial / "partial.json").read_text())
    open_page(driver, out / "collection-yard" / "trial_000.html")

    def field(name):
        return number(driver.find_element("css selector", f'[data-field="{name}"]').text)

    for key, value in prop["summary"].items():
        assert field(f"propagation.summary.{key}") == pytest.approx(value, abs=5e-5), key
    assert field("partial.summary.coverage.mean") == pytest.approx(part["summary"]["coverage"]["mean"], abs=5e-5)
    assert field("partial.summary.shapes") == part["summary"]["shapes"]
    # the frame's own numbers, as the viewer shows them
    driver.find_element("css selector", '#strip a.thumb[data-frame="6"]').click()
    info = driver.find_element("id", "frame-info").text
    fr = next(f for f in prop["frames"] if f["frame"] == 6)
    assert f"coverage {fr['coverage']:.3f}" in info and f"confidence {fr['mean_confidence']:.3f}" in info

    stats = json.loads((inputs["dataset"] / "stats.json").read_text())
    open_page(driver, out / "dataset-dataset" / "index.html")
    for split, st in stats["splits"].items():
        assert field(f"{split}.images") == st["images"]
        assert field(f"{split}.labelled_pixels") == st["labelled_pixels"]
    assert "valid" in driver.find_element("id", "verdict").text

    bench = json.loads((inputs["benchmark"] / "benchmark.json").read_text())
    open_page(driver, out / "benchmark-benchmark" / "index.html")
    for r in bench["runs"]:
        assert field(f"{r['name']}.miou") == pytest.approx(100 * r["miou"], abs=5e-3)
    assert "Toy budget" in driver.find_element("id", "budget-note").text

    props = json.loads((inputs["properties"] / "fit" / "properties.json").read_text())
    open_page(driver, out / "properties-properties" / "index.html")
    for c in props["classes"]:
        assert field(f"{c['name']}.N.mu") == pytest.approx(c["N"]["mu"], abs=5e-4)
