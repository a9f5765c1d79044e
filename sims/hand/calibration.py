"""Calibration sweep: is the paper's D-region (Sec. IV-C: alpha 0.5, theta 30 deg, r = 7) reachable
for C^Delta and C^Xi_feas as the hand's inertia and the design squeeze change?

The paper gives no masses, inertias or equilibrium squeeze. The open-loop saddle of the design
model (torques held fixed) grows like sqrt(squeeze / inertia), and the disk |s| < 7 has to hold
every scenario's closed loop with one gain, so both choices decide feasibility. For each mass
factor k (links k * 0.5 kg/m, object k * 30 g, i.e. the original calibration times k) and each
design squeeze f (N per contact), this solves

* C^Delta: program (16) on the 46-point Delta grid at the design equilibrium, squeeze f;
* C^Xi_feas: program (16) on the first N = 112 samples of Xi (Theorem 1, eps 0.5, beta 1e-3,
  d = 40; seed 0), squeeze uniform on [f / 2, 2 f] (the ratio of the original (0.5, 2) N range
  around 1 N);

in balanced coordinates (as ``synthesis.controllers`` does), Clarabel, mu = 1, and prints gamma*
(negative: the region is reachable) and the largest open-loop real pole.

    python -m robust_dexterity.sims.hand.calibration [--masses 1 3 10]
        [--squeeze 0.2 0.05 0.02 0.01 0.005] [--r R] [--design-model paper|implemented] [--json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from robust_dexterity.models.hand import HandGeometry
from robust_dexterity.sims.common import print_json
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    balancing_scaling,
    required_samples,
)
from robust_dexterity.synthesis.dregion import DRegion, ProgramSpec, solve_region_program
from robust_dexterity.synthesis.hand_dynamics import DESIGN_MODELS
from robust_dexterity.synthesis.scenarios import delta_grid, sample_scenarios

# The original calibration that the mass factor multiplies.
BASE_LINK_MASS_PER_LENGTH = 0.5  # kg/m
BASE_OBJECT_MASS = 0.03  # kg
SQUEEZE_RANGE_RATIO = (0.5, 2.0)  # Xi squeeze range as multiples of the design squeeze


def geometry_for(mass_factor: float) -> HandGeometry:
    return HandGeometry(
        link_mass_per_length=BASE_LINK_MASS_PER_LENGTH * mass_factor,
        object_mass=BASE_OBJECT_MASS * mass_factor,
    )


def region_gamma(A: np.ndarray, B: np.ndarray, spec: ProgramSpec) -> float:
    """gamma* of program (16) + (27) in the balanced coordinates (any sign)."""
    t = balancing_scaling(A)
    A_hat = A * t[None, None, :] / t[None, :, None]
    B_hat = B / t[None, :, None]
    return float(solve_region_program(A_hat, B_hat, spec, require_region=False).gamma)


def sweep_point(
    mass_factor: float, squeeze: float, config: SynthesisConfig, design_model: str = "paper"
) -> dict:
    geometry = geometry_for(mass_factor)
    spec = ProgramSpec(config.region, config.mu)
    n_feas = required_samples("feas", config)["N"]
    squeeze_range = (SQUEEZE_RANGE_RATIO[0] * squeeze, SQUEEZE_RANGE_RATIO[1] * squeeze)
    t0 = time.perf_counter()
    # On the paper's torques-held model the squeeze sets the saddle rate; on the implemented-law
    # model it should not matter at delta = 0 (docs/hand.md, "Design models"): the sweep shows both.
    grid = delta_grid(geometry=geometry, normal_force=squeeze, design_model=design_model)
    xi = sample_scenarios(
        "xi",
        n_feas,
        seed=config.seed,
        geometry=geometry,
        normal_force_range=squeeze_range,
        design_model=design_model,
    )
    row = {
        "design_model": design_model,
        "mass_factor": mass_factor,
        "link_mass_per_length_kg_per_m": geometry.link_mass_per_length,
        "object_mass_kg": geometry.object_mass,
        "squeeze_N": squeeze,
        "xi_squeeze_range_N": squeeze_range,
        "open_loop_max_real_delta": float(np.linalg.eigvals(grid.A).real.max()),
        "open_loop_max_real_xi": float(np.linalg.eigvals(xi.A).real.max()),
        "gamma_delta": region_gamma(grid.A, grid.B, spec),
        "gamma_feas": region_gamma(xi.A, xi.B, spec),
        "n_feas": int(n_feas),
    }
    row["feasible_delta"] = row["gamma_delta"] < 0
    row["feasible_feas"] = row["gamma_feas"] < 0
    row["time_s"] = time.perf_counter() - t0
    return row


def format_table(rows: list[dict]) -> str:
    lines = [
        "| masses | squeeze (N) | Xi squeeze (N) | open-loop max Re (Delta / Xi, 1/s) "
        "| C^Delta gamma* | C^Xi_feas gamma* |",
        "|---|---|---|---|---|---|",
    ]

    def verdict(g: float) -> str:
        return f"{g:.2e} ({'feasible' if g < 0 else 'infeasible'})"

    for r in rows:
        lines.append(
            f"| x{r['mass_factor']:g} | {r['squeeze_N']:g} | "
            f"{r['xi_squeeze_range_N'][0]:g}-{r['xi_squeeze_range_N'][1]:g} | "
            f"{r['open_loop_max_real_delta']:.1f} / {r['open_loop_max_real_xi']:.1f} | "
            f"{verdict(r['gamma_delta'])} | {verdict(r['gamma_feas'])} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--masses", type=float, nargs="+", default=[1.0, 3.0, 10.0])
    parser.add_argument("--squeeze", type=float, nargs="+", default=[0.2, 0.05, 0.02, 0.01, 0.005])
    parser.add_argument("--r", type=float, default=None, help="disk radius (default: paper's 7)")
    parser.add_argument(
        "--design-model",
        choices=DESIGN_MODELS,
        default="paper",
        help="the model the programs are posed on (paper: torques held; implemented: law (3))",
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    for value in (*args.masses, *args.squeeze):
        if not value > 0:
            raise ValueError(f"mass factors and squeeze forces must be positive, got {value!r}")
    config = SynthesisConfig()
    if args.r is not None:
        config = SynthesisConfig(region=DRegion(r=args.r))
    rows = []
    try:
        for k in args.masses:
            for f in args.squeeze:
                rows.append(sweep_point(k, f, config, args.design_model))
    except ValueError as err:  # e.g. a squeeze the implemented model refuses: one line, no trace
        parser.error(f"mass factor {k:g}, squeeze {f:g} N: {err}")
    if args.json:
        print_json(rows)
    else:
        region = config.region
        print(
            f"{args.design_model} model; D-region alpha {region.alpha}, theta {region.theta_deg} deg, r {region.r}; "
            f"mu {config.mu}; C^Xi_feas on N = {rows[0]['n_feas']} Xi samples (seed {config.seed})"
        )
        print(format_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
