"""Monte Carlo campaign of the closed loop over the contact uncertainty delta and initial grasps.

Run k draws, from ``SeedSequence(seed, spawn_key=(k,))``, delta uniform on Delta = [-4, 5] mm and an
initial grasp around the paper's IC1 (even k) or IC2 (odd k): x_o0 = the IC's pose + (U(-5, 5) mm,
U(-3, 3) mm clipped to the paper's y range [36.5, 66.5] mm, U(-3, 3) deg), zero velocities, the
fingers grasping the true object, IK(x_o0, delta); the target is the paper's move from there
(``closed_loop.MOVE``). Every controller runs every case. A run succeeds when the grasp is kept (no contact unloaded for more than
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
from robust_dexterity.sims.hand.closed_loop import (
    INITIAL_CONDITIONS,
    ClosedLoopConfig,
    run_closed_loop,
)
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.hand.results import (
    ControllerSummary,
    Ic2NotRun,
    Ic2Statement,
    MonteCarloResult,
    MonteCarloRun,
    Rates,
    RmsStatistics,
)
from robust_dexterity.sims.parallel import TasksInterrupted, default_workers, run_tasks
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.scenarios import Y_RANGE
from scipy.stats import beta as beta_distribution

X_SPREAD = 0.005  # m, +- around the paper's x_o0 = -17.5 mm
Y_SPREAD = 0.003  # m, +- around the IC's y (clipped to the paper's range)
THETA_SPREAD = math.radians(3.0)  # rad
CONFIDENCE = 0.99  # two-sided Clopper-Pearson intervals of the rates


def clopper_pearson(successes: int, trials: int, confidence: float = CONFIDENCE):
    """Two-sided exact binomial interval (lower, upper) of a rate."""
    if trials == 0:
        return (0.0, 1.0)
    a = 1.0 - confidence
    lower = (
        0.0 if successes == 0 else beta_distribution.ppf(a / 2, successes, trials - successes + 1)
    )
    upper = (
        1.0
        if successes == trials
        else beta_distribution.ppf(1 - a / 2, successes + 1, trials - successes)
    )
    return (float(lower), float(upper))


# Ctrl-C during a campaign (``done`` of ``total`` runs finished, their rows in ``results``).
MonteCarloInterrupted = TasksInterrupted
__all__ = [
    "MonteCarloInterrupted",
    "default_workers",
    "draw_cases",
    "result_from_json",
    "run_case",
    "run_from_params",
    "run_monte_carlo",
    "summarize",
]


@dataclass(frozen=True)
class MonteCarloCase:
    index: int
    controller: str
    delta: float
    initial_pose: tuple[float, float, float]
    duration: float
    ic: int = 1  # the paper's initial condition the grasp is drawn around


def draw_cases(runs: int, seed: int, controllers, duration: float) -> list[MonteCarloCase]:
    """``runs`` draws of (delta, x_o0), each simulated with every controller."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs={runs!r} must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative integer")
    cases = []
    for k in range(runs):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
        ic = 1 if k % 2 == 0 else 2
        x_ic = INITIAL_CONDITIONS[ic][1]
        delta = float(rng.uniform(*DELTA_RANGE))
        y_low = max(Y_RANGE[0], x_ic[1] - Y_SPREAD)
        y_high = min(Y_RANGE[1], x_ic[1] + Y_SPREAD)
        pose = (
            float(x_ic[0] + rng.uniform(-X_SPREAD, X_SPREAD)),
            float(rng.uniform(y_low, y_high)),
            float(x_ic[2] + rng.uniform(-THETA_SPREAD, THETA_SPREAD)),
        )
        for name in controllers:
            cases.append(MonteCarloCase(k, name, delta, pose, duration, ic))
    return cases


