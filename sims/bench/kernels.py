"""Benchmark of the torque-limited kernels (numbers printed, never asserted).

1. The certified inner kernel of the pendulum (:func:`synthesis.kernels.certified_pendulum_kernel`,
   1000 cells; target <= 10 ms) against, as the baseline measured in the same run, the exact
   kernel by backward integration (``solve_ivp``, DOP853, rtol 1e-12).
2. The extended Bravo algorithm at 1/50 and 1/200 against the same baseline.
3. The double pendulum's certificate (eq. 3.12 on 1296 cells plus the disturbance bound).

Run: ``python -m sims.bench_kernels [--json]``.
"""

from __future__ import annotations

import sys
import timeit

from robust_dexterity.sims.common import bench_main
from robust_dexterity.sims.kernels.study import double_pendulum_box, double_pendulum_dynamics
from robust_dexterity.synthesis import kernels as K

TARGET_CERTIFIED_MS = 10.0


def _best_of(function, number: int = 1, repeat: int = 5) -> float:
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def run(quick: bool = False) -> dict:
    params = K.PendulumParameters(length=K.FITTED_LENGTH)
    dynamics = K.pendulum_dynamics(params)
    repeat = 3 if quick else 7
    exact = _best_of(lambda: K.exact_kernel_boundary(params), repeat=repeat)
    certified = _best_of(
        lambda: K.certified_pendulum_kernel(params, 1000, dynamics=dynamics), repeat=repeat
    )
    bravo = {
        f"1/{round(1 / f)}": _best_of(
            lambda f=f: K.extended_bravo(params, f, dynamics=dynamics), repeat=1 if quick else 3
        )
        for f in (1 / 50, 1 / 200)
    }

    double = double_pendulum_dynamics()
    box = double_pendulum_box()
    certificate = _best_of(
        lambda: K.certify_invariant_set(
            double, box["q_min"], box["q_max"], box["v_max"], 1e-3, 0.05
        ),
        repeat=repeat,
    )
    return {
        "exact_integration_ms": 1e3 * exact,
        "certified_1000_cells_ms": 1e3 * certified,
        "certified_target_ms": TARGET_CERTIFIED_MS,
        "certified_over_exact": certified / exact,
        "bravo_ms": {k: 1e3 * v for k, v in bravo.items()},
        "bravo_over_exact": {k: v / exact for k, v in bravo.items()},
        "double_pendulum_certificate_ms": 1e3 * certificate,
    }


def print_report(results: dict, file=None) -> None:
    file = sys.stdout if file is None else file
    print("Torque-limited kernels (pendulum l = 2.0 m; double pendulum)", file=file)
    print(
        f"  exact kernel by integration (baseline): {results['exact_integration_ms']:.2f} ms",
        file=file,
    )
    print(
        f"  certified inner kernel, 1000 cells:      {results['certified_1000_cells_ms']:.2f} ms "
        f"({results['certified_over_exact']:.3f} x baseline; target <= "
        f"{results['certified_target_ms']:.0f} ms)",
        file=file,
    )
    for key, ms in results["bravo_ms"].items():
        print(
            f"  extended Bravo {key:>7}:                {ms:.1f} ms "
            f"({results['bravo_over_exact'][key]:.1f} x baseline)",
            file=file,
        )
    print(
        f"  double pendulum certificate:            {results['double_pendulum_certificate_ms']:.1f} ms",
        file=file,
    )


def main(argv=None) -> int:
    return bench_main(
        __doc__.splitlines()[0], run, print_report, argv, quick_help="fewer repetitions"
    )


if __name__ == "__main__":
    sys.exit(main())
