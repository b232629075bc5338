"""kill -9 at any point: every output is all old or all new, a rerun gives the bytes of an uninterrupted run,
and the temporary outputs the killed run left are removed by the rerun.

Each command runs once uninterrupted (the reference), then is killed at a few points of its run: early (while
it reads or renders), midway and late (while it renames outputs into place)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_failures import ENV, digest, leftovers

SMALL = ["--trials", "3", "--frames", "8", "--height", "90", "--width", "160", "--seed", "5", "--key-every", "4"]


def run(*args) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "ctem", "-q", *map(str, args)], capture_output=True, text=True,
                       env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    return time.perf_counter() - t0


def killed(args, after: float) -> int | None:
    """Start the command, SIGKILL it after ``after`` seconds; its exit code if it finished first."""
    p = subprocess.Popen([sys.executable, "-m", "ctem", "-q", *map(str, args)], env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return p.wait(after)
    except subprocess.TimeoutExpired:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        return None


def trial_outputs(coll: Path, names) -> dict[str, dict[str, str]]:
    """trial -> digest of its outputs ``names`` (files or folders)."""
    out = {}
    for t in sorted((coll / "trials").iterdir()):
        d = {}
        for name in names:
            p = t / name
            if p.is_dir():
                d.update({f"{name}/{k}": v for k, v in digest(p).items()})
            elif p.is_file():
                d[name] = digest(t)[name]
        out[t.name] = d
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, object]:
    base = tmp_path_factory.mktemp("kill")
    coll = base / "coll"
    t_synth = run("synth", coll, *SMALL)
    old = base / "old"  # outputs of another setting: what a killed --overwrite run must leave, or replace whole
    shutil.copytree(coll, old)
    run("propagate-labels", old, "--depth-tol", "0.05")
    run("make-partial", old, "--source", "ground_truth", "--seed", "9")
    new = base / "new"
    shutil.copytree(coll, new)
    t_prop = run("propagate-labels", new)
    t_part = run("make-partial", new, "--source", "ground_truth")
    t_splits = run("build-splits", new, base / "ds", "--label-source", "ground_truth", "--ratios", "0.34,0.33,0.33")
    return {"base": base, "coll": coll, "old": old, "new": new, "ds": base / "ds",
            "times": {"synth": t_synth, "propagate": t_prop, "partial": t_part, "splits": t_splits}}


FRACTIONS = (0.35, pytest.param(0.7, marks=pytest.mark.slow), 0.92)
"""When the process is killed, as a share of the stage's uninterrupted time: early and late in CI, the middle one
too with ``-m slow`` (each case of a stage is a few seconds to half a minute)."""


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_kill_synth(reference, tmp_path, fraction):
    out = tmp_path / "coll"
    if killed(["synth", out, *SMALL], fraction * reference["times"]["synth"]) is None:
        assert not out.exists() or digest(out) == digest(reference["coll"])
    run("synth", out, *SMALL, "--overwrite")
    assert digest(out) == digest(reference["coll"])
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("fraction", FRACTIONS)
@pytest.mark.parametrize("stage", ["propagate", "partial"])
def test_kill_collection_stages(reference, tmp_path, stage, fraction):
    coll = tmp_path / "coll"
    shutil.copytree(reference["old"], coll)
    if stage == "propagate":
        args, names = ["propagate-labels", coll, "--overwrite"], ("labels", "confidence", "propagation.json")
    else:
        shutil.rmtree(coll / "trials" / "trial_000" / "partial")  # a trial that had none: absent or new
        (coll / "trials" / "trial_000" / "partial.json").unlink()
        args, names = ["make-partial", coll, "--source", "ground_truth", "--overwrite"], ("partial", "partial.json")
    old = trial_outputs(coll, names)
    new = trial_outputs(reference["new"], names)
    killed(args, fraction * reference["times"][stage])
    now = trial_outputs(coll, names)
    for trial, outputs in now.items():
        assert outputs in (old[trial], new[trial]) or (outputs == {} and stage == "partial"), trial
    run(*args)
    assert trial_outputs(coll, names) == new
    assert leftovers(coll) == []


def test_kill_make_partial_then_rerun_needs_no_overwrite(reference, tmp_path):
    """A killed make-partial that wrote nothing complete leaves nothing that a rerun must be told to replace."""
    coll = tmp_path / "coll"
    shutil.copytree(reference["coll"], coll)
    killed(["make-partial", coll, "--source", "ground_truth"], 0.5 * reference["times"]["partial"])
    for t in (coll / "trials").iterdir():  # a trial has both outputs or neither
        assert (t / "partial").exists() == (t / "partial.json").exists(), t
    run("make-partial", coll, "--source", "ground_truth", *(["--overwrite"] if any(
        (t / "partial.json").exists() for t in (coll / "trials").iterdir()) else []))
    assert trial_outputs(coll, ("partial", "partial.json")) == trial_outputs(reference["new"],
                                                                             ("partial", "partial.json"))


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_kill_build_splits(reference, tmp_path, fraction):
    out = tmp_path / "ds"
    args = ["build-splits", reference["new"], out, "--label-source", "ground_truth", "--ratios", "0.34,0.33,0.33"]
    if killed(args, fraction * reference["times"]["splits"]) is None:
        assert not out.exists() or digest(out) == digest(reference["ds"])
    run(*args, "--overwrite")
    assert digest(out) == digest(reference["ds"])
    assert leftovers(tmp_path) == []
