"""Benchmark of the hand's scenario sampler (the batched closed form against Drake's Linearize).

Measures, in one run on this machine (numbers are printed, never asserted):

1. ``sample_scenarios("xi", n)``: seconds per accepted scenario (IK, rejection on the joint box,
   equilibrium torques, complex-step linearization), and the projected time for 10^6 scenarios
   (target: 10^6 in under TARGET_SECONDS_FOR_1E6 s).
2. The same linear models from Drake: ``FirstOrderTaylorApproximation`` of the AutoDiffXd
   ``ObjectLevelModel`` per scenario (building the system included, as a per-sample scheme would),
   the baseline the batched closed form replaces; the ratio is the point.
3. ``sample_scenarios("delta", n)`` per scenario.
4. ``--scaling``: the lean Xi sampler of the default (implemented-law) design model at
   N = 10^4, 10^5, 10^6, each in a fresh process: seconds and peak RSS.
5. ``--frontier``: the feasibility frontier of one common gain over Xi at full size (N = 16 607
   and 111 714): the smallest disk radius r (alpha 0.5) and the largest decay rate alpha (r 7),
   theta 30 deg, by bisection, each a full constraint-generation solve with its certificate and
   its time printed.

Run: ``python -m robust_dexterity.sims.bench.hand [--quick] [--million] [--scaling]
[--frontier [--sizes N ...]]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np
from robust_dexterity.synthesis.constraint_generation import solve_constraint_generation
from robust_dexterity.synthesis.controllers import SynthesisConfig, balanced_scenarios
from robust_dexterity.synthesis.dregion import DRegion, ProgramSpec, RegionInfeasibleError
from robust_dexterity.synthesis.scenarios import sample_scenarios
from robust_dexterity.systems.object_level_model import (
    ObjectLevelModel,
    linearize_object_level_model,
)

TARGET_SECONDS_FOR_1E6 = 100.0


def _time(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def bench_sampler(n: int, seed: int = 0) -> dict:
    sample_scenarios("xi", 100, seed)  # warm up imports and caches
    seconds = _time(lambda: sample_scenarios("xi", n, seed))
    delta_seconds = _time(lambda: sample_scenarios("delta", n, seed))
    return {
        "xi_samples": n,
        "xi_us_per_scenario": 1e6 * seconds / n,
        "xi_projected_s_for_1e6": 1e6 * seconds / n,
        "delta_us_per_scenario": 1e6 * delta_seconds / n,
    }


def bench_drake_baseline(n: int, seed: int = 0) -> dict:
    batch = sample_scenarios("xi", n, seed, design_model="paper")  # the AutoDiff system holds tau

    def per_sample():
        for k in range(n):
            system = ObjectLevelModel(
                delta=batch.delta[k], x_o_star=batch.x_o[k], tau_star=batch.tau[k]
            )
            a, b, _ = linearize_object_level_model(system)
            same = np.allclose(a, batch.A[k], rtol=1e-8, atol=1e-8 * np.abs(a).max())
            if not (same and np.allclose(b, batch.B[k], rtol=1e-8, atol=1e-8 * np.abs(b).max())):
                raise RuntimeError(f"Drake and the closed form disagree at scenario {k}")

    seconds = _time(per_sample)
    return {"drake_samples": n, "drake_us_per_scenario": 1e6 * seconds / n}


_SCALING_CHILD = """
import json, resource, sys, time
from robust_dexterity.synthesis.scenarios import sample_scenarios
n = int(sys.argv[1])
t = time.perf_counter()
b = sample_scenarios("xi", n, 0, lean=True)
print(json.dumps({"n": n, "seconds": time.perf_counter() - t,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3,
                  "acceptance_rate": b.acceptance_rate}))
