"""run_tasks: results in order, shared data, progress, errors: the same with 1 or 2 workers."""

from __future__ import annotations

from functools import partial

import pytest

from nnpid.parallel import Tick, run_tasks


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
