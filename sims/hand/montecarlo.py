"""Monte Carlo campaign of the closed loop over the contact uncertainty delta and initial grasps.

Run k draws, from ``SeedSequence(seed, spawn_key=(k,))``, delta uniform on Delta = [-4, 5] mm and an
initial object pose with y uniform on the paper's [36.5, 66.5] mm, x = -17.5 mm + U(-5, 5) mm and
theta U(-3, 3) deg (zero velocities; the fingers grasp the true object, IK(x_o0, delta)). Every
controller runs every case. A run succeeds when the grasp is kept (no contact unloaded for more than
20 ms), each contact slides less than ``SLIP_TOLERANCE`` (2 mm) and the RMS tracking errors stay
below ``RMS_TOLERANCE`` (5 mm) and ``RMS_ANGLE_TOLERANCE`` (5 deg) (see ``sims.hand_closed_loop``).

The simulations are independent and bound by the Python interpreter, so they run on a process pool
sized to the machine (``concurrent.futures.ProcessPoolExecutor``), or on a Dask distributed cluster
(``scheduler=ADDRESS``). Each run is deterministic in its case, so both give identical results for
the same seed. Ctrl-C stops a campaign at once: queued runs are cancelled, pool workers (which
ignore SIGINT themselves) are terminated, and :class:`MonteCarloInterrupted` carries the finished
rows; an unreachable scheduler is a one-line RuntimeError after ``DASK_CONNECT_TIMEOUT``.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, run_closed_loop
from robust_dexterity.sims.hand.gains import controller_params
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.scenarios import Y_RANGE

X_SPREAD = 0.005  # m, +- around the paper's x_o0 = -17.5 mm
THETA_SPREAD = math.radians(3.0)  # rad


@dataclass(frozen=True)
class MonteCarloCase:
    index: int
    controller: str
    delta: float
    initial_pose: tuple[float, float, float]
    duration: float


def draw_cases(runs: int, seed: int, controllers, duration: float) -> list[MonteCarloCase]:
    """``runs`` draws of (delta, x_o0), each simulated with every controller."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs={runs!r} must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative integer")
    cases = []
    for k in range(runs):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
        delta = float(rng.uniform(*DELTA_RANGE))
        pose = (
            -0.0175 + float(rng.uniform(-X_SPREAD, X_SPREAD)),
            float(rng.uniform(*Y_RANGE)),
            float(rng.uniform(-THETA_SPREAD, THETA_SPREAD)),
        )
        for name in controllers:
            cases.append(MonteCarloCase(k, name, delta, pose, duration))
    return cases


def run_case(case: MonteCarloCase, gain) -> dict:
    """One simulation (top-level, so process pools and Dask workers can pickle it)."""
    config = ClosedLoopConfig(
        ic=1, delta=case.delta, initial_pose=np.array(case.initial_pose), duration=case.duration
    )
    try:
        metrics = run_closed_loop(config, controller_params(np.asarray(gain))).metrics
    except (RuntimeError, ValueError) as err:  # e.g. no grasp at that pose: a failed run
        metrics = {"completed": False, "failure": str(err), "success": False, "grasp_kept": False}
    keep = (
        "completed",
        "failure",
        "success",
        "grasp_kept",
        "rms_position_error_mm",
        "rms_angle_error_deg",
        "final_position_error_mm",
        "max_cone_ratio",
        "slip_mm",
    )
    return {
        "index": case.index,
        "controller": case.controller,
        "delta_mm": case.delta * 1e3,
        "initial_pose": list(case.initial_pose),
        **{k: metrics.get(k) for k in keep},
    }


def _summarize(rows: list[dict], controllers) -> dict:
    summary = {}
    for name in controllers:
        mine = [r for r in rows if r["controller"] == name]
        n = len(mine)
        summary[name] = {
            "runs": n,
            "success_rate": sum(bool(r["success"]) for r in mine) / n if n else math.nan,
            "grasp_kept_rate": sum(bool(r["grasp_kept"]) for r in mine) / n if n else math.nan,
            "median_rms_position_error_mm": float(
                np.median([r["rms_position_error_mm"] or math.inf for r in mine])
            )
            if n
            else math.nan,
        }
    return summary


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class MonteCarloInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign: the pending runs were cancelled and the workers stopped.
    ``done`` of ``total`` runs had finished (their rows are in ``rows``, the rest are None)."""

    def __init__(self, done: int, total: int, rows: list):
        super().__init__(f"interrupted after {done} of {total} runs")
        self.done, self.total, self.rows = done, total, rows


DASK_CONNECT_TIMEOUT = 5.0  # s: an unreachable scheduler is an error after this, not after 30 s


def _ignore_sigint() -> None:
    """Pool worker initializer: Ctrl-C reaches the whole process group, but only the parent
    reacts (it cancels the queue and terminates the workers); a worker interrupted mid-task would
    break the pool and leave the parent waiting for ever."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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


