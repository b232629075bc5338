"""`ctem demo` runs every stage end to end and leaves what a user looks at: pictures of the right size with the
right panels, a valid dataset, reports whose printed figures are those of the JSON files, and the HTML report's
path as the last line."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ctem.cli import main
from ctem.io.recording import Recording
from ctem.io.schema import read_json
from ctem.splits import validate_dataset

SMALL = ["--height", "135", "--width", "240", "--epochs", "2"]
"""A smaller demo (its every stage on a quarter of the pixels, 2 epochs of training) for CI; ``ctem demo`` as the
README gives it runs with ``-m slow``."""


def _runs(mask: np.ndarray, min_len: int = 15) -> list[tuple[int, int]]:
    out, start = [], None
    for i, v in enumerate([*mask.tolist(), False]):
        if v and start is None:
            start = i
        if not v and start is not None:
            if i - start >= min_len:
                out.append((start, i))
            start = None
    return out


def panels(path: Path) -> tuple[tuple[int, int], int, int]:
    """(width, height), rows and columns of picture panels: bands of mostly non-white pixels, rows along a strip
    through the first column of panels, columns along the first row."""
    im = np.asarray(Image.open(path).convert("L"))
    h, w = im.shape
    rows = _runs((im[:, int(0.05 * w):int(0.3 * w)] < 245).mean(axis=1) > 0.6)
    a, b = rows[0]
    cols = _runs((im[a:b] < 245).mean(axis=0) > 0.6)
    return (w, h), len(rows), len(cols)


@pytest.mark.parametrize("options, epochs", [(SMALL, 2), pytest.param([], 6, marks=pytest.mark.slow)],
                         ids=["small", "default"])
def test_demo_runs_every_stage(tmp_path, capsys, options, epochs):
    out = tmp_path / "demo"
    assert main(["demo", str(out), *options]) == 0
    captured = capsys.readouterr()
    err = captured.err
    # pictures: overview (6 frames: colour, depth, labels), propagation overlay (a key and the two frames farthest
    # from a key: image, labels, confidence, errors - the errors panel is mostly white), Fig. 7 (3 frames x 3)
    assert panels(out / "overview.png") == ((960, 1152), 6, 3)
    assert panels(out / "propagation.png") == ((1280, 600), 3, 3)
    assert panels(out / "partial.png")[1:] == (3, 3)
    assert validate_dataset(out / "dataset") == []
    # printed figures are those of the files
    splits = read_json(out / "dataset" / "splits.json", "splits")
    bench = read_json(out / "benchmark" / "benchmark.json", "benchmark")
    assert [r["model"] for r in bench["runs"]] == ["dabnet-lite"]
    assert f"test mIoU {100 * bench['runs'][0]['miou']:.1f} %" in err
    assert "Toy budget" in (out / "benchmark" / "table.md").read_text() and "Toy budget" in err
    counts = {s: sum(1 for x in splits["samples"] if x["split"] == s) for s in ("train", "val", "test")}
    assert all(n > 0 for n in counts.values()), counts
    for split, n in counts.items():
        assert any(line.split("│")[1:4] and line.split("│")[1].strip() == split and line.split("│")[3].strip() == str(n)
                   for line in err.splitlines() if line.count("│") >= 6), (split, n)
    review = [line for line in err.splitlines() if line.startswith("review round: corrected")]
    assert len(review) == 1
    before, after = (float(v) for v in review[0].split("accuracy x coverage ")[1].split(" (")[0].split(" -> "))
    assert after > before
    assert (out / "properties" / "fit" / "properties.json").is_file()
    assert "route metrics" in err and "terrain properties per class" in err
    assert any((out / "properties" / "routes").iterdir())
    assert "everything is in" in err
    # calibrate: the realistic sensor's extrinsic estimated and stored for trial_000, shown in its report page
    cal = read_json(out / "collection" / "trials" / "trial_000" / "calibrate.json", "calibrate")
    assert cal["stored"] is True and "calibration of trial_000" in err and "; stored" in err
    with Recording(out / "collection" / "trials" / "trial_000" / "recording.h5") as rec:
        assert np.allclose(rec.info.T_body_camera, cal["T_body_camera"]["estimate"])
    assert "calibration of trial trial_000" in (out / "report" / "collection-collection" / "trial_000.html").read_text()
    # the toy training's learning curve: a PNG with the loss (red) and validation mIoU (blue) lines of its epochs
    curve = out / "learning_curve.png"
    assert curve.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"learning curve of the toy training: {curve}" in err
    history = read_json(out / "benchmark" / "runs" / "dabnet-lite" / "train.json", "train")["history"]
    assert len(history) == epochs and all(h["val_miou"] is not None for h in history)
    rgb = np.asarray(Image.open(curve).convert("RGB")).astype(int)
    # the middle of the axes: between the first and last epoch's points whatever their number, clear of the legend
    band = rgb[:, int(0.4 * rgb.shape[1]):int(0.6 * rgb.shape[1])]
    for colour in ((214, 39, 40), (31, 119, 180)):  # matplotlib's tab:red (loss) and tab:blue (validation mIoU)
        assert (np.abs(band - colour).sum(axis=2) < 60).any(axis=0).mean() > 0.9, colour  # a line across the band
    # and the command (and time) that reach the figures of docs/results.md
    assert "figures of docs/results.md" in err and "ctem studies DATASET" in err
    # the HTML report, its path printed last
    assert (out / "report" / "index.html").is_file()
    assert captured.out.strip().splitlines()[-1] == str(out / "report" / "index.html")
    # a second run refuses to overwrite, and says so
    assert main(["demo", str(out), *options]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
