"""Cores and worker processes: how many cores this process may use (the parallel screen, the
process pools of sampling, the support search and ``sims``), and what the pools here do with
their workers: they ignore Ctrl-C, forked workers start from a heap frozen out of the garbage
collector (``frozen_heap``), and a pool with small results is stopped at once when no longer
needed (``stop_pool``)."""

from __future__ import annotations

import contextlib
import gc
import numbers
import os
import signal


def available_cores() -> int:
    """The cores this process may run on: its CPU affinity on Linux, every core elsewhere."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers) -> int:
    """``workers`` (processes for a job) as an int >= 1; ValueError naming it otherwise."""
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ValueError(f"workers={workers!r} must be a positive integer")
    return int(workers)


def ignore_sigint() -> None:
    """Pool worker initializer: Ctrl-C reaches the whole process group, but only the parent
    reacts; a worker interrupted mid-task would break the pool and leave the parent waiting."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def frozen_heap():
    """While a pool of forked workers runs: this process' objects frozen out of the garbage
    collector (``gc.freeze``), after collecting garbage once (about 0.1 s in a large process).

    * the workers' collections then never write to the objects they inherited, which would copy
      every page of this process' heap into each of them;
    * the pool's threads pickle the tasks and unpickle the results, and a collection they trigger
      must not find objects whose destructors have to run on this thread (a Meshcat in a
      reference cycle aborted a test run so)."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def stop_pool(pool) -> None:
    """Cancels the queued tasks of a ``ProcessPoolExecutor`` and terminates its workers now (a
    task in progress is lost). Only for pools whose results are small (one atomic pipe write):
    a worker killed while sending a large one leaves the pool's reader thread waiting for the
    rest forever, and the interpreter's exit with it. The pool's own thread cancels the queued
    tasks (``cancel_futures``); cancelling them here as well could race with its marking the
    pool broken (CPython 3.11 then raises InvalidStateError in that thread)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # stdlib: pid -> Process
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=1.0)
        if process.is_alive():
            process.kill()
            process.join(timeout=1.0)
