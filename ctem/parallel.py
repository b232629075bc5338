"""One way for a stage to run its per-trial or per-chunk tasks: in this process, in a local process pool, or on a
Dask cluster.

    tasks = [Task(f"trial {t.id}, frames {a}-{b - 1}", (plan, a, b), weight=b - a) for ...]
    for task, result in zip(tasks, run_tasks(work, tasks, workers=params.workers, cluster=cluster,
                                            description="propagate"), strict=True):
        ...  # results come in task order

``fn`` must be a module-level function of an importable module (the workers import it by name), its arguments
and results plain picklable data (numbers, strings, arrays, dataclasses of them; no open files). A task that
writes files writes them on a file system the workers share, under temporary names (:func:`ctem.io.atomic`),
and returns what it wrote; the caller renames into place once every task has finished, so a failed run leaves
the earlier outputs as they were.

Backends, chosen by ``cluster`` and ``workers``:

* ``cluster`` an address (``tcp://host:8786``, a scheduler file's path is not accepted), or ``None`` with the
  environment variable ``CTEM_CLUSTER`` set: a Dask ``distributed.Client`` connected to that scheduler;
  ``"local:N"`` starts a ``distributed.LocalCluster`` of N single-threaded worker processes for the run (for
  tries and tests); a ``distributed.Client`` object is used as it is (and left open). Dask is an optional extra
  (``pip install 'ctem[cluster]'``), imported only here and only then.
* otherwise ``workers`` > 1: a local ``ProcessPoolExecutor`` of spawned processes (never forked: a child forked
  after the parent's OpenMP or OpenCV thread pools ran can hang) started with ``OMP_NUM_THREADS=1``;
* otherwise in this process, one task after the other.

Failures: a task that raises :class:`~ctem.errors.CtemError` or ``OSError`` (a full disk) becomes a
:class:`TaskError` (a CtemError: one line) naming the task (``trial t0001, frames 0-19: ...``), and so does a
worker process that died running it (killed, out of memory): on Dask after the scheduler has rescheduled it on
other workers (``distributed.scheduler.allowed-failures``, 3 by default) without success; a local pool does not
retry. Any other exception is a bug: it is raised as it is, with a note naming the task. The first failure seen
stops the run: queued tasks are cancelled.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ctem
from ctem import allocator
from ctem.console import make_progress
from ctem.errors import CtemError, os_error_message
from ctem.interrupts import deferred, ignore_in_worker

log = logging.getLogger(__name__)

CLUSTER_ENV = "CTEM_CLUSTER"  #: environment variable naming the Dask scheduler when no cluster is passed
CONNECT_TIMEOUT_S = 30  #: how long connecting to a scheduler may take
INSTALL_HINT = "pip install 'ctem[cluster]'"


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args, **kwargs)`` in a worker.

    ``label`` names it in errors and must say which trial and frames it covers (``"trial t0001, frames
    0-19"``); ``weight`` is its share of the progress bar (its frames, say); ``resources`` are the Dask worker
    resources it needs (``{"GPU": 1}``; ignored by the local backends).
    """

    label: str
    args: tuple = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    weight: float = 1.0
    resources: Mapping[str, float] | None = None


class TaskError(CtemError):
    """A task failed: ``label`` names it, ``reason`` says why (one line)."""

    def __init__(self, label: str, reason: str):
        self.label = label
        self.reason = reason
        super().__init__(f"{label}: {reason}")

    def __reduce__(self):  # picklable (it crosses process boundaries)
        return (type(self), (self.label, self.reason))


def resolve_cluster(cluster: Any = None) -> Any:
    """The cluster a run uses: ``cluster`` if given (``""`` means none, whatever the environment says), else
    ``CTEM_CLUSTER`` from the environment, else None (local)."""
    if cluster is None:
        cluster = os.environ.get(CLUSTER_ENV, "").strip() or None
    if isinstance(cluster, str):
        cluster = cluster.strip() or None
    return cluster


