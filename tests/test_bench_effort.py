"""tools/bench_effort.py on a tiny realistic yard, ctem's loop alone: its printed row (frames drawn per 100, the
share of frames meeting the target) matches the drawn frames and the labels it left, counted here from the files."""

import importlib.util
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 30


def _tool():
    spec = importlib.util.spec_from_file_location("bench_effort", ROOT / "tools" / "bench_effort.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_loops_row_counts_the_frames_drawn_and_the_frames_right(tmp_path, capsys):
    assert _tool().main(["--trials", "1", "--frames", str(FRAMES), "--size", "45x80", "--workers", "1",
                         "--loop-only", "--max-rounds", "2", "--work", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("| ctem loop ("))
    cells = [c.strip() for c in row.strip("|").split("|")]
    trial = tmp_path / "loop" / "trials" / "trial_000"
    drawn = len(list((trial / "annotations").glob("*.png")))
    assert 1 <= drawn < FRAMES and float(cells[1]) == round(100 * drawn / FRAMES, 2)
    meeting = []
    for i in range(FRAMES):
        lab = np.asarray(Image.open(trial / "labels" / f"{i:06d}.png"))
        gt = np.asarray(Image.open(trial / "ground_truth" / f"{i:06d}.png"))
        on = lab != 255
        meeting.append(on.any() and (lab[on] == gt[on]).mean() >= 0.99 and on.mean() >= 0.95)
    assert cells[2] == f"{np.mean(meeting):.1%}"
    flagged, below = (int(v) for v in out.split("flags: ")[1].split(" below-target")[0].split(" of "))
    assert flagged <= below


def test_calibrate_stores_the_estimate_in_a_copy_and_leaves_the_yard_alone(tmp_path, capsys):
    import h5py

    tool = _tool()
    args = ["--trials", "1", "--frames", "40", "--size", "68x120", "--workers", "1", "--loop-only", "--max-rounds",
            "1", "--work", str(tmp_path)]
    assert tool.main(args) == 0
    yard = tmp_path / "yard_realistic" / "trials" / "trial_000" / "recording.h5"
    with h5py.File(yard) as f:
        before = np.asarray(f["camera"].attrs["T_body_camera"])
    assert tool.main([*args, "--calibrate"]) == 0
    out = capsys.readouterr().out
    assert "| ctem loop (calibrated, " in out
    copy = tmp_path / "yard_realistic_calibrated" / "trials" / "trial_000"
    with h5py.File(yard) as f, h5py.File(copy / "recording.h5") as g:
        assert np.array_equal(np.asarray(f["camera"].attrs["T_body_camera"]), before)  # the yard is not touched
        stored = np.asarray(g["camera"].attrs["T_body_camera"])
    assert (copy / "calibrate.json").is_file() and not np.array_equal(stored, before)
    # the loop ran on the calibrated copy: its recordings are the copy's
    assert (tmp_path / "loop" / "trials" / "trial_000" / "recording.h5").resolve() == (copy / "recording.h5")
