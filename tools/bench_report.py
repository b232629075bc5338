"""Benchmark of ``ctem report`` on a long trial: build time, size on disk per 1,000 frames and how long the
trial page takes to open in headless Chromium (the target: under 2 s for a 2,000-frame trial).

The collection is faked cheaply: one trial of N small frames (a drifting texture, labels, confidence and
partial labels as PNGs, a propagation.json and partial.json that follow their schemas, a review.json), written
without rendering or propagating anything. Rows: every frame shown (--max-frames N) and the default
sampling. Page load: a fresh headless Chromium per row, ``driver.get`` to the load event (Navigation Timing's
``loadEventEnd``), median of 3 loads after a first (cold) one.

    python tools/bench_report.py [--frames 2000] [--height 90] [--width 160]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ctem.io.classes import default_ctem
from ctem.io.labels import write_label
from ctem.io.layout import frame_name
from ctem.io.recording import CameraInfo, RecordingWriter
from ctem.io.schema import write_json
from ctem.report import ReportParams, run_report


def fake_collection(root: Path, n: int, h: int, w: int, seed: int = 0) -> Path:
    """A collection of one trial of ``n`` frames (see the module's docstring)."""
    rng = np.random.default_rng(seed)
    default_ctem().save(root / "classes.json")
    tdir = root / "trials" / "trial_000"
    world_w = w + n
    texture = rng.integers(0, 255, (h, world_w, 3), dtype=np.uint8)
    region = (np.arange(world_w) // 37) % 6
    labels_w = np.repeat(region[None].astype(np.uint8), h, axis=0)
    colour_w = (0.6 * default_ctem().colors()[labels_w] + 0.4 * texture).astype(np.uint8)
    info = CameraInfo(K=np.array([[50.0, 0, (w - 1) / 2], [0, 50.0, (h - 1) / 2], [0, 0, 1]]), width=w, height=h)
    stamps = np.arange(n) * 0.2
    m_stamps = np.arange(-0.5, stamps[-1] + 0.5, 0.05)
    poses = np.zeros((len(m_stamps), 7))
    poses[:, 0] = m_stamps * 0.1
    poses[:, 6] = 1.0
    keys = list(range(0, n, 10))
    frames, pframes = [], []
    with RecordingWriter(tdir / "recording.h5", "trial_000", info, source="tools/bench_report.py") as wr:
        wr.set_mocap(m_stamps, poses)
        for i in range(n):
            label = np.ascontiguousarray(labels_w[:, i:i + w])
            depth = np.full((h, w), 1500, np.uint16) + np.arange(h, dtype=np.uint16)[:, None] * 10
            wr.add_frame(np.ascontiguousarray(colour_w[:, i:i + w]), depth, float(stamps[i]))
            cov = 0.9 + 0.1 * np.cos(i / 50.0)
            lab = label.copy()
            lab[:, int(w * cov):] = 255
            write_label(tdir / "labels" / f"{frame_name(i)}.png", lab, compress_level=1)
            write_label(tdir / "confidence" / f"{frame_name(i)}.png",
                        np.full((h, w), int(200 + 50 * np.sin(i / 30.0)), np.uint8), compress_level=1)
            part = np.full_like(label, 255)
            part[h // 4:h // 2, w // 4:w // 2] = label[h // 4:h // 2, w // 4:w // 2]
            write_label(tdir / "partial" / f"{frame_name(i)}.png", part, compress_level=1)
            write_label(tdir / "ground_truth" / f"{frame_name(i)}.png", label, compress_level=1)
            if i in keys:
                write_label(tdir / "annotations" / f"{frame_name(i)}.png", label, compress_level=1)
            near = [k for k in keys if abs(k - i) <= 20][:2]
            frames.append({"frame": i, "is_key": i in keys, "keys": [i] if i in keys else near,
                           "coverage": float(cov), "contested": float(0.02 * abs(np.sin(i / 7.0))), "filled": 0.0,
                           "mean_confidence": float((200 + 50 * np.sin(i / 30.0)) / 255)})
            covp = float((part != 255).mean())
            pframes.append({"frame": i, "coverage": covp, "target_coverage": covp, "definitive_fraction": 0.9,
                            "below_coverage": False, "classes": {}, "shapes": []})
    targets = [f for f in frames if not f["is_key"]]
    write_json(tdir / "propagation.json", {
        "version": 1, "trial": "trial_000", "ctem_version": "bench",
        "parameters": {"window": 20, "max_keys": 2, "depth_tol": 0.03, "fill": "none", "time_offset": 0.0,
                       "time_offset_source": "recording", "pose_smoothing": 0.2},
        "key_frames": keys, "num_frames": n,
        "summary": {"frames": n, "key_frames": len(keys), "targets": len(targets), "targets_without_keys": 0,
                    "mean_coverage": float(np.mean([f["coverage"] for f in targets])),
                    "min_coverage": float(np.min([f["coverage"] for f in targets])),
                    "mean_contested": float(np.mean([f["contested"] for f in targets])),
                    "mean_confidence": float(np.mean([f["mean_confidence"] for f in targets]))},
        "frames": frames}, "propagation")
    covs = [f["coverage"] for f in pframes]
    write_json(tdir / "partial.json", {
        "version": 1, "trial": "trial_000", "source": "labels", "ignore_index": 255,
        "params": {"coverage": [0.05, 0.3], "margin": 8, "shapes": ["polygon"], "per_class": True, "seed": 0,
                   "confidence_threshold": None},
        "summary": {"frames": n, "frames_without_definitive_area": 0, "frames_below_coverage": 0,
                    "coverage": {"mean": float(np.mean(covs)), "min": float(np.min(covs)), "max": float(np.max(covs))},
                    "shapes": 0, "class_pixels": {}, "class_frames": {}},
        "shape_stats": {}, "frames": pframes}, "partial")
    (tdir / "review.json").write_text(json.dumps(
        {"frames": [{"frame": i, "doubt": float(abs(np.sin(i / 13.0)))} for i in range(n)]}))
    return root


def page_load_seconds(page: Path, repeats: int = 3) -> tuple[float, float]:
    """(cold, median warm) seconds from navigation start to the load event in a fresh headless Chromium."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1280,1000"):
        opts.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="bench-chromium-")
    opts.add_argument(f"--user-data-dir={profile}")
    d = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"), options=opts)
    script = ("const t = performance.getEntriesByType('navigation')[0]; return t.loadEventEnd / 1000;")
    try:
        times = []
        for _ in range(repeats + 1):
            d.get("about:blank")
            d.get(page.as_uri())
            times.append(float(d.execute_script(script)))
        return times[0], statistics.median(times[1:])
    finally:
        d.quit()
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--height", type=int, default=90)
    ap.add_argument("--width", type=int, default=160)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        t0 = time.perf_counter()
        coll = fake_collection(Path(tmp) / "coll", args.frames, args.height, args.width)
        print(f"fake collection: {args.frames} frames at {args.width}x{args.height} in "
              f"{time.perf_counter() - t0:.1f} s")
        rows = []
        for label, max_frames in ((f"--max-frames {args.frames}", args.frames),
                                  (f"default ({ReportParams().max_frames})", ReportParams().max_frames)):
            out = Path(tmp) / f"report-{max_frames}"
            t0 = time.perf_counter()
            result = run_report([coll], out, params=ReportParams(max_frames=max_frames))
            build = time.perf_counter() - t0
            shown = result.sections[0].frames_shown
            per_1000 = result.bytes / 1e6 / shown * 1000
            cold, warm = page_load_seconds(out / "collection-coll" / "trial_000.html")
            html_kb = (out / "collection-coll" / "trial_000.html").stat().st_size / 1e3
            rows.append((label, args.frames, shown, build, per_1000, html_kb, cold, warm))
    print()
    print("| report | frames | shown | build (s) | MB per 1,000 frames shown | page HTML (kB) | load cold (s) | "
          "load warm (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, n, shown, build, per_1000, html_kb, cold, warm in rows:
        print(f"| {label} | {n} | {shown} | {build:.1f} | {per_1000:.2f} | {html_kb:.0f} | {cold:.2f} | {warm:.2f} |")
    print("\ntarget: the 2,000-frame trial page loads in under 2 s in headless Chromium")


if __name__ == "__main__":
    main()
