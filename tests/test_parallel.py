"""run_tasks: results in order, shared data, progress, errors: the same with 1 or 2 workers."""

from __future__ import annotations

import os
import signal
import struct
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from functools import partial

import pytest

from nnpid.parallel import Task, Tick, run_tasks


def _power(exponent: int, base: int, tick: Tick) -> int:
    tick(0.5)
    return base**exponent


def _fail(message: str, _: object, tick: Tick) -> None:
    raise ValueError(message)


@pytest.mark.parametrize("jobs", [1, 2])
def test_results_come_in_task_order_with_the_shared_data(jobs: int) -> None:
    tasks = [partial(_power, e) for e in range(7)]
    seen: list[tuple[float, int]] = []
    assert run_tasks(tasks, jobs, lambda done, total: seen.append((done, total)), 3) == [
        3**e for e in range(7)
    ]
    assert seen[-1] == (7.0, 7)  # every task done
    assert all(total == 7 and 0 <= done <= 7 for done, total in seen)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_tasks_exception_is_raised_in_the_caller(jobs: int) -> None:
    tasks = [partial(_power, 1), partial(_fail, "task 2 broke"), partial(_power, 2)]
    with pytest.raises(ValueError, match="task 2 broke"):
        run_tasks(tasks, jobs, shared=2)


def _killed_halfway_through_its_result(_: object, tick: Tick) -> None:
    """A worker killed (by the system, or by the pool's own terminate) in the middle of sending
    its result: the first bytes of a message are in the pipe, the rest never comes."""
    frame = sys._getframe()
    while frame.f_code.co_name != "_process_worker":  # the executor's loop in this worker
        frame = frame.f_back  # type: ignore[assignment]
    writer = frame.f_locals["result_queue"]._writer
    os.write(writer.fileno(), struct.pack("!i", 1 << 20) + b"the first bytes")
    os.kill(os.getpid(), signal.SIGKILL)


def _after(seconds: float, _: object, tick: Tick) -> float:
    time.sleep(seconds)
    return seconds


# These hung for good before the fix, in the pool's shutdown too: the thread method ends them.
@pytest.mark.timeout(60, method="thread")
@pytest.mark.parametrize("other", [_killed_halfway_through_its_result, partial(_after, 0.5)])
def test_a_worker_killed_halfway_through_its_result_breaks_the_pool_not_hangs_it(
    other: Task[object],
) -> None:
    """The executor reads a result to its end: while this process or a living worker kept a
    copy of the pipe's write end, the message never ended and the pool hung."""
    with pytest.raises(BrokenProcessPool):
        run_tasks([_killed_halfway_through_its_result, other], jobs=2)
