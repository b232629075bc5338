"""ctem.parallel.run_tasks: the three backends (in process, a spawned local pool, Dask) give the same results in
task order; a failing task is one CtemError line naming it; a worker killed mid-run is survived (Dask
reschedules its task) or fails cleanly; distributed is imported only when a cluster is used."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time

import parallel_tasks as pt
import pytest
from conftest import HAVE_DISTRIBUTED, skip_unless

from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.parallel import CLUSTER_ENV, Task, TaskError, resolve_cluster, run_tasks

TASKS = [Task(f"trial t{t}, frames {a}-{a + 9}", (f"t{t}", a, a + 10), {"seed": 7}, weight=10)
         for t in range(3) for a in range(0, 30, 10)]
EXPECTED = [pt.square_sum(*t.args, **t.kwargs) for t in TASKS]


pytestmark = pytest.mark.usefixtures("no_cluster_env")


def test_in_process_and_pool_agree_in_order():
    assert list(run_tasks(pt.square_sum, TASKS)) == EXPECTED
    assert list(run_tasks(pt.square_sum, TASKS, workers=2)) == EXPECTED


def test_dask_agrees_in_order(client, tmp_path):
    assert list(run_tasks(pt.square_sum, TASKS, cluster=client, shared=[tmp_path])) == EXPECTED


def test_environment_of_workers(client):
    env = [Task(f"env {i}", ("OMP_NUM_THREADS",)) for i in range(2)]
    assert list(run_tasks(pt.environment, env, workers=2)) == ["1", "1"]
    assert list(run_tasks(pt.environment, env, cluster=client)) == ["1", "1"]


@pytest.mark.parametrize("backend", ["inline", "pool", "dask"])
def test_failing_task_is_one_line_naming_it(backend, request):
    kw = {"inline": {}, "pool": {"workers": 2}}.get(backend)
    if kw is None:
        kw = {"cluster": request.getfixturevalue("client")}
    tasks = [Task(t.label, t.args[:3], {"bad": 12}) for t in TASKS]
    with pytest.raises(TaskError) as e:
        list(run_tasks(pt.fail_on, tasks, **kw))
    # every trial has a frame 12: the first failure seen names its task, whichever that is
    msg = str(e.value)
    assert "\n" not in msg and isinstance(e.value, CtemError)
    assert msg.endswith(", frames 10-19: frame 12: field depth is not finite"), msg
    assert msg.startswith("trial t"), msg


@pytest.mark.parametrize("workers", [1, 2])
def test_bug_keeps_its_type_with_a_note(workers):
    with pytest.raises(ZeroDivisionError) as e:
        list(run_tasks(pt.bug, [Task("trial t9, frames 0-4", ("t9", 0, 5))] * 2, workers=workers))
    assert "in task trial t9, frames 0-4" in getattr(e.value, "__notes__", [])


def test_kill_a_worker_mid_run(client, tmp_path):
    """Kill one worker process while tasks run: Dask reschedules its task (the nanny restarts the worker) and the
    run completes with every output whole, or the run fails with one line and leaves nothing."""
    out = tmp_path / "out"
    n = 8
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]

    def killer():
        time.sleep(1.0)  # the first tasks are sleeping in both workers
        os.kill(victim, signal.SIGKILL)

    thread = threading.Thread(target=killer)
    try:
        with atomic_dir(out) as build:
            tasks = [Task(f"part {i}", (str(build), i, 0.6)) for i in range(n)]
            thread.start()
            results = list(run_tasks(pt.slow_write, tasks, cluster=client, shared=[build]))
    except TaskError as e:  # failed cleanly: one line, nothing written
        assert "\n" not in str(e) and "died" in str(e)
        assert not out.exists()
        return
    finally:
        thread.join()
        client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed one
    assert [r["index"] for r in results] == list(range(n))
    for r in results:
        assert hashlib.sha256((out / f"part-{r['index']}.bin").read_bytes()).hexdigest() == r["digest"]
    whole = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert whole == sorted(f"part-{i}.bin" for i in range(n))


def test_task_that_always_kills_its_worker(client):
    """Dask reschedules it (allowed-failures) and then gives up: one line naming the task."""
    with pytest.raises(TaskError, match=r"^trial t5, frames 0-9: the worker process running it died .*times") as e:
        list(run_tasks(pt.die, [Task("trial t5, frames 0-9", ("t5", 0, 10))], cluster=client))
    assert "\n" not in str(e.value)
    client.wait_for_workers(2, timeout=60)


def test_pool_worker_killed_fails_cleanly(tmp_path):
    """A local pool does not retry: the task whose process was killed is named, and nothing is left."""
    out = tmp_path / "out"
    tasks = [Task(f"trial t0, frames {10 * i}-{10 * i + 9}", (str(tmp_path), i, 30.0 if i == 0 else 0.0))
             for i in range(2)]

    def killer():
        pid_file = tmp_path / "pid-0"
        for _ in range(600):
            if pid_file.is_file() and pid_file.read_text():
                os.kill(int(pid_file.read_text()), signal.SIGKILL)
                return
            time.sleep(0.05)

    thread = threading.Thread(target=killer)
    thread.start()
    try:
        with pytest.raises(TaskError, match=r"^trial t0, frames 0-9: the worker process running it died"), \
                atomic_dir(out):
            list(run_tasks(pt.announce_then_sleep, tasks, workers=2))
    finally:
        thread.join()
    assert not out.exists()


def test_shared_folder_is_checked(client, tmp_path):
    with pytest.raises(CtemError, match="cannot see .*: outputs must be on a file system that every worker shares"):
        list(run_tasks(pt.square_sum, TASKS[:1], cluster=client, shared=[tmp_path / "absent"]))


def test_cluster_from_environment(monkeypatch):
    assert resolve_cluster(None) is None
    monkeypatch.setenv(CLUSTER_ENV, "tcp://10.0.0.1:8786")
    assert resolve_cluster(None) == "tcp://10.0.0.1:8786"
    assert resolve_cluster("") is None  # explicitly local


def test_local_cluster_by_name(monkeypatch):
    skip_unless(HAVE_DISTRIBUTED, "distributed is not installed (pip install -e '.[cluster]')")
    monkeypatch.setenv(CLUSTER_ENV, "local:1")
    assert list(run_tasks(pt.square_sum, TASKS[:2])) == EXPECTED[:2]


def test_unreachable_scheduler_is_one_line(monkeypatch):
    skip_unless(HAVE_DISTRIBUTED, "distributed is not installed (pip install -e '.[cluster]')")
    import ctem.parallel

    monkeypatch.setattr(ctem.parallel, "CONNECT_TIMEOUT_S", 1)
    with pytest.raises(CtemError, match=r"^cannot connect to the Dask scheduler at tcp://127\.0\.0\.1:9: ") as e:
        list(run_tasks(pt.square_sum, TASKS[:1], cluster="tcp://127.0.0.1:9"))
    assert "\n" not in str(e.value)


def test_missing_distributed_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if absent
    with pytest.raises(CtemError, match=r"needs the package distributed: pip install 'ctem\[cluster\]'$"):
        list(run_tasks(pt.square_sum, TASKS[:1], cluster="tcp://127.0.0.1:8786"))


def test_importing_ctem_does_not_import_distributed():
    code = ("import sys, ctem, ctem.parallel, ctem.cli; "
            "assert 'distributed' not in sys.modules and 'dask' not in sys.modules, 'imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bad_arguments():
    with pytest.raises(ValueError, match="workers must be an int >= 1"):
        run_tasks(pt.square_sum, TASKS, workers=0)
    with pytest.raises(TypeError, match="ctem.parallel.Task"):
        run_tasks(pt.square_sum, [("t0", 0, 1)])
