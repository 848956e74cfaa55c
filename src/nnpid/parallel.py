"""Independent pieces of work over worker processes, with the results in the order given.

Used by `reproduce`/`track` (one task per run, figure or CSV) and by the bench. Worker processes
ignore SIGINT (the parent handles it), are terminated at once when the parent is interrupted,
and die with the parent even when it is killed (PR_SET_PDEATHSIG on Linux, and a watchdog on
the parent's pid). Results do not depend on the number of workers: every task is seeded by
its own arguments, never by the process it runs in.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any, TypeVar

from nnpid.interrupts import raise_if_interrupted

T = TypeVar("T")
Tick = Callable[[float], None]
"""A task's progress: the fraction of it done, in [0, 1]."""
Task = Callable[[Any, Tick], T]
"""A piece of work, called with the read-only data shared by every task, and its tick."""

POLL_S = 0.25  # how often the parent reports progress while tasks run


def available_cores() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def run_tasks(
    tasks: Sequence[Task[T]],
    jobs: int,
    progress: Callable[[float, int], None] | None = None,
    shared: Any = None,
) -> list[T]:
    """Every task's result, in order; up to `jobs` at once in worker processes (1: in this one).

    Each task is called as task(shared, tick): `shared` is handed to each worker once when it
    starts (not once per task; with the fork start method, without being pickled), and tick may
    be called with the task's fraction done. progress(done, len(tasks)) is called with the tasks'
    summed fractions at least every POLL_S s. A task's exception is raised here, after the
    other workers are stopped. Tasks and their results must pickle.
    """
    done = [0.0] * len(tasks)

    def report() -> None:
        if progress is not None:
            progress(sum(done), len(tasks))

    if jobs <= 1 or len(tasks) <= 1:
        results = []
        for i, task in enumerate(tasks):

            def tick(fraction: float, i: int = i) -> None:
                done[i] = fraction
                report()

            results.append(task(shared, tick))
            raise_if_interrupted()
            tick(1.0)
        return results
    progress_slots = multiprocessing.RawArray("d", len(tasks))
    with worker_pool(min(jobs, len(tasks)), (progress_slots, shared)) as pool:
        futures = [pool.submit(_call, i, task) for i, task in enumerate(tasks)]
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            raise_if_interrupted()
            for future in finished:
                future.result()  # a failed task stops the others at once
            done[:] = [1.0 if f.done() else progress_slots[i] for i, f in enumerate(futures)]
            report()
        return [future.result() for future in futures]


_WORKER: tuple[Any, Any] = (None, None)  # in a worker: the progress slots and the shared data
_IN_WORKER = False
_FOREIGN_TASKS = 0  # tasks of another engine's pool running in this process (:func:`as_worker`)
_FOREIGN_LOCK = threading.Lock()


def in_worker() -> bool:
    """Whether this process is a worker of :func:`worker_pool` or runs a task of another
    engine's pool (it then runs one task at a time on its own core: the engine keeps to its
    serial kernel there)."""
    return _IN_WORKER or _FOREIGN_TASKS > 0


def as_worker(fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
    """fn(*args, **kwargs) run as a task of another engine's pool (a Dask worker): while it
    runs, this process counts as a worker (:func:`in_worker`)."""
    global _FOREIGN_TASKS
    with _FOREIGN_LOCK:
        _FOREIGN_TASKS += 1
    try:
        return fn(*args, **kwargs)
    finally:
        with _FOREIGN_LOCK:
            _FOREIGN_TASKS -= 1


def _call(index: int, task: Task[T]) -> T:
    slots, shared = _WORKER

    def tick(fraction: float) -> None:
        slots[index] = fraction

    return task(shared, tick)


class _Pool(ProcessPoolExecutor):
    """Forked workers all start at the first submit; from then on the results pipe's write end
    is theirs alone. This process never writes there, and its copy kept a message that a worker
    killed while sending it (by the system, or by worker_pool) from ever ending: the executor
    read on for good and the pool hung (CPython's concurrent.futures.process). The living
    workers' copies would keep it going too, so a watcher thread terminates every worker as soon
    as one has died: the read then ends, and the pool is broken (BrokenProcessPool)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._closing = threading.Event()
        self._watcher: threading.Thread | None = None

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        future = super().submit(fn, *args, **kwargs)
        writer = self._result_queue._writer  # type: ignore[attr-defined]
        if _CONTEXT is not None and not writer.closed:
            workers = list(self._processes.values())
            assert len(workers) == self._max_workers  # type: ignore[attr-defined]  # all forked
            writer.close()
            self._watcher = threading.Thread(target=self._watch, args=(workers,),
                                             name="nnpid-pool-watch", daemon=True)  # fmt: skip
            self._watcher.start()
        return future

    def _watch(self, workers: list[multiprocessing.process.BaseProcess]) -> None:
        """Until shutdown: once a worker has died, terminate the others."""
        while not self._closing.wait(WATCHDOG_PERIOD_S / 10):
            if any(worker.exitcode is not None for worker in workers):
                for worker in workers:
                    worker.terminate()
                return

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._closing.set()  # the workers now end on their own
        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        if wait and self._watcher is not None:
            self._watcher.join()


@contextmanager
def worker_pool(jobs: int, data: tuple[Any, Any] = (None, None)) -> Iterator[ProcessPoolExecutor]:
    """Worker processes that end with the block: at once if it is left by an exception.
    `data` is kept by each worker for run_tasks' tasks."""
    pool = _Pool(max_workers=jobs, mp_context=_CONTEXT, initializer=_worker_init,
                 initargs=(os.getpid(), data))  # fmt: skip
    try:
        yield pool
    except BaseException:
        for child in list((pool._processes or {}).values()):  # this pool's workers, no others
            child.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# Forked workers on Linux: they start at once, and each is the child of this process (Python
# 3.14's default "forkserver" would make them the server's, which the watchdog below watches).
_CONTEXT = multiprocessing.get_context("fork") if sys.platform == "linux" else None
PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCHDOG_PERIOD_S = 1.0


def _worker_init(parent: int, data: tuple[Any, Any]) -> None:
    """In each worker: leave SIGINT to the parent, and die with the parent."""
    global _WORKER, _IN_WORKER
    _WORKER, _IN_WORKER = data, True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform == "linux":
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    threading.Thread(target=_watch, args=(parent,), daemon=True).start()


def _watch(parent: int) -> None:
    """Exit as soon as the parent is gone (where PR_SET_PDEATHSIG is missing or came late)."""
    while os.getppid() == parent:
        time.sleep(WATCHDOG_PERIOD_S)
    os._exit(1)
