"""Independent tasks on a local process pool, a Dask cluster or in this process, stoppable by
Ctrl-C: the shared executor of the Monte Carlo campaigns (``sims.hand.montecarlo``,
``sims.hand.faults``, ``sims.viability.campaign``).

Every task is a top-level function of one picklable argument and deterministic in it, so the three
back ends give the same results in the same order (Drake's ``MultibodyPlantConfig`` and
``SimulatorConfig`` are made picklable here, through their YAML). Ctrl-C cancels the queued tasks,
stops the workers (pool workers ignore SIGINT themselves and are terminated; Dask futures are
cancelled and an own client closed) and raises :class:`TasksInterrupted` with the finished results.
"""

from __future__ import annotations

import contextlib
import copyreg
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from robust_dexterity.synthesis import cores
from robust_dexterity.synthesis.cores import (
    available_cores,
    frozen_heap,
    ignore_sigint,
    stop_pool,
)

DASK_CONNECT_TIMEOUT = 5.0  # s: an unreachable scheduler is an error after this, not after 30 s


def _config_from_yaml(schema, text: str):
    return yaml_load_typed(schema=schema, data=text)


def _config_to_yaml(config):
    return _config_from_yaml, (type(config), yaml_dump_typed(config))


# Tasks and results cross processes pickled, and Drake's config structs, which study parameters
# and run configs nest, do not pickle; their YAML form is exact (shortest round-trip doubles).
for _schema in (MultibodyPlantConfig, SimulatorConfig):
    copyreg.pickle(_schema, _config_to_yaml)


class TasksInterrupted(KeyboardInterrupt):
    """Ctrl-C: ``done`` of ``total`` tasks had finished (``results`` has None for the others)."""

    def __init__(self, done: int, total: int, results: list):
        super().__init__(f"interrupted after {done} of {total} tasks")
        self.done, self.total, self.results = done, total, results


def default_workers() -> int:
    """One worker per core this process may use."""
    return available_cores()


def check_workers(workers) -> int:
    """``workers`` checked (``synthesis.cores.check_workers``); None: one per core."""
    return default_workers() if workers is None else cores.check_workers(workers)


@contextlib.contextmanager
def interrupt_once():
    """For commands: the first Ctrl-C raises KeyboardInterrupt, every later one is ignored for the
    rest of the process, so a second press cannot break the clean-up or the exit (it hung or
    killed the process before). Outside the main thread it does nothing."""
    pressed = False

    def handler(signum, frame):
        nonlocal pressed
        pressed = True
        # SIG_IGN, not a Python handler: the interpreter resets Python handlers to the default
        # (die by SIGINT) while it shuts down, which a second press would then hit.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:
        yield
        return
    try:
        yield
    finally:
        if not pressed:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _sigint_ignored():
    """No second Ctrl-C while the workers are being stopped (only possible in the main thread)."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals go to the main thread anyway
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _pool(workers: int):
    """A pool whose workers ignore Ctrl-C, forked from a frozen heap (``cores.frozen_heap``)."""
    with frozen_heap():
        yield ProcessPoolExecutor(max_workers=workers, initializer=ignore_sigint)


def dask_client(scheduler: str):
    """A client of the scheduler at ``scheduler``; RuntimeError (one line) if it cannot be
    reached within DASK_CONNECT_TIMEOUT."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise RuntimeError(
            f"cannot reach the Dask scheduler at {scheduler!r} within "
            f"{DASK_CONNECT_TIMEOUT:g} s ({reason}); start one (dask scheduler) or drop "
            "--scheduler to use the local process pool"
        ) from None


def run_tasks(
    function: Callable,
    tasks: Sequence,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    progress: str | None = None,
    alongside: Callable[[], None] | None = None,
) -> tuple[list, dict]:
    """``[function(t) for t in tasks]`` and a description of the back end: on ``client`` or the
    Dask scheduler at ``scheduler`` if given, else serially (``workers == 1``) or on a process
    pool of ``workers`` (default: one per core). ``progress``: a tqdm bar with that title (shown
    only on a terminal). ``alongside``: work for this process while the workers run the tasks
    (it is called once they are submitted; serially, before them), e.g. the one run that draws
    into this process' Meshcat. Ctrl-C: :class:`TasksInterrupted`."""
    workers = check_workers(workers)
    own = client is None and scheduler is not None
    if own:
        client = dask_client(scheduler)  # before any work: a wrong address fails fast
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=progress, unit="task", disable=None)
    results: list = [None] * len(tasks)

    def done(i, value):
        results[i] = value
        if bar is not None:
            bar.update(1)

    try:
        alongside = alongside or (lambda: None)
        if client is not None:
            backend = {"backend": "dask", "scheduler": scheduler or str(client.scheduler.address)}
            _run_dask(function, tasks, client, done, alongside)
        elif workers == 1:
            backend = {"backend": "serial", "workers": 1}
            alongside()
            for i, task in enumerate(tasks):
                done(i, function(task))
        else:
            backend = {"backend": "process_pool", "workers": workers}
            _run_pool(function, tasks, workers, done, alongside)
    except KeyboardInterrupt:
        finished = sum(r is not None for r in results)
        raise TasksInterrupted(finished, len(results), results) from None
    finally:
        if bar is not None:
            bar.close()
        if own:
            with _sigint_ignored():
                client.close(timeout=2)
    return results, backend


def _run_pool(function, tasks, workers, done, alongside) -> None:
    with _pool(workers) as pool:
        futures: dict = {}
        try:
            futures = {pool.submit(function, task): i for i, task in enumerate(tasks)}
            alongside()
            for future in as_completed(futures):
                done(futures[future], future.result())
        except BaseException:
            with _sigint_ignored():
                stop_pool(pool)
            raise
        pool.shutdown(wait=True)


def _run_dask(function, tasks, client, done, alongside) -> None:
    from distributed import as_completed as dask_completed

    futures: dict = {}
    try:
        futures = {client.submit(function, task, pure=False): i for i, task in enumerate(tasks)}
        alongside()
        for future in dask_completed(list(futures)):
            done(futures[future], future.result())
    except BaseException:
        with _sigint_ignored():
            if futures:
                client.cancel(list(futures), force=True)
        raise
