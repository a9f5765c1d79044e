"""The shared executor: same results in the same order on every back end, bad input first."""

import math
import os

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


@pytest.mark.parametrize("workers", [1, 2])
def test_work_alongside_runs_once_in_this_process_and_its_error_propagates(workers):
    seen = []
    results, _ = run_tasks(
        _pid, [0, 1, 2], workers=workers, alongside=lambda: seen.append(os.getpid())
    )
    assert seen == [os.getpid()] and len(results) == 3
    assert (set(results) == {os.getpid()}) == (workers == 1)  # the tasks ran elsewhere on a pool

    def fail():
        raise RuntimeError("alongside failed")

    with pytest.raises(RuntimeError, match="alongside failed"):
        run_tasks(_pid, [0, 1], workers=workers, alongside=fail)


def _pid(_task) -> int:
    return os.getpid()


def test_drakes_config_structs_and_the_run_configs_that_nest_them_pickle():
    """Pool tasks and results are pickled; Drake's structs go through their YAML, exactly."""
    import pickle

    import numpy as np
    from pydrake.multibody.plant import MultibodyPlantConfig
    from pydrake.systems.analysis import SimulatorConfig
    from robust_dexterity.sims.arm_hand.params import ArmHandParams
    from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig

    config = ClosedLoopConfig(
        plant=MultibodyPlantConfig(time_step=2e-3 / 3, contact_model="point"),
        simulator=SimulatorConfig(integration_scheme="radau3", accuracy=1e-6),
        initial_pose=np.array([0.01, 0.05, 0.1]),
    )
    back = pickle.loads(pickle.dumps(config))
    assert repr(back.plant) == repr(config.plant) and repr(back.simulator) == repr(config.simulator)
    assert back.plant.time_step == 2e-3 / 3  # not rounded
    assert back.contact == config.contact and back.geometry == config.geometry
    assert np.array_equal(back.initial_pose, config.initial_pose)
    params = ArmHandParams()
    assert repr(pickle.loads(pickle.dumps(params))) == repr(params)
