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
the same seed.
"""

from __future__ import annotations

import math
import os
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
    runs it on a Dask cluster. Rows come back in case order whatever the execution order."""
    controllers = tuple(gains)
    cases = draw_cases(runs, seed, controllers, duration)
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be a positive integer")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cases), desc="Monte Carlo", unit="run")
    rows: list[dict | None] = [None] * len(cases)
    if scheduler is not None or client is not None:
        from distributed import Client
        from distributed import as_completed as dask_completed

        own = client is None
        client = Client(scheduler) if own else client
        try:
            futures = {
                client.submit(run_case, case, gains[case.controller], pure=False): i
                for i, case in enumerate(cases)
            }
            for future in dask_completed(list(futures)):
                rows[futures[future]] = future.result()
                if bar is not None:
                    bar.update(1)
        finally:
            if own:
                client.close()
        backend = {"backend": "dask", "scheduler": scheduler or str(client.scheduler.address)}
    elif workers == 1:
        for i, case in enumerate(cases):
            rows[i] = run_case(case, gains[case.controller])
            if bar is not None:
                bar.update(1)
        backend = {"backend": "serial", "workers": 1}
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {
                pool.submit(run_case, case, gains[case.controller]): i
                for i, case in enumerate(cases)
            }
            for future in as_completed(futures):
                rows[futures[future]] = future.result()
                if bar is not None:
                    bar.update(1)
        backend = {"backend": "process_pool", "workers": workers}
    if bar is not None:
        bar.close()
    return {
        "runs": runs,
        "seed": seed,
        "duration_s": duration,
        "controllers": list(controllers),
        **backend,
        "summary": _summarize(rows, controllers),
        "rows": rows,
    }