def _stop_pool(pool: ProcessPoolExecutor, futures) -> None:
    """Cancels the queued runs and terminates the workers now (a run in progress is lost)."""
    for future in futures:
        future.cancel()
    processes = list(getattr(pool, "_processes", {}).values())  # stdlib: pid -> Process
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=1.0)
        if process.is_alive():
            process.kill()
            process.join(timeout=1.0)


def _run_pool(cases, gains, workers, rows, bar) -> None:
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    futures: dict = {}
    try:
        futures = {
            pool.submit(run_case, case, gains[case.controller]): i for i, case in enumerate(cases)
        }
        for future in as_completed(futures):
            rows[futures[future]] = future.result()
            if bar is not None:
                bar.update(1)
    except BaseException:
        with _sigint_ignored():
            _stop_pool(pool, futures)
        raise
    pool.shutdown(wait=True)


def _dask_client(scheduler: str):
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


def _run_dask(cases, gains, client, rows, bar) -> None:
    from distributed import as_completed as dask_completed

    futures: dict = {}
    try:
        futures = {
            client.submit(run_case, case, gains[case.controller], pure=False): i
            for i, case in enumerate(cases)
        }
        for future in dask_completed(list(futures)):
            rows[futures[future]] = future.result()
            if bar is not None:
                bar.update(1)
    except BaseException:
        with _sigint_ignored():
            if futures:
                client.cancel(list(futures), force=True)
        raise


def run_monte_carlo(
    runs: int,
    gains: dict,
    *,
    seed: int = 0,
    duration: float = 4.0,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    progress: bool = True,
) -> dict:
    """The campaign: ``gains`` maps controller name -> L_c (SI). Local process pool by default;
    ``scheduler`` (an address such as tcp://host:8786) or ``client`` (a dask.distributed Client)
    runs it on a Dask cluster. Rows come back in case order whatever the execution order.

    Ctrl-C cancels the pending runs, stops the workers (pool: terminated; Dask: futures cancelled,
    an own client closed) and raises :class:`MonteCarloInterrupted` with the finished rows."""
    controllers = tuple(gains)
    cases = draw_cases(runs, seed, controllers, duration)
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be a positive integer")
    own = client is None and scheduler is not None
    if own:
        client = _dask_client(scheduler)  # before any work: a wrong address fails fast
    bar = None
    if progress:
        from tqdm import tqdm

        # disable=None: no bar when stderr is not a terminal (logs, pipes, tests).
        bar = tqdm(total=len(cases), desc="Monte Carlo", unit="run", disable=None)
    rows: list[dict | None] = [None] * len(cases)
    try:
        if client is not None:
            backend = {"backend": "dask", "scheduler": scheduler or str(client.scheduler.address)}
            _run_dask(cases, gains, client, rows, bar)
        elif workers == 1:
            backend = {"backend": "serial", "workers": 1}
            for i, case in enumerate(cases):
                rows[i] = run_case(case, gains[case.controller])
                if bar is not None:
                    bar.update(1)
        else:
            backend = {"backend": "process_pool", "workers": workers}
            _run_pool(cases, gains, workers, rows, bar)
    except KeyboardInterrupt:
        done = sum(r is not None for r in rows)
        raise MonteCarloInterrupted(done, len(rows), rows) from None
    finally:
        if bar is not None:
            bar.close()
        if own:
            with _sigint_ignored():
                client.close(timeout=2)
    return {
        "runs": runs,
        "seed": seed,
        "duration_s": duration,
        "controllers": list(controllers),
        **backend,
        "summary": _summarize(rows, controllers),
        "rows": rows,
    }