def run_case(case: MonteCarloCase, gain) -> MonteCarloRun:
    """One simulation (top-level, so process pools and Dask workers can pickle it)."""
    config = ClosedLoopConfig(
        ic=case.ic,
        delta=case.delta,
        initial_pose=np.array(case.initial_pose),
        duration=case.duration,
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
    return MonteCarloRun(
        index=case.index,
        controller=case.controller,
        ic=case.ic,
        delta_mm=case.delta * 1e3,
        initial_pose=list(case.initial_pose),
        **{k: metrics.get(k) for k in keep},
    )


def _rates(rows: list[MonteCarloRun]) -> Rates:
    n = len(rows)
    rates = {}
    for key in ("success", "grasp_kept"):
        k = sum(bool(getattr(r, key)) for r in rows)
        rates[f"{key}_rate"] = k / n if n else math.nan
        rates[f"{key}_ci99"] = clopper_pearson(k, n)
    rms = np.array([r.rms_position_error_mm or math.inf for r in rows if r.completed])
    rms = rms[np.isfinite(rms)]
    stats = None
    if rms.size:
        q5, q50, q95 = np.percentile(rms, [5, 50, 95])
        stats = RmsStatistics(
            mean=float(rms.mean()),
            p5=float(q5),
            median=float(q50),
            p95=float(q95),
            max=float(rms.max()),
            runs_with_a_value=int(rms.size),
        )
    return Rates(runs=n, **rates, rms_position_error_mm=stats)


def summarize(rows: list[MonteCarloRun], controllers) -> dict[str, ControllerSummary]:
    """Rates, intervals and RMS statistics per controller, overall and per IC."""
    summary = {}
    for name in controllers:
        mine = [r for r in rows if r.controller == name]
        summary[name] = ControllerSummary(
            **vars(_rates(mine)),
            by_ic={f"IC{ic}": _rates([r for r in mine if r.ic == ic]) for ic in (1, 2)},
        )
    return summary


def ic2_statement(
    summary: dict[str, ControllerSummary], controller: str = "delta"
) -> Ic2Statement | Ic2NotRun:
    """The paper's "C^Delta loses stability at IC2", judged on the campaign: the fraction of IC2
    runs of ``controller`` that lose the grasp (diverge or let go), with its 99 % interval;
    reproduced when the interval lies above 1/2, refuted when it lies below, else inconclusive."""
    if controller not in summary:
        return Ic2NotRun(verdict="not run", controller=controller)
    ic2 = summary[controller].by_ic["IC2"]
    n = ic2.runs
    lost = n - round(ic2.grasp_kept_rate * n) if n else 0
    low, high = clopper_pearson(lost, n)
    verdict = "reproduced" if low > 0.5 else "refuted" if high < 0.5 else "inconclusive"
    return Ic2Statement(
        controller=controller,
        ic2_runs=n,
        ic2_grasp_lost=lost,
        ic2_grasp_lost_rate=lost / n if n else math.nan,
        ic2_grasp_lost_ci99=(low, high),
        verdict=verdict,
    )


def _run_case_task(task) -> MonteCarloRun:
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
) -> MonteCarloResult:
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
    summary = summarize(rows, controllers)
    return MonteCarloResult(
        runs=runs,
        seed=seed,
        duration_s=duration,
        controllers=list(controllers),
        **backend,
        summary=summary,
        ic2_statement=ic2_statement(summary),
        rows=rows,
    )


def result_from_json(data: dict) -> MonteCarloResult:
    """A campaign read back from its JSON (``montecarlo.json``): the rows as written, the summary
    and the IC2 statement recomputed from them by the same code."""
    rows = [MonteCarloRun(**row) for row in data["rows"]]
    summary = summarize(rows, data["controllers"])
    return MonteCarloResult(
        runs=data["runs"],
        seed=data["seed"],
        duration_s=data["duration_s"],
        controllers=list(data["controllers"]),
        backend=data["backend"],
        workers=data.get("workers"),
        scheduler=data.get("scheduler"),
        summary=summary,
        ic2_statement=ic2_statement(summary),
        rows=rows,
    )


def run_from_params(params, gains_root, *, progress: bool = True) -> MonteCarloResult:
    """The campaign of a ``sims.hand.params.MonteCarloParams``, its gains from the cache under
    ``gains_root`` (synthesized there when missing): what ``rdex hand montecarlo`` and the demo run."""
    synthesis = params.synthesis.synthesis()
    gains = {n: controller_gain(n, gains_root, synthesis)[0] for n in params.controllers}
    return run_monte_carlo(
        params.runs,
        gains,
        seed=params.seed,
        duration=params.duration,
        workers=params.workers,
        scheduler=params.scheduler,
        progress=progress,
    )