def import_distributed():
    """The ``distributed`` module, or a one-line CtemError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise CtemError(f"running on a Dask cluster needs the package distributed: {INSTALL_HINT}") from None
    return distributed


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[Task],
    *,
    workers: int = 1,
    cluster: Any = None,
    description: str = "tasks",
    resources: Mapping[str, float] | None = None,
    retries: int = 0,
    shared: Sequence[Path | str] = (),
) -> Iterator[Any]:
    """Run ``fn(*task.args, **task.kwargs)`` for every task; yield the results in task order.

    ``workers``: local processes (1: in this process); ``cluster``: see the module docstring (None: the
    ``CTEM_CLUSTER`` environment variable, if set). ``resources``: Dask worker resources of every task that
    names none. ``retries``: Dask resubmits a task that *raised* this many times (for flaky file systems;
    a worker that died is rescheduled by the scheduler anyway). ``shared``: folders every worker must see
    (checked on a cluster before any task starts: outputs must go to a shared file system).

    A progress bar (``description``) advances by each task's weight as tasks finish. A failure raises
    :class:`TaskError` (see the module docstring) once the rest is cancelled. The generator runs the tasks
    as it is iterated; closing it early cancels what has not run.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be an int >= 0, got {retries!r}")
    tasks = list(tasks)
    for t in tasks:
        if not isinstance(t, Task):
            raise TypeError(f"tasks must be ctem.parallel.Task, got {type(t).__name__}")
    if not tasks:
        return iter(())
    cluster = resolve_cluster(cluster)
    if cluster is not None:
        return _run_dask(fn, tasks, cluster, description, resources, retries, shared)
    if workers > 1 and len(tasks) > 1:
        return _run_pool(fn, tasks, min(workers, len(tasks)), description)
    return _run_inline(fn, tasks, description)


# --- failures ---------------------------------------------------------------------------------------------
def _failure(task: Task, e: BaseException) -> BaseException:
    """What the caller sees for a task that raised ``e``."""
    if isinstance(e, TaskError):
        return e
    if isinstance(e, CtemError):
        return TaskError(task.label, str(e))
    if isinstance(e, OSError):

        return TaskError(task.label, os_error_message(e))
    if hasattr(e, "add_note"):
        e.add_note(f"in task {task.label}")
    return e


def _raise(task: Task, e: BaseException):
    err = _failure(task, e)
    if err is e:
        raise e
    raise err from e


def _died(task: Task, detail: str = "") -> TaskError:
    more = f" {detail}" if detail else ""
    return TaskError(task.label, f"the worker process running it died{more}: killed, or out of memory?")


# --- in this process ----------------------------------------------------------------------------------------
def _run_inline(fn, tasks: list[Task], description: str) -> Iterator[Any]:
    with make_progress() as progress:
        bar = progress.add_task(description, total=sum(t.weight for t in tasks))
        for task in tasks:
            try:
                result = fn(*task.args, **task.kwargs)
            except (KeyboardInterrupt, SystemExit, GeneratorExit):
                raise
            except BaseException as e:
                _raise(task, e)
            progress.advance(bar, task.weight)
            yield result


# --- a local process pool ----------------------------------------------------------------------------------
@contextlib.contextmanager
def single_openmp_thread():
    """Processes started inside get ``OMP_NUM_THREADS=1`` (the variable must be set before a library starts its
    thread pool, so in the environment the processes inherit)."""
    old = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("OMP_NUM_THREADS", None)
        else:
            os.environ["OMP_NUM_THREADS"] = old


def _worker_start(user_set: bool) -> None:
    """A local worker process's initializer: Ctrl-C left to the main process (:func:`ignore_in_worker`), and the
    allocator set as in the ``ctem`` command's own process (:mod:`ctem.allocator`) unless the user's environment
    (``user_set``: as the parent found it) chose it."""
    ignore_in_worker()
    allocator.keep_freed_memory(user_set)


def _call(fn, args, kwargs):
    return fn(*args, **kwargs)


