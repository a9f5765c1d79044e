"""``rdex kernel``: viability kernels under torque limits (thesis chapter 3 and beyond).

* ``rdex kernel pendulum [--length 1.5|2.0] [--method exact|bravo|certified|all]
  [--threshold T] [--out DIR] [--json]``: the torque-limited pendulum of Sec. 3.4; figures of
  the boxes over the exact kernel (Figs. 3.7-3.9 style).
* ``rdex kernel double-pendulum [--out DIR] [--json] [--meshcat [--no-hold]]``: a certified
  invariant set, the torque-aware filter in simulation, and a coarse brute-force comparison.
* ``rdex kernel gilbert-tan [--out DIR] [--json]``: the LP-based admissible set of Sec. 3.2.1.
"""

from __future__ import annotations

import functools
import time
from functools import partial
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.pendulums import add_double_pendulum, add_simple_pendulum
from robust_dexterity.sims.common import pyplot, save_figure
from robust_dexterity.sims.kernels.params import METHODS
from robust_dexterity.sims.kernels.results import (
    BravoRun,
    BruteForce,
    CertifiedRun,
    CertifiedSetSummary,
    DoublePendulumResult,
    ExactKernel,
    GilbertTanResult,
    InvariantFilterRun,
    PendulumResult,
    SimulationSummary,
)
from robust_dexterity.sims.kernels.simulate import simulate_torque_limited
from robust_dexterity.synthesis import kernels as K
from robust_dexterity.synthesis.intervals import PlantIntervalDynamics

DOUBLE_PENDULUM_DT = 1e-3  # s, filter period
DOUBLE_PENDULUM_TORQUE_DISTURBANCE = 0.05  # N m per joint
# the authorities of the invariant sets (synthesis.kernels.certify_invariant_set)
PENDULUM_AUTHORITIES = {
    "symmetric": {},  # chapter 2 as is, eq. (3.12)
    "asymmetric": {"asymmetric": True},
    "position_dependent": {"position_cells": 50},
}
DOUBLE_PENDULUM_AUTHORITIES = {
    "symmetric": {},
    "position_dependent": {"position_cells": 8, "cells_per_dim": 4},
}
BRUTE_FORCE_POINTS = 9  # per state dimension: 9^4 = 6561 grid states (0.15 rad, 0.5 rad/s apart)


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _plot_boxes(params, exact, result, path: Path, title: str) -> Path:
    plt = pyplot()
    from matplotlib.collections import PolyCollection

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    # One collection of vertex arrays, not an artist (nor a Rectangle patch) per box: thousands
    # of boxes at the finest threshold. Corners counter-clockwise from (q_min, v_min).
    extents = np.array([(b.q_min, b.q_max, b.v_min, b.v_max) for b in result.boxes]).reshape(-1, 4)
    corners = extents[:, [[0, 2], [1, 2], [1, 3], [0, 3]]]
    ax.add_collection(
        PolyCollection(corners, facecolor="tab:blue", edgecolor="white", linewidth=0.3, alpha=0.75)
    )
    ax.plot(exact.q, exact.v_upper, "k", lw=1.6, label="exact kernel boundary")
    ax.set_xlim(params.q_min, params.q_max)
    ax.set_ylim(params.v_min, params.v_max * 1.05)
    ax.set_xlabel("q [rad]")
    ax.set_ylabel("v [rad/s]")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    return path


def _plot_certified(params, exact, certified, path: Path, title: str) -> Path:
    plt = pyplot()

    q = np.linspace(params.q_min, params.q_max, 2001)
    fig, (ax, ax_gap) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    ax.fill_between(q, 0.0, certified.upper(q), color="tab:green", alpha=0.5, label="certified")
    ax.plot(exact.q, exact.v_upper, "k", lw=1.2, label="exact kernel")
    ax.plot(exact.q, exact.boundary_upper, "k--", lw=0.8, label="braking boundary (uncapped)")
    ax.set_ylim(0.0, params.v_max * 1.25)
    ax.set_ylabel("v [rad/s]")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    exact_q = np.minimum(K.energy_boundary(params, q[:-1]), params.v_max)
    ax_gap.plot(q[:-1], 100.0 * (exact_q - certified.upper(q[:-1])) / exact_q, "tab:green")
    ax_gap.set_ylabel("gap [% of exact]")
    ax_gap.set_xlabel("q [rad]")
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    return path


