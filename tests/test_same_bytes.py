"""Same seed, same bytes, before and after: a small pipeline (synth with the ideal sensor, make-partial and
build-splits from the ground truth, plan-keyframes, fit-properties) writes exactly the files whose digests
``tests/pipeline_digests.json`` records.

The digests were recorded with the code of ac696a9 (before issue 31's restructuring: one experiments layer,
logging, the split modules) and the code after it gave the same 99 files byte for byte. A change that alters
any of these outputs on purpose records them anew (and says why in its commit); the absolute path of the run
folder, which splits.json holds, is written as ROOT. Recorded anew at 69dc793, when label and confidence PNGs
moved to OpenCV's encoder: 73 PNGs changed their bytes, every one decodes to the same pixels and mode as before
(checked against a run of c43e853), and no other file changed."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ctem.cli import main

DIGESTS = Path(__file__).with_name("pipeline_digests.json")
PIPELINE = [
    ["synth", "coll", "--trials", "3", "--frames", "8", "--height", "72", "--width", "128", "--seed", "11",
     "--key-every", "4", "--sensor", "ideal"],
    ["make-partial", "coll", "--source", "ground_truth"],
    ["build-splits", "coll", "dataset", "--label-source", "ground_truth"],
    ["plan-keyframes", "coll", "--trial", "trial_000"],
    ["fit-properties", "coll", "props", "--label-source", "ground_truth"],
]
TEXT = (".json", ".csv", ".txt", ".md")


def digests(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.suffix in TEXT:
                data = data.replace(str(root).encode(), b"ROOT")
            out[str(p.relative_to(root))] = hashlib.sha1(data).hexdigest()[:16]
    return out


def test_a_small_pipeline_writes_the_recorded_bytes(tmp_path, monkeypatch):
    run = (tmp_path / "run").resolve()
    run.mkdir()
    monkeypatch.chdir(run)  # the outputs are named as a user in that folder names them (reports record it)
    for args in PIPELINE:
        assert main(["-q", *args]) == 0, args
    got, want = digests(run), json.loads(DIGESTS.read_text())
    assert sorted(got) == sorted(want), "other files than recorded"
    changed = sorted(k for k in want if got[k] != want[k])
    assert not changed, f"{len(changed)} of {len(want)} files changed: {changed[:10]}"