def _run_pool(fn, tasks: list[Task], workers: int, description: str) -> Iterator[Any]:
    ctx = multiprocessing.get_context("spawn")
    with single_openmp_thread(), deferred():  # a Ctrl-C while the workers start waits until they are known
        pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_start,
                                   initargs=(allocator.USER_SET,))
        try:
            futures = [pool.submit(_call, fn, t.args, dict(t.kwargs)) for t in tasks]
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    index = {f: i for i, f in enumerate(futures)}
    done: dict[int, Any] = {}
    try:
        with make_progress() as progress:
            bar = progress.add_task(description, total=sum(t.weight for t in tasks))
            pending = set(futures)
            nxt = 0
            while nxt < len(tasks):
                if nxt not in done:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in sorted(finished, key=index.__getitem__):
                        i = index[f]
                        try:
                            done[i] = f.result()
                        except BrokenProcessPool as e:
                            raise _died(tasks[i]) from e
                        except BaseException as e:
                            _raise(tasks[i], e)
                        progress.advance(bar, tasks[i].weight)
                while nxt in done:
                    result = done.pop(nxt)
                    nxt += 1
                    yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# --- Dask ---------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def dask_client(cluster: Any):
    """A ``distributed.Client`` for ``cluster`` (an address, ``"local:N"`` or a Client, which is yielded as it
    is and left open); connection failures as one-line CtemErrors."""
    distributed = import_distributed()
    if isinstance(cluster, distributed.Client):
        yield cluster
        return
    if not isinstance(cluster, str):
        raise TypeError(f"cluster must be an address, 'local:N' or a distributed.Client, got {type(cluster).__name__}")
    with contextlib.ExitStack() as stack:
        if cluster.startswith("local:") or cluster == "local":
            n_text = cluster.partition(":")[2] or "2"
            if not n_text.isdigit() or int(n_text) < 1:
                raise CtemError(f"cluster {cluster!r}: local:N needs a worker count N >= 1")
            local = stack.enter_context(distributed.LocalCluster(
                n_workers=int(n_text), threads_per_worker=1, processes=True, dashboard_address=":0"))
            client = stack.enter_context(distributed.Client(local))
        else:
            try:
                client = distributed.Client(cluster, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as e:
                reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise CtemError(f"cannot connect to the Dask scheduler at {cluster}: {reason}") from None
            stack.enter_context(client)
        yield client


def _worker_check(paths: list[str]) -> tuple[str, list[str]]:
    """On a worker: its ctem version and which of ``paths`` it cannot see."""
    return ctem.__version__, [p for p in paths if not os.path.isdir(p)]


def _check_workers(client, shared: Sequence[Path | str], cluster: Any) -> None:
    paths = [str(Path(p).resolve()) for p in shared]
    try:
        answers = client.run(_worker_check, paths)
    except Exception as e:  # a worker that cannot import ctem fails to unpickle the check
        raise CtemError(f"Dask cluster {cluster}: the workers cannot run ctem ({type(e).__name__}: {e}); install "
                        f"ctem {ctem.__version__} on every worker") from None
    if not answers:

        log.warning(f"Dask cluster {cluster} has no workers yet: the tasks wait for some to join")
    for address, (version, missing) in sorted(answers.items()):
        if version != ctem.__version__:
            raise CtemError(f"Dask worker {address} runs ctem {version}, this process {ctem.__version__}: install "
                            f"the same version on every worker")
        if missing:
            raise CtemError(f"Dask worker {address} cannot see {missing[0]}: outputs must be on a file system that "
                            f"every worker shares")


def _run_dask(fn, tasks: list[Task], cluster: Any, description: str, resources, retries: int,
              shared: Sequence[Path | str]) -> Iterator[Any]:
    distributed = import_distributed()
    with dask_client(cluster) as client:
        _check_workers(client, shared, cluster)
        run = uuid.uuid4().hex[:8]
        futures = []
        try:
            for i, t in enumerate(tasks):
                futures.append(client.submit(_call, fn, t.args, dict(t.kwargs), key=f"ctem-{description}-{run}-{i}",
                                             pure=False, retries=retries,
                                             resources=dict(t.resources or resources or {}) or None))
            index = {f.key: i for i, f in enumerate(futures)}
            done: dict[int, Any] = {}
            nxt = 0
            with make_progress() as progress:
                bar = progress.add_task(description, total=sum(t.weight for t in tasks))
                finished = distributed.as_completed(futures)
                while nxt < len(tasks):
                    if nxt not in done:
                        f = next(finished)
                        i = index[f.key]
                        done[i] = _dask_result(f, tasks[i], distributed)
                        progress.advance(bar, tasks[i].weight)
                        f.release()
                    while nxt in done:
                        result = done.pop(nxt)
                        nxt += 1
                        yield result
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                with contextlib.suppress(Exception):
                    client.cancel(pending)


def _dask_result(future, task: Task, distributed) -> Any:
    if future.status == "error":
        e = future.exception()
        if isinstance(e, distributed.scheduler.KilledWorker):
            last = getattr(getattr(e, "last_worker", None), "address", None)
            raise _died(task, f"{e.allowed_failures + 1} times, the last on {last}" if last else "") from None
        _raise(task, e)
    try:
        return future.result()
    except distributed.scheduler.KilledWorker as e:
        raise _died(task) from e


__all__ = ["CLUSTER_ENV", "INSTALL_HINT", "Task", "TaskError", "dask_client", "import_distributed",
           "resolve_cluster", "run_tasks", "single_openmp_thread"]
