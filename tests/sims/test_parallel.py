"""The shared executor: same results in the same order on every back end, bad input first."""

import math

import pytest
from robust_dexterity.sims.parallel import check_workers, dask_client, run_tasks


def test_serial_and_pool_give_the_same_results_in_task_order():
    tasks = list(range(12, 0, -1))
    serial, how = run_tasks(math.factorial, tasks, workers=1)
    pooled, how_pool = run_tasks(math.factorial, tasks, workers=2)
    assert serial == pooled == [math.factorial(n) for n in tasks]
    assert how == {"backend": "serial", "workers": 1}
    assert how_pool == {"backend": "process_pool", "workers": 2}


def test_bad_workers_and_unreachable_scheduler_are_clear_errors():
    with pytest.raises(ValueError, match="workers=0 must be a positive integer"):
        check_workers(0)
    with pytest.raises(
        RuntimeError, match=r"cannot reach the Dask scheduler at 'tcp://127\.0\.0\.1:9'"
    ):
        dask_client("tcp://127.0.0.1:9")
