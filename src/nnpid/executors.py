"""Where independent units of work run: this process, local worker processes (`--jobs`), or a
Dask distributed cluster (`--executor dask`, a local one or an existing scheduler at
`--address`; docs/benchmark.md says why Dask).

Every pool is a :class:`concurrent.futures.Executor` (Dask's through ``Client.get_executor``),
so the bench and the tuner submit the same tasks to either and read the results in the order
they chose: what a unit computes depends on its arguments only, never on where it ran.
Dask is imported only when it is asked for (it is the `distributed` extra).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from nnpid.failures import BadInput, RunFailed
from nnpid.names import EXECUTORS
from nnpid.parallel import as_worker, available_cores, worker_pool

CONNECT_TIMEOUT_S = 10.0  # how long to try to reach a scheduler at --address
WORKERS_TIMEOUT_S = 10.0  # how long to wait for a reached scheduler to have a worker


@dataclass(frozen=True)
class Pool:
    """Where tasks run: `executor` (None: in this process, one after the other) and how many
    run at once (`workers`: a caller keeps about twice that many in flight)."""

    executor: Executor | None
    workers: int
    where: str  # for messages and bench.json: "1 process", "2 processes", "dask tcp://…"


@contextmanager
def open_pool(executor: str = "local", jobs: int | None = None,
              address: str | None = None) -> Iterator[Pool]:  # fmt: skip
    """The pool of `executor` ("local": `jobs` processes, default 1; "dask": a local cluster of
    `jobs` single-threaded worker processes, default every core, or the scheduler at `address`),
    closed (its workers stopped, a local cluster's included) when the block ends.

    BadInput before any work: an unknown executor, --address without dask, a scheduler that
    cannot be reached or has no worker, workers whose nnpid code or numerical libraries differ
    from this process's (their results would too). RunFailed: the cluster is lost during the
    work (a resumed bench starts where it stopped).
    """
    if executor not in EXECUTORS:
        raise BadInput(f"--executor: unknown {executor!r} (one of {', '.join(EXECUTORS)})")
    if address is not None and executor != "dask":
        raise BadInput("--address needs --executor dask")
    if executor == "local":
        workers = jobs or 1
        if workers == 1:
            yield Pool(None, 1, "1 process")
            return
        with worker_pool(workers) as pool:
            yield Pool(pool, workers, f"{workers} processes")
        return
    with _dask(jobs, address) as pool:
        yield pool


@contextmanager
def _dask(jobs: int | None, address: str | None) -> Iterator[Pool]:
    try:
        from distributed import Client, LocalCluster
        from distributed.comm.core import CommClosedError
        from distributed.scheduler import KilledWorker
    except ImportError as exc:
        raise BadInput(
            f"--executor dask needs the distributed extra: pip install 'nnpid[distributed]' ({exc})"
        ) from None
    for name in ("distributed", "tornado", "bokeh"):  # their INFO lines are not ours to show
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    if address is None:
        workers = jobs or available_cores()
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0")  # fmt: skip
        client = Client(cluster)
        where = f"dask local cluster of {workers} processes"
    else:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, ValueError, TypeError) as exc:
            raise BadInput(f"--address {address}: {_line(exc)}") from None
        where = f"dask {address}"
    try:
        if address is not None:
            _check_workers(client, address)
        workers = sum(client.nthreads().values())
        try:
            yield Pool(_AsWorker(client.get_executor(pure=False)), workers, where)
        except (CommClosedError, KilledWorker) as exc:
            raise RunFailed(
                f"{where}: lost during the work ({_line(exc)}); run the same command again "
                "(a bench resumes)"
            ) from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class _AsWorker(Executor):
    """Dask's executor, each task run as a pool worker's (:func:`nnpid.parallel.as_worker`): a
    Dask worker of nnpid's local cluster has one thread (give a remote one one thread per
    core), so the engine keeps to its serial kernel there instead of
    spreading every task over every core of the machine."""

    def __init__(self, dask: Executor) -> None:
        self._dask = dask

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        return self._dask.submit(as_worker, fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._dask.shutdown(wait=wait)


def _check_workers(client: Any, address: str) -> None:
    """The scheduler at `address` has workers, running the same code as this process."""
    try:
        client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
    except (TimeoutError, OSError) as exc:
        raise BadInput(f"--address {address}: the scheduler has no worker ({_line(exc)})") from None
    mine = _fingerprint()
    theirs: dict[str, Any] = client.run(_fingerprint)
    other = sorted(worker for worker, found in theirs.items() if found != mine)
    if other:
        raise BadInput(
            f"--address {address}: worker {other[0]} runs other nnpid code or numerical "
            "libraries than this process (install the same nnpid there)"
        )


def _fingerprint() -> tuple[str, dict[str, str | None]]:
    """What a worker's results depend on besides their arguments: the nnpid source and the
    numerical libraries' versions (as in a bench's manifest)."""
    from nnpid.bench.store import code_hash, library_versions

    return code_hash(), library_versions()


def _line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
