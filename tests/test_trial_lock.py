"""Readers beside writers (ctem.io.trial_lock): a stage that reads a trial's labels while another replaces them
sees all old or all new, and a wait that would last too long is one line, not a hang."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_failures import ENV

from ctem.errors import CtemError
from ctem.io import trial_lock


def hold(trial: Path, mode: str, seconds: float) -> subprocess.Popen:
    """Another process that holds the trial's ``mode`` lock ("reading" or "writing") for ``seconds``; it prints
    "held" once it has the lock."""
    code = textwrap.dedent(f"""
        import sys, time
        from ctem.io import trial_lock
        with trial_lock.{mode}({str(trial)!r}):
            print("held", flush=True)
            time.sleep({seconds})
    """)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=ENV)
    assert p.stdout.readline().strip() == "held"
    return p


def test_reader_refuses_after_waiting_for_a_writer(tmp_path):
    trial = tmp_path / "trials" / "t0"
    trial.mkdir(parents=True)
    p = hold(trial, "writing", 30)
    try:
        t0 = time.monotonic()
        with pytest.raises(CtemError, match=r"t0: trial is being written by another ctem command.*waited 0.3 s"):
            with trial_lock.reading(trial, wait_s=0.3):
                pass
        assert time.monotonic() - t0 < 10
    finally:
        p.kill()
        p.wait()
    with trial_lock.reading(trial, wait_s=5):  # the writer gone (killed: the lock goes with it)
        pass


def test_writer_waits_for_readers_and_readers_share(tmp_path):
    trial = tmp_path / "t1"
    trial.mkdir()
    p = hold(trial, "reading", 1.0)
    try:
        with trial_lock.reading(trial, wait_s=0.2):  # readers share
            pass
        t0 = time.monotonic()
        with trial_lock.writing(trial, wait_s=30):  # waits for the reader to finish
            waited = time.monotonic() - t0
        assert waited > 0.3
        assert p.wait(10) == 0
    finally:
        p.kill()


def test_reader_that_writes_turns_its_lock_exclusive_and_back(tmp_path):
    trial = tmp_path / "t2"
    trial.mkdir()
    with trial_lock.reading(trial):
        with trial_lock.writing(trial, wait_s=1):  # no deadlock with its own shared lock
            r = subprocess.run([sys.executable, "-c", f"from ctem.io import trial_lock\nwith trial_lock.reading("
                                f"{str(trial)!r}, wait_s=0.2): pass"], env=ENV, capture_output=True, text=True)
            assert r.returncode != 0 and "trial is being written" in r.stderr, r.stderr  # exclusive meanwhile
        other = hold(trial, "reading", 0)  # shared again: another reader gets in
        other.wait(10)


def labels_digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.png"))}


READER = textwrap.dedent("""
    import hashlib, json, sys, time
    from pathlib import Path
    from ctem.io import trial_lock
    trial = Path(sys.argv[1])
    with trial_lock.reading(trial):
        print("reading", flush=True)
        seen = {}
        for i, p in enumerate(sorted((trial / "labels").glob("*.png"))):
            seen[p.name] = hashlib.sha1(p.read_bytes()).hexdigest()
            if i == 0:  # go on once the writer is at work (its build folder is there), slowly
                deadline = time.monotonic() + 60
                while not list(trial.glob(".*tmp-*")) and time.monotonic() < deadline:
                    time.sleep(0.01)
            time.sleep(0.4)
    print(json.dumps(seen), flush=True)
""")


def test_reader_beside_propagate_labels_overwrite_sees_one_generation(tmp_path, small_yard):
    """A slow reader of a trial's labels while ``propagate-labels --overwrite`` (with other parameters, so other
    labels) replaces them: it reads the old labels whole, and the writer's labels appear after it."""
    coll = tmp_path / "coll"
    shutil.copytree(small_yard, coll)
    env = dict(ENV)
    run = [sys.executable, "-m", "ctem", "-q", "propagate-labels", str(coll), "--trial", "trial_000"]
    subprocess.run(run, env=env, check=True, capture_output=True, timeout=300)
    trial = coll / "trials" / "trial_000"
    old = labels_digest(trial / "labels")
    reader = subprocess.Popen([sys.executable, "-c", READER, str(trial)], stdout=subprocess.PIPE, text=True, env=env)
    assert reader.stdout.readline().strip() == "reading"
    writer = subprocess.run([*run, "--overwrite", "--window", "2", "--depth-tol", "0.01"], env=env,
                            capture_output=True, text=True, timeout=300)
    seen = json.loads(reader.stdout.readline())
    assert reader.wait(30) == 0
    assert writer.returncode == 0, writer.stderr
    new = labels_digest(trial / "labels")
    assert new != old, "the second propagation should give other labels (the test would prove nothing)"
    assert seen == old, "the reader saw labels of two propagations"
    assert not [p for p in trial.iterdir() if ".tmp-" in p.name]
    assert os.listdir(trial / "labels")


def test_a_dead_runs_temporary_report_is_removed(tmp_path, small_yard):
    """A killed review-queue's ``.review.tmp-PID-*.json`` (any single-file output's) goes with the next run."""
    from ctem.cli import main

    coll = tmp_path / "coll"
    shutil.copytree(small_yard, coll)
    assert main(["-q", "propagate-labels", str(coll), "--trial", "trial_000"]) == 0
    trial = coll / "trials" / "trial_000"
    dead = trial / ".review.tmp-999999-abcdef12.json"  # pid 999999: not alive
    dead.write_text("{")
    assert main(["-q", "review-queue", str(coll), "--trial", "trial_000"]) == 0
    assert not dead.exists() and (trial / "review.json").is_file()
