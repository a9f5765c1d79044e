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
rows; an unreachable scheduler is a one-line RuntimeError after a 5 s connect timeout
(``sims.parallel``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, run_closed_loop
from robust_dexterity.sims.hand.gains import controller_params
from robust_dexterity.sims.parallel import TasksInterrupted, default_workers, run_tasks
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.scenarios import Y_RANGE

X_SPREAD = 0.005  # m, +- around the paper's x_o0 = -17.5 mm
THETA_SPREAD = math.radians(3.0)  # rad
# Ctrl-C during a campaign (``done`` of ``total`` runs finished, their rows in ``results``).
MonteCarloInterrupted = TasksInterrupted
__all__ = ["MonteCarloInterrupted", "default_workers", "draw_cases", "run_case", "run_monte_carlo"]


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


def _run_case_task(task) -> dict:
    case, gain = task
    return run_case(case, gain)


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
    an own client closed) and raises :class:`MonteCarloInterrupted` with the finished rows
    (``sims.parallel.run_tasks``)."""
    controllers = tuple(gains)
    cases = draw_cases(runs, seed, controllers, duration)
    tasks = [(case, gains[case.controller]) for case in cases]
    rows, backend = run_tasks(
        _run_case_task,
        tasks,
        workers=workers,
        scheduler=scheduler,
        client=client,
        progress="Monte Carlo" if progress else None,
    )
    return {
        "runs": runs,
        "seed": seed,
        "duration_s": duration,
        "controllers": list(controllers),
        **backend,
        "summary": _summarize(rows, controllers),
        "rows": rows,
    }
