"""ctem's processes keep freed frame-sized memory (:mod:`ctem.allocator`): a frame's arrays reuse the pages of the
last frame's instead of faulting fresh ones in; the user's own glibc settings stand; the library alone changes
nothing in its host process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from ctem import allocator
from ctem.allocator import ENVIRONMENT, glibc
from ctem.parallel import Task, run_tasks

pytestmark = pytest.mark.skipif(not glibc(), reason="the allocator's settings are glibc's")

FRAME_BYTES = (2 << 20, 3 << 20, 1 << 20, 3 << 20, 2 << 20, 3 << 20, 2 << 20, 3 << 20)
"""One 'frame': arrays of 1-3 MiB alive together (19 MiB, 4864 pages), as a 960x540 frame's maps are."""
PAGES = sum(FRAME_BYTES) // 4096


def faults_per_frame(frames: int = 30) -> float:
    """Minor page faults of this process per 'frame' of allocations, each array written through."""
    import resource

    import numpy as np

    def frame() -> int:
        arrays = [np.ones(n, np.uint8) for n in FRAME_BYTES]
        return sum(int(a[-1]) for a in arrays)

    frame()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(frames):
        frame()
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / frames


SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_allocator import faults_per_frame
    if sys.argv[1] == "command":  # the ctem command's own start-up, its command line replaced by the measurement
        import ctem.cli
        ctem.cli.run = lambda: print(faults_per_frame())
        from ctem.entry import run
        run()
    else:
        if sys.argv[1] == "set":
            from ctem.allocator import keep_freed_memory
            print(keep_freed_memory(), file=sys.stderr)
        print(faults_per_frame())
""")


def measured(tmp_path, how: str, env: dict | None = None) -> tuple[float, str]:
    script = tmp_path / "s.py"
    script.write_text(SCRIPT.format(tests=os.path.dirname(__file__)))
    shell = {k: v for k, v in os.environ.items() if k not in ENVIRONMENT}  # a user's shell: neither set (a Dask
    # cluster started earlier in this test process wrote one into its environment)
    r = subprocess.run([sys.executable, str(script), how], capture_output=True, text=True, timeout=120,
                       env={**shell, **(env or {})})
    assert r.returncode == 0, r.stderr
    return float(r.stdout.strip().splitlines()[-1]), r.stderr.strip()


def test_the_command_reuses_freed_frame_memory(tmp_path):
    """The ``ctem`` command's process: a frame's arrays fault in almost none of their pages (a process left as
    glibc starts it faults in most of them every frame)."""
    plain, _ = measured(tmp_path, "plain")
    command, _ = measured(tmp_path, "command")
    assert command < 0.05 * PAGES, (command, plain)
    assert plain > 0.3 * PAGES, "glibc reused the memory by itself: this test no longer tells anything"


def test_the_user_s_own_settings_stand(tmp_path):
    """``MALLOC_TRIM_THRESHOLD_`` in the environment: ctem sets nothing (and says so by returning False)."""
    faults, said = measured(tmp_path, "set", {"MALLOC_TRIM_THRESHOLD_": "100"})
    assert said == "False" and faults > 0.3 * PAGES


def test_pool_workers_reuse_freed_frame_memory(monkeypatch):
    """The workers of a local process pool start as the command does, even where Dask's nanny has written its own
    ``MALLOC_TRIM_THRESHOLD_`` into this process's environment since (what the user's environment held decides);
    where the user chose it, the workers keep the user's choice."""
    monkeypatch.setattr(allocator, "USER_SET", False)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")  # as distributed.nanny leaves it
    got = list(run_tasks(faults_per_frame, [Task(f"worker {i}", ()) for i in range(2)], workers=2,
                         description="faults"))
    assert max(got) < 0.05 * PAGES, got
    monkeypatch.setattr(allocator, "USER_SET", True)
    got = list(run_tasks(faults_per_frame, [Task(f"worker {i}", ()) for i in range(2)], workers=2,
                         description="faults"))
    assert min(got) > 0.3 * PAGES, got