"""


def bench_sampler_scaling(sizes=(10_000, 100_000, 1_000_000)) -> list[dict]:
    """Time and peak memory of the lean Xi sampler, each size in a fresh process."""
    rows = []
    for n in sizes:
        out = subprocess.run(
            [sys.executable, "-c", _SCALING_CHILD, str(n)],
            capture_output=True,
            text=True,
            check=True,
        )
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return rows


def _feasible(a_hat, b_hat, region: DRegion) -> tuple[bool, dict]:
    t0 = time.perf_counter()
    try:
        result = solve_constraint_generation(
            a_hat, b_hat, ProgramSpec(region, 1.0), find_support=False
        )
    except RegionInfeasibleError:
        return False, {"seconds": time.perf_counter() - t0}
    return result.solution.gamma < 0, {
        "seconds": time.perf_counter() - t0,
        "gamma": result.solution.gamma,
        "certificate": result.certificate,
    }


def feasibility_frontier(
    n: int,
    *,
    seed: int = 0,
    r_bracket=(0.6, 7.0),
    alpha_bracket=(0.5, 7.0),
    steps: int = 6,
    log=print,
) -> dict:
    """Smallest r (alpha 0.5) and largest alpha (r 7) at theta 30 deg for which one gain places
    all n Xi scenarios (implemented-law model) in the D-region: bisection, every step a full-size
    exact solve (constraint generation + certificate over all n)."""
    batch = sample_scenarios("xi", n, seed, lean=True)
    _, a_hat, b_hat = balanced_scenarios("feas", batch, SynthesisConfig(), in_place=False)
    out = {"N": n, "steps": []}

    def probe(region, what):
        ok, info = _feasible(a_hat, b_hat, region)
        row = {"what": what, "alpha": region.alpha, "r": region.r, "feasible": ok, **info}
        out["steps"].append(row)
        log(json.dumps(row))
        return ok

    # r: smallest feasible disk at alpha 0.5 (r must exceed alpha).
    lo, hi = r_bracket
    if probe(DRegion(alpha=0.5, theta_deg=30.0, r=lo), "r"):
        out["r_min"] = lo
    elif not probe(DRegion(alpha=0.5, theta_deg=30.0, r=hi), "r"):
        out["r_min"] = None  # infeasible even at the upper end
    else:
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            lo, hi = (
                (lo, mid)
                if probe(DRegion(alpha=0.5, theta_deg=30.0, r=mid), "r")
                else (
                    mid,
                    hi,
                )
            )
        out["r_min"] = hi
    # alpha: largest feasible decay rate at r = 7.
    lo, hi = alpha_bracket
    hi = min(hi, 6.99)
    if not probe(DRegion(alpha=lo, theta_deg=30.0, r=7.0), "alpha"):
        out["alpha_max"] = None
    elif probe(DRegion(alpha=hi, theta_deg=30.0, r=7.0), "alpha"):
        out["alpha_max"] = hi
    else:
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            lo, hi = (
                (mid, hi)
                if probe(DRegion(alpha=mid, theta_deg=30.0, r=7.0), "alpha")
                else (
                    lo,
                    mid,
                )
            )
        out["alpha_max"] = lo
    return out


def run(quick: bool = False, million: bool = False) -> dict:
    n = 1_000_000 if million else (20_000 if quick else 200_000)
    results = bench_sampler(n)
    results.update(bench_drake_baseline(10 if quick else 40))
    results["speedup_vs_drake"] = results["drake_us_per_scenario"] / results["xi_us_per_scenario"]
    results["target_s_for_1e6"] = TARGET_SECONDS_FOR_1E6
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2e4 scenarios, 10 Drake baselines")
    parser.add_argument("--million", action="store_true", help="time the full 10^6 scenarios")
    parser.add_argument(
        "--scaling",
        action="store_true",
        help="lean Xi sampler at 10^4, 10^5, 10^6 (fresh processes)",
    )
    parser.add_argument(
        "--frontier", action="store_true", help="feasibility frontier in r and alpha at full size"
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[16_607, 111_714])
    args = parser.parse_args(argv)
    if args.scaling:
        for row in bench_sampler_scaling():
            print(
                f"Xi sampler (lean, implemented model) N={row['n']}: {row['seconds']:.1f} s, "
                f"peak RSS {row['peak_rss_mb']:.0f} MB"
            )
        return 0
    if args.frontier:
        for n in args.sizes:
            t0 = time.perf_counter()
            res = feasibility_frontier(n)
            print(
                f"frontier N={n}: smallest r (alpha 0.5) = {res['r_min']}, largest alpha (r 7) = "
                f"{res['alpha_max']}; {len(res['steps'])} full-size solves, "
                f"slowest {max(s['seconds'] for s in res['steps']):.1f} s, "
                f"total {time.perf_counter() - t0:.0f} s"
            )
        return 0
    r = run(quick=args.quick, million=args.million)
    print(
        f"Xi sampler: {r['xi_us_per_scenario']:.1f} us/scenario over {r['xi_samples']} "
        f"(10^6 projected {r['xi_projected_s_for_1e6']:.0f} s, target {TARGET_SECONDS_FOR_1E6:.0f} s)"
    )
    print(f"Delta sampler: {r['delta_us_per_scenario']:.1f} us/scenario")
    print(
        f"Drake FirstOrderTaylorApproximation per scenario: {r['drake_us_per_scenario']:.0f} us "
        f"over {r['drake_samples']} -> batched closed form is {r['speedup_vs_drake']:.0f}x faster"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
