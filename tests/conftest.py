"""Shared fixtures: the class map, small synthetic yards made once per test run, real-data excerpts, and the
rule for what may skip.

What may skip: real-data excerpts (``../shared/data``), the browser (Debian's chromium and chromium-driver) and
optional packages skip locally with a reason, but **fail when ``CI`` is set**: CI installs them (``.ci/run``) and
has ``../shared`` beside its clone, so a skip there would hide a test that never ran.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
IN_CI = bool(os.environ.get("CI"))


def skip_unless(ok: bool, reason: str) -> None:
    """Skip (locally) or fail (under CI) when ``ok`` is false."""
    if ok:
        return
    if IN_CI:
        pytest.fail(f"{reason}; CI must provide it (.ci/run installs it, ../shared lies beside the clone)")
    pytest.skip(reason)


def real_data(name: str) -> Path:
    """The real-data excerpt ``../shared/data/NAME`` (skipped locally, failed under CI, when absent)."""
    path = SHARED_DATA / name
    skip_unless(path.is_dir(), f"real data not available: {path} is absent (a clone without ../shared)")
    return path


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Each test runs torch on one thread (the suite runs several processes on 2 cores), restored afterwards."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def classes():
    """The CTEM default class map."""
    from ctem.io.classes import default_ctem

    return default_ctem()


def synth_yard(out: Path, *args: str) -> Path:
    """``ctem synth OUT ARGS`` in this process (quiet); the collection's path."""
    from ctem.cli import main

    assert main(["-q", "synth", str(out), *args]) == 0
    return out


SMALL_YARD = ("--trials", "3", "--frames", "12", "--height", "90", "--width", "160", "--seed", "3", "--key-every", "4")
"""The shared yard: a trial per split for build-splits, a key every 4th frame."""


@pytest.fixture(scope="session")
def small_yard(tmp_path_factory) -> Path:
    """``ctem synth`` with :data:`SMALL_YARD` (3 trials x 12 frames at 90x160), made once per test run. Read only:
    tests that change it work on a copy (``shutil.copytree``)."""
    return synth_yard(tmp_path_factory.mktemp("small_yard") / "coll", *SMALL_YARD)


HAVE_DISTRIBUTED = importlib.util.find_spec("distributed") is not None


@pytest.fixture(scope="module")
def client():
    """A Dask ``LocalCluster`` of 2 single-threaded worker processes and its client, one per test module."""
    skip_unless(HAVE_DISTRIBUTED, "distributed is not installed (pip install -e '.[cluster]')")
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=40) as cluster, distributed.Client(cluster) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


@pytest.fixture
def no_cluster_env(monkeypatch):
    """No ``CTEM_CLUSTER`` from the environment: local runs stay local."""
    monkeypatch.delenv("CTEM_CLUSTER", raising=False)


def tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (hidden temporaries included, so that a leftover shows) -> its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def run_ctem(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """The real command in a subprocess (``python -m ctem``), quiet progress, one OpenMP thread."""
    env = dict(os.environ, CI="1", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "ctem", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout)
