"""tools/make_ctem_sized.py: the paper's scale (two campaigns of 26 and 24 trials, ~2,400 samples split by trial
~1,650 / 320 / 400, 5 partially labelled train trials with ~500 images), and a tiny version of it run for real."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import tree

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    if "make_ctem_sized" not in sys.modules:  # registered first: its dataclasses look their module up
        spec = importlib.util.spec_from_file_location("make_ctem_sized", ROOT / "tools" / "make_ctem_sized.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["make_ctem_sized"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["make_ctem_sized"]


def test_full_scale_plan_is_the_papers():
    tool = _tool()
    plan = tool.Plan(1.0, 0, 270, 480, tool.FRAMES, tool.PARTIAL_FRAMES, 10)
    assert plan.campaigns == (26, 24) and plan.partial == 5
    parts = plan.parts()
    # trials numbered on across the parts (they join into one collection), campaign 2 from another seed
    firsts = [p[2] for p in parts]
    counts = [p[3] for p in parts]
    assert firsts == [0, 21, 26] and counts == [21, 5, 24] and [p[1] for p in parts] == [0, 0, 1]
    assert plan.partial_ids() == [f"trial_{i:03d}" for i in range(21, 26)]
    # at the measured keep rate the frames give the paper's counts within 5 %
    full = (sum(counts) - 5) * tool.FRAMES * tool.KEEP_RATE
    partial = 5 * tool.PARTIAL_FRAMES * tool.KEEP_RATE
    assert full + partial == pytest.approx(tool.TARGET["samples"], rel=0.05)
    assert partial == pytest.approx(tool.TARGET["partial"], rel=0.05)
    assert np.allclose(np.array(tool.RATIOS) * tool.TARGET["samples"],
                       [tool.TARGET[s] for s in ("train", "val", "test")], rtol=0.01)


def test_refuses_a_foreign_folder_or_another_plan_and_remembers_steps(tmp_path):
    tool = _tool()
    plan = tool.Plan(0.1, 0, 36, 64, 10, 14, 5)
    out = tmp_path / "ctem"
    tool.start(out, plan, overwrite=False)
    tool.start(out, plan, overwrite=False)  # the same plan: goes on
    steps = tool.Steps(out)
    steps.add("synth campaign1: 2 trials x 10 frames", 12.5, 4096)
    assert tool.Steps(out).done == {"synth campaign1: 2 trials x 10 frames": (12.5, 4096)}
    with pytest.raises(SystemExit, match="made with another plan"):
        tool.start(out, tool.Plan(0.1, 1, 36, 64, 10, 14, 5), overwrite=False)
    tool.start(out, tool.Plan(0.1, 1, 36, 64, 10, 14, 5), overwrite=True)  # afresh
    assert tool.Steps(out).done == {} and "seed = 1" in (out / "plan.txt").read_text()
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(SystemExit, match="not made by this tool"):
        tool.start(other, plan, overwrite=False)
    with pytest.raises(SystemExit, match="build-splits needs val and test trials"):
        tool.Plan(0.02, 0, 36, 64, 10, 14, 5).parts()


def test_join_links_the_parts_trials(small_yard, tmp_path):
    tool = _tool()
    out = tmp_path / "ctem"
    out.mkdir()
    tool.join_parts(out, [small_yard])
    joined = out / "collection"
    assert sorted(p.name for p in (joined / "trials").iterdir()) == ["trial_000", "trial_001", "trial_002"]
    a, b = small_yard / "trials" / "trial_001" / "recording.h5", joined / "trials" / "trial_001" / "recording.h5"
    assert a.stat().st_ino == b.stat().st_ino  # a hard link, not a copy
    # the disk: a file and its hard link count once
    classes_json = (joined / "classes.json").stat().st_blocks * 512
    assert tool.disk_bytes(out) == tool.disk_bytes(small_yard / "trials") + classes_json
    with pytest.raises(Exception, match="already exists"):
        tool.join_parts(out, [small_yard])


def test_tiny_scale_for_real_resumes_and_refuses(tmp_path, capsys):
    """Scale 0.1 (3 + 2 trials, one partial) of short trials at 36x64: the split proportions, the partial trial
    in train, a rerun that does nothing, another plan refused."""
    tool = _tool()
    out = tmp_path / "ctem"
    args = [str(out), "--scale", "0.1", "--height", "36", "--width", "64", "--frames", "10", "--partial-frames",
            "14", "--key-every", "5", "--workers", "0", "-q"]
    assert tool.main(args) == 0
    printed = capsys.readouterr().out
    splits = json.loads((out / "dataset" / "splits.json").read_text())
    rows = splits["trials"]
    assert sorted(r["trial"] for r in rows) == [f"trial_{i:03d}" for i in range(5)]
    assert [r["trial"] for r in rows if r["kind"] == "partial"] == ["trial_002"]
    assert {r["split"] for r in rows if r["kind"] == "partial"} == {"train"}
    assert splits["parameters"]["ratios"] == list(tool.RATIOS)
    kept = {s: sum(r["kept"] for r in rows if r["split"] == s) for s in ("train", "val", "test")}
    total = sum(kept.values())
    # every split has a trial; the shares miss their targets by at most what one trial's frames weigh
    largest = max(r["kept"] for r in rows) / total
    for s, target in zip(("train", "val", "test"), tool.RATIOS, strict=True):
        assert kept[s] > 0 and abs(kept[s] / total - target) <= largest, (s, kept, largest)
    assert kept["train"] > kept["val"] and kept["train"] > kept["test"]
    # the counts printed are the dataset's, with every step's time and the disk
    assert f"{kept['train']}" in printed and f"{total}" in printed and "projected to scale 1" in printed
    steps = (out / "steps.tsv").read_text().splitlines()
    assert [line.split("\t")[0].split(":")[0].split(" trial_")[0] for line in steps] == [
        "synth campaign1", "synth campaign1-partial", "synth campaign2", "join the parts into one collection",
        "propagate-labels", "make-partial", "build-splits"]
    assert len(list((out / "collection" / "trials" / "trial_002" / "partial").glob("*.png"))) == 14

    before = tree(out)
    assert tool.main(args) == 0  # resumes: every step done, nothing written
    assert tree(out) == before
    with pytest.raises(SystemExit, match="made with another plan"):
        tool.main([*args, "--seed", "1"])
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(SystemExit, match="not made by this tool"):
        tool.main([str(other), *args[1:]])