def _plot_gilbert_tan(result, path: Path) -> Path:
    plt = pyplot()

    q_lim, v_lim, a_lim = 2.0, 5.0, 10.0
    q = np.linspace(-q_lim, q_lim, 400)
    continuous = np.minimum(np.sqrt(2.0 * a_lim * (q_lim - q)), v_lim)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ax.plot(q, continuous, "k", label="chapter 2 kernel (continuous time)")
    ax.plot(
        result.q, result.v_max_viable, "o-", ms=3, label=f"Gilbert-Tan LPs, t* = {result.horizon}"
    )
    ax.set_xlabel("q [rad]")
    ax.set_ylabel("largest admissible v [rad/s]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    return path


def _plot_double_pendulum(certified, grid_q, grid_v, brute, run, path: Path) -> Path:
    plt = pyplot()

    lim = certified.limits
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 4.0))
    for j, ax in enumerate(axes[:2]):
        q = np.zeros((300, lim.n_joints))
        q[:, j] = np.linspace(lim.q_min[j], lim.q_max[j], 300)
        down, up = certified.velocity_range(q)
        ax.fill_between(
            q[:, j], down[:, j], up[:, j], color="tab:green", alpha=0.4, label="certified"
        )
        others = [i for i in range(2) if i != j]
        at_rest = np.all(np.abs(grid_q[:, others]) < 1e-9, axis=1) & np.all(
            np.abs(grid_v[:, others]) < 1e-9, axis=1
        )
        ok = brute & at_rest
        ax.plot(grid_q[ok, j], grid_v[ok, j], "k.", ms=5, label="brute force viable")
        ax.plot(grid_q[~brute & at_rest, j], grid_v[~brute & at_rest, j], "rx", ms=5, label="not")
        ax.set_xlabel(f"q{j + 1} [rad]")
        ax.set_ylabel(f"v{j + 1} [rad/s]")
        ax.set_title(f"joint {j + 1} (other joint at 0, at rest)", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
    ax = axes[2]
    for j in range(2):
        ax.plot(run.times, run.q[:, j], label=f"q{j + 1}")
        ax.axhline(lim.q_max[j], color="gray", lw=0.6, ls="--")
        ax.axhline(lim.q_min[j], color="gray", lw=0.6, ls="--")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("q [rad]")
    ax.set_title("filtered reckless command, saturated torques", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    return path


# ---------------------------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------------------------


def pendulum_report(
    length: float,
    method: str,
    threshold: float | None,
    out_dir: Path | None,
    num_cells: int = 1000,
) -> PendulumResult:
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; valid: {', '.join(METHODS)}")
    params = K.PendulumParameters(length=length)
    dynamics = K.pendulum_dynamics(params)
    start = time.perf_counter()
    exact = K.exact_kernel_boundary(params)
    report = PendulumResult(
        length_m=length,
        mass_kg=params.mass,
        torque_limit_Nm=params.torque_limit,
        q_range_rad=[params.q_min, params.q_max],
        v_range_rad_s=[params.v_min, params.v_max],
        exact=ExactKernel(
            v_max_viable_at_q0=float(exact.v_upper[0]),
            braking_boundary_at_q0_uncapped=float(exact.boundary_upper[0]),
            closed_form_v_at_q0=float(K.energy_boundary(params, params.q_min)),
            integration_vs_closed_form_max_error=exact.closed_form_error,
            seconds=time.perf_counter() - start,
        ),
    )
    if method in ("bravo", "all"):
        fractions = K.THRESHOLD_FRACTIONS if threshold is None else (threshold,)
        runs = []
        for fraction in fractions:
            result = K.extended_bravo(params, fraction, dynamics=dynamics)
            gap = K.worst_case_gap(exact, result.coverage)
            entry = BravoRun(
                threshold_fraction=fraction,
                boxes=len(result.boxes),
                thesis_boxes=K.THESIS_BOX_COUNTS.get(fraction),
                v_at_q0_exact=gap["exact_at_q_min"],
                v_at_q0_approx=gap["approx_at_q_min"],
                gap_at_q0_percent=gap["gap_at_q_min_percent"],
                thesis_v_at_q0=K.THESIS_WORST_POINT.get(fraction),
                inside_exact=bool(
                    all(
                        b.v_max <= min(params.v_max, float(K.energy_boundary(params, b.q_max)))
                        for b in result.boxes
                    )
                ),
                seconds=result.seconds,
            )
            if out_dir is not None:
                entry.figure = _plot_boxes(
                    params,
                    exact,
                    result,
                    out_dir / f"kernel_pendulum_l{length:g}_bravo_{round(1 / fraction)}.png",
                    f"extended Bravo, l = {length:g} m, threshold 1/{round(1 / fraction)}: "
                    f"{len(result.boxes)} boxes, gap at q=0 {gap['gap_at_q_min_percent']:.2f} %",
                )
            runs.append(entry)
        report.bravo = runs
    if method in ("certified", "all"):
        certified = K.certified_pendulum_kernel(params, num_cells, dynamics=dynamics)
        # the timing of a warm call (the first one also pays numpy's first-use costs)
        certified = K.certified_pendulum_kernel(params, num_cells, dynamics=dynamics)
        gap = K.worst_case_gap(exact, certified.upper)
        entry = CertifiedRun(
            cells=num_cells,
            v_at_q0_exact=gap["exact_at_q_min"],
            v_at_q0_approx=gap["approx_at_q_min"],
            gap_at_q0_percent=gap["gap_at_q_min_percent"],
            worst_gap_percent=gap["worst_gap_percent"],
            inside_exact=gap["inside_exact"],
            seconds=certified.seconds,
            mpmath_verified=K.verify_certified_kernel_mpmath(certified),
            boxes=num_cells,
        )
        if out_dir is not None:
            entry.figure = _plot_certified(
                params,
                exact,
                certified,
                out_dir / f"kernel_pendulum_l{length:g}_certified.png",
                f"certified inner kernel, l = {length:g} m, {num_cells} cells: worst gap "
                f"{gap['worst_gap_percent']:.3f} %, {1e3 * certified.seconds:.2f} ms",
            )
        report.certified = entry
    if method in ("certified", "all"):
        report.invariant_filter = pendulum_invariant_report(params, dynamics, exact)
    summary = report.certified or (report.bravo or [None])[-1]
    report.v_max_viable_at_q0_exact = report.exact.v_max_viable_at_q0
    if summary is not None:
        report.v_max_viable_at_q0_approx = summary.v_at_q0_approx
        report.worst_gap_percent = (
            summary.worst_gap_percent
            if isinstance(summary, CertifiedRun)
            else summary.gap_at_q0_percent
        )
        report.box_count = summary.boxes
        report.seconds = summary.seconds
    else:
        report.v_max_viable_at_q0_approx = report.v_max_viable_at_q0_exact
        report.worst_gap_percent = 0.0
        report.box_count = 0
        report.seconds = report.exact.seconds
    return report


def pendulum_invariant_report(
    params, dynamics, exact, duration: float = 2.0
) -> dict[str, InvariantFilterRun]:
    """Chapter 2's kernel with interval-certified authority, invariant under the torque-aware
    filter (discrete time), simulated from its boundary at ``q = q_min``: with chapter 2's
    symmetric authority (eq. 3.12) and with the asymmetric one (braking up and down differ)."""

    add_model = partial(
        add_simple_pendulum,
        mass=params.mass,
        length=params.length,
        torque_limit=params.torque_limit,
    )
    exact_v = float(exact.v_upper[0])
    report = {}
    for name, options in PENDULUM_AUTHORITIES.items():
        certified = K.certify_invariant_set(
            dynamics,
            params.q_min,
            params.q_max,
            params.v_max,
            DOUBLE_PENDULUM_DT,
            DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
            **options,
        )
        _, high = certified.velocity_range(np.array([params.q_min]))
        v_edge = float(high[0])
        run = simulate_torque_limited(
            add_model,
            certified,
            [params.q_min],
            [v_edge * (1.0 - 1e-9)],
            duration,
            disturbance_kind="sign",
        )
        report[name] = InvariantFilterRun(
            dt_s=certified.dt,
            torque_disturbance_Nm=DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
            accel_down_range=[
                float(
                    np.min(certified.down_cells)
                    if certified.down_cells
                    else certified.accel_down[0]
                ),
                float(certified.accel_down[0]),
            ],
            accel_up_range=[
                float(np.min(certified.up_cells) if certified.up_cells else certified.accel_up[0]),
                float(certified.accel_up[0]),
            ],
            w_max=float(certified.w_max[0]),
            discrete_time_condition=certified.condition_satisfied,
            v_at_q0=v_edge,
            gap_at_q0_percent=100.0 * (exact_v - v_edge) / exact_v,
            worst_gap_percent=float(
                100.0
                * np.max(
                    (exact.v_upper[:-1] - certified.velocity_range(exact.q[:-1, None])[1][:, 0])
                    / exact.v_upper[:-1]
                )
            ),
            simulation_max_limit_violation=run.max_limit_violation,
            simulation_left_set=run.left_certified_set,
            simulation_saturation_acted=run.saturation_acted,
        )
    return report


def double_pendulum_box() -> dict[str, float]:
    """The state box the double-pendulum study certifies: the joint limits of
    ``models/double_pendulum.sdf`` read from the plant, one interval shared by both joints
    (``q_min``, ``q_max`` in rad, ``v_max`` in rad/s)."""
    return dict(_read_double_pendulum_box())  # a copy: the cached one stays as read


@functools.lru_cache(maxsize=1)
def _read_double_pendulum_box() -> dict[str, float]:
    """:func:`double_pendulum_box`, parsed from the SDF once (a report asks three times)."""
    plant = MultibodyPlant(0.0)
    add_double_pendulum(plant)
    plant.Finalize()
    q_lo, q_hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    v_lo, v_hi = plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits()
    shared = all(np.all(x == x[0]) for x in (q_lo, q_hi, v_hi)) and np.array_equal(v_lo, -v_hi)
    if not shared:
        raise ValueError(
            f"double_pendulum.sdf: the study needs one box for both joints, got q in "
            f"[{q_lo}, {q_hi}], v in [{v_lo}, {v_hi}]"
        )
    return {"q_min": float(q_lo[0]), "q_max": float(q_hi[0]), "v_max": float(v_hi[0])}


@functools.lru_cache(maxsize=1)
def double_pendulum_dynamics():
    """The double pendulum's interval dynamics (symbolic expressions compiled once, cached)."""

    plant = MultibodyPlant(0.0)
    add_double_pendulum(plant)
    plant.Finalize()
    return PlantIntervalDynamics(plant)


def sample_certified_states(certified, count: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """States in the certified set, most of them on its boundary (the hardest to keep)."""
    lim = certified.limits
    n = lim.n_joints
    q = rng.uniform(lim.q_min, lim.q_max, (count, n))
    low, high = certified.velocity_range(q)
    side = rng.choice([0.0, 1.0], (count, n))
    depth = np.where(rng.uniform(size=(count, 1)) < 0.7, 1.0 - 1e-9, rng.uniform(size=(count, n)))
    v = np.where(side > 0.5, high, low) * depth
    return q, v


def certify_double_pendulum(dynamics, authority: str) -> K.CertifiedInvariantSet:
    """The double pendulum's certified invariant set on its box, with one of
    ``DOUBLE_PENDULUM_AUTHORITIES`` ("symmetric" or "position_dependent")."""
    box = double_pendulum_box()
    return K.certify_invariant_set(
        dynamics,
        box["q_min"],
        box["q_max"],
        box["v_max"],
        DOUBLE_PENDULUM_DT,
        DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
        **DOUBLE_PENDULUM_AUTHORITIES[authority],
    )


def double_pendulum_report(
    out_dir: Path | None, *, num_sims: int = 6, duration: float = 2.0, meshcat=None
) -> DoublePendulumResult:

    dynamics = double_pendulum_dynamics()
    box = double_pendulum_box()
    sets = {name: certify_double_pendulum(dynamics, name) for name in DOUBLE_PENDULUM_AUTHORITIES}
    certified = sets["position_dependent"]  # the least conservative; simulated below
    start = time.perf_counter()
    grid_q, grid_v, brute = K.brute_force_viable(
        dynamics, box["q_min"], box["q_max"], box["v_max"], points_per_dim=BRUTE_FORCE_POINTS
    )
    brute_seconds = time.perf_counter() - start
    members = {name: c.contains(grid_q, grid_v) for name, c in sets.items()}
    union = brute.copy()
    for inside in members.values():
        union |= inside  # every certified state is viable (the filter keeps it)
    inside = members["position_dependent"]
    rng = np.random.default_rng(3)
    q0s, v0s = sample_certified_states(certified, num_sims, rng)
    runs = []
    for k in range(num_sims):
        run = simulate_torque_limited(
            add_double_pendulum,
            certified,
            q0s[k],
            v0s[k],
            duration,
            seed=k,
            disturbance_kind=("random", "sign", "max")[k % 3],
            meshcat=meshcat if k == 0 else None,
        )
        runs.append(run)
    at_zero = np.all(np.abs(grid_q) < 1e-9, axis=1) & (np.abs(grid_v[:, 1]) < 1e-9)
    viable_speeds = grid_v[at_zero & brute & (grid_v[:, 0] >= 0), 0]
    share = float(100.0 * inside.sum() / union.sum())
    report = DoublePendulumResult(
        state_box=box,
        dt_s=DOUBLE_PENDULUM_DT,
        torque_disturbance_Nm=DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
        effort_limits_Nm=dynamics.effort_upper,
        certified={
            name: CertifiedSetSummary(
                accel_down_min=np.min(c.down_cells, axis=1) if c.down_cells else c.accel_down,
                accel_down_max=c.accel_down,
                accel_up_min=np.min(c.up_cells, axis=1) if c.up_cells else c.accel_up,
                accel_up_max=c.accel_up,
                w_max=c.w_max,
                cells=c.num_cells,
                discrete_time_condition=c.condition_satisfied,
                seconds=c.seconds,
                grid_states_inside=int(members[name].sum()),
                share_of_viable_percent=float(100.0 * members[name].sum() / union.sum()),
            )
            for name, c in sets.items()
        },
        brute_force=BruteForce(
            grid_points_per_dim=BRUTE_FORCE_POINTS,
            grid_states=len(brute),
            viable_by_braking=int(brute.sum()),
            seconds=brute_seconds,
        ),
        grid_states_in_certified_set=int(inside.sum()),
        grid_states_viable_union=int(union.sum()),
        certified_share_of_viable_percent=share,
        certified_not_found_by_braking=int((inside & ~brute).sum()),
        simulations=SimulationSummary(
            runs=num_sims,
            duration_s=duration,
            max_limit_violation=max(r.max_limit_violation for r in runs),
            left_certified_set=any(r.left_certified_set for r in runs),
            saturation_acted=any(r.saturation_acted for r in runs),
            peak_torque_fraction=float(
                max(np.max(np.abs(r.commanded_torque) / dynamics.effort_upper) for r in runs)
            ),
        ),
        v_max_viable_at_q0_approx=float(certified.velocity_range(np.zeros(2))[1][0]),
        v_max_viable_at_q0_exact=float(viable_speeds.max()) if viable_speeds.size else 0.0,
        worst_gap_percent=100.0 - share,
        box_count=certified.num_cells,
        seconds=certified.seconds,
    )
    if out_dir is not None:
        report.figure = _plot_double_pendulum(
            certified, grid_q, grid_v, brute, runs[0], out_dir / "kernel_double_pendulum.png"
        )
    return report


def gilbert_tan_report(out_dir: Path | None) -> GilbertTanResult:
    result = K.gilbert_tan_kernel()
    start = time.perf_counter()
    q = result.q
    closed = np.minimum(np.sqrt(2.0 * 10.0 * (2.0 - q)), 5.0)
    closed_seconds = time.perf_counter() - start
    interior = q < 2.0
    report = GilbertTanResult(
        limits_q_v_a=[2.0, 5.0, 10.0],
        dt_s=0.05,
        horizon_t_star=result.horizon,
        linear_programs=result.num_lps,
        seconds=result.seconds,
        closed_form_seconds=closed_seconds,
        max_relative_shortfall_vs_continuous_kernel_percent=float(
            100.0 * np.max((closed[interior] - result.v_max_viable[interior]) / closed[interior])
        ),
        max_relative_excess_vs_continuous_kernel_percent=float(
            100.0 * np.max((result.v_max_viable[interior] - closed[interior]) / closed[interior])
        ),
    )
    if out_dir is not None:
        report.figure = _plot_gilbert_tan(result, out_dir / "kernel_gilbert_tan.png")
    return report
