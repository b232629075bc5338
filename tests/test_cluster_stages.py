"""The per-trial and per-chunk stages on a Dask cluster (``--cluster ADDRESS`` or ``CTEM_CLUSTER``): a
``distributed.LocalCluster`` with two worker processes gives exactly the files of a local run; a worker killed
mid-run is survived (Dask runs its task again) or the command fails with one line and leaves nothing.

Every output file is compared byte for byte; none is excluded (the recordings, PNGs and JSON reports record no
absolute path and no timing)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from conftest import tree

from ctem.cli import main
from ctem.parallel import CLUSTER_ENV

SYNTH = ["--trials", "2", "--frames", "8", "--height", "90", "--width", "160", "--seed", "5", "--key-every", "4"]
STAGES = {  # command -> its arguments after the collection
    "synth": SYNTH,
    "propagate-labels": [],
    "make-partial": ["--margin", "2"],
    "plan-keyframes": [],
}
TASK_PREFIX = {"synth": "ctem-synth-", "propagate-labels": "ctem-propagate labels-",
               "make-partial": "ctem-partial labels-", "plan-keyframes": "ctem-plan key frames-"}


pytestmark = pytest.mark.usefixtures("no_cluster_env")


def leftovers(folder: Path) -> list[str]:
    """Temporary outputs (``.NAME.tmp-PID-RANDOM``) anywhere under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*") if ".tmp-" in p.name)


def pipeline(root: Path, *extra: str) -> None:
    for command, args in STAGES.items():
        assert main(["-q", command, str(root), *args, *extra]) == 0, command


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> dict[str, bytes]:
    """The files of the pipeline run on this machine (the default: no cluster)."""
    root = tmp_path_factory.mktemp("local") / "coll"
    pipeline(root)
    files = tree(root)
    assert not leftovers(root)
    kinds = {Path(f).parts[2] if f.startswith("trials/") else f for f in files}  # trials/<t>/<kind>[/<frame>]
    assert {"ground_truth", "annotations", "labels", "confidence", "partial", "recording.h5", "propagation.json",
            "partial.json", "keyframe_plan.json", "classes.json"} <= kinds
    return files


def _same_files(local: dict[str, bytes], other: dict[str, bytes]) -> None:
    assert sorted(other) == sorted(local)
    differ = [name for name in local if local[name] != other[name]]
    assert not differ, f"{len(differ)} file(s) differ, e.g. {differ[:5]}"


@pytest.mark.parametrize("how", ["option", "environment"])
def test_cluster_run_gives_the_bytes_of_a_local_run(how, client, local_run, tmp_path, monkeypatch):
    import distributed

    address = client.scheduler.address
    root = tmp_path / "coll"
    with distributed.get_task_stream(client=client) as stream:
        if how == "option":
            pipeline(root, "--cluster", address)
        else:
            monkeypatch.setenv(CLUSTER_ENV, address)
            pipeline(root)
    _same_files(local_run, tree(root))
    # the tasks of every stage ran on the cluster's workers: one per trial (propagation: per chunk of frames)
    keys = [str(t["key"]) for t in stream.data]
    for command, prefix in TASK_PREFIX.items():
        assert sum(k.startswith(prefix) for k in keys) >= 2, (command, keys)
    workers = {t["worker"] for t in stream.data}
    assert workers <= set(client.scheduler_info()["workers"])


def test_propagation_chunks_on_the_cluster_give_the_same_bytes(client, local_run, tmp_path, monkeypatch):
    """Several chunks of frames per trial (CLUSTER_CHUNK_FRAMES made small), each a task on either worker."""
    import ctem.labels.propagation.run as run

    monkeypatch.setattr(run, "CLUSTER_CHUNK_FRAMES", 3)
    root = tmp_path / "coll"
    assert main(["-q", "synth", str(root), *SYNTH]) == 0
    assert main(["-q", "propagate-labels", str(root), "--cluster", client.scheduler.address]) == 0
    def synth_and_propagation(files: dict[str, bytes]) -> dict[str, bytes]:
        return {k: v for k, v in files.items() if "partial" not in k and not k.endswith("keyframe_plan.json")}

    _same_files(synth_and_propagation(local_run), synth_and_propagation(tree(root)))


def test_a_trial_that_produces_nothing_is_named_and_left_out(client, local_run, tmp_path, capsys):
    """make-partial on the cluster: a margin no frame allows is one line naming the trials; nothing written."""
    root = tmp_path / "coll"
    assert main(["-q", "synth", str(root), *SYNTH]) == 0
    assert main(["-q", "make-partial", str(root), "--source", "ground_truth", "--margin", "300", "--min-margin", "300",
                 "--cluster", client.scheduler.address]) == 1
    err = " ".join(capsys.readouterr().err.split())
    assert "2 of 2 trial(s) produced nothing" in err and "trial trial_000: no definitive area" in err, err
    for t in ("trial_000", "trial_001"):
        assert not (root / "trials" / t / "partial").exists() and not (root / "trials" / t / "partial.json").exists()
    assert not leftovers(root)


def test_kill_a_worker_mid_run(client, tmp_path, capsys):
    """SIGKILL one worker as soon as the first frame of synth is written: Dask runs its trial again on a
    restarted worker and the collection is that of a local run, or the command fails with one line and leaves
    nothing (no collection, no temporary)."""
    args = [*SYNTH[:2], "--frames", "16", *SYNTH[4:]]
    local = tmp_path / "local"
    assert main(["-q", "synth", str(local), *args]) == 0
    pids = client.run(os.getpid)
    out = tmp_path / "coll"
    killed: list[int] = []
    stop = threading.Event()

    def killer():
        while not stop.is_set():
            if list(tmp_path.glob(".coll.tmp-*/trials/*/ground_truth/*.png")):
                victim = sorted(pids.values())[0]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)
                return
            time.sleep(0.005)

    thread = threading.Thread(target=killer)
    thread.start()
    try:
        code = main(["-q", "synth", str(out), *args, "--cluster", client.scheduler.address])
    finally:
        stop.set()
        thread.join()
        client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed one
    assert killed, "the run finished before a frame was seen"
    err = capsys.readouterr().err
    if code == 0:
        _same_files(tree(local), tree(out))
    else:  # failed cleanly: one line, nothing written
        assert code == 1 and err.count("error:") == 1 and "died" in err, err
        assert not out.exists()
    assert not leftovers(tmp_path), leftovers(tmp_path)
