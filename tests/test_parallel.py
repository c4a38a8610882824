"""`sbi_churn.parallel`: pooled tasks, stateful workers in lockstep, errors reach the caller.

The workers' objects here are built-ins (a list, an int), so the worker processes need nothing
from the tests folder.
"""

from __future__ import annotations

import operator

import pytest

from sbi_churn.parallel import WorkerGroup, run_tasks


def test_a_group_calls_each_workers_own_object_and_answers_in_worker_order():
    with WorkerGroup(list, [([3, 1, 2],), ([5],), ([],)]) as group:
        assert len(group) == 3
        assert group.call("__len__", [(), (), ()]) == [3, 1, 0]
        group.call("append", [(7,), (8,), (9,)])  # state stays in each worker's process
        assert group.call("__getitem__", [(-1,), (-1,), (0,)]) == [7, 8, 9]


def test_a_workers_error_is_raised_with_its_traceback_and_the_group_stays_in_step():
    with WorkerGroup(list, [([1, 2],), ([3],)]) as group:
        with pytest.raises(ValueError, match="is not in list") as caught:
            group.call("index", [(9,), (3,)])  # worker 0 fails, worker 1 answers 0
        assert "in a worker process" in "".join(caught.value.__notes__)
        assert group.call("__len__", [(), ()]) == [2, 1]  # the next answers are the next call's


def test_a_factory_that_fails_is_reported_at_the_first_call():
    with WorkerGroup(int, [("12",), ("twelve",)]) as group:
        with pytest.raises(ValueError, match="twelve"):
            group.call("bit_length", [(), ()])


def test_close_ends_the_workers_and_may_be_called_twice():
    group = WorkerGroup(list, [((),)])
    processes = list(group._processes)
    group.close()
    group.close()
    assert all(p.returncode == 0 for p in processes)


@pytest.mark.parametrize("workers", [1, 2])
def test_tasks_give_the_same_results_in_this_process_and_in_a_pool(workers):
    done = []
    run_tasks(operator.mul, [(i, i) for i in range(6)], workers, done.append)
    assert sorted(done) == [i * i for i in range(6)]


def test_a_failing_task_is_raised_in_the_caller():
    with pytest.raises(ZeroDivisionError):
        run_tasks(operator.truediv, [(1, 1), (1, 0)], 2, lambda _: None)
