"""Benchmark of the hand's scenario sampler (the batched closed form against Drake's Linearize).

Measures, in one run on this machine (numbers are printed, never asserted):

1. ``sample_scenarios("xi", n)``: seconds per accepted scenario (IK, rejection on the joint box,
   equilibrium torques, complex-step linearization), and the projected time for 10^6 scenarios
   (target: 10^6 in under TARGET_SECONDS_FOR_1E6 s).
2. The same linear models from Drake: ``FirstOrderTaylorApproximation`` of the AutoDiffXd
   ``ObjectLevelModel`` per scenario (building the system included, as a per-sample scheme would),
   the baseline the batched closed form replaces; the ratio is the point.
3. ``sample_scenarios("delta", n)`` per scenario.

Run: ``python -m sims.bench_hand [--quick] [--million]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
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
    batch = sample_scenarios("xi", n, seed)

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
    args = parser.parse_args(argv)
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
